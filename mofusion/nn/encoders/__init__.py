"""Frozen, off-the-shelf condition encoders (text: a local Hugging Face model)."""

from mofusion.nn.encoders.text import TextEncoder, default_text_encoder_path

__all__ = ["TextEncoder", "default_text_encoder_path"]
