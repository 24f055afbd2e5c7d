"""Condition encoders: text (a frozen local Hugging Face model), music (frozen AIST++ features, a
trainable projection)."""

from mofusion.nn.encoders.music import MusicEncoder
from mofusion.nn.encoders.text import TextEncoder, default_text_encoder_path

__all__ = ["MusicEncoder", "TextEncoder", "default_text_encoder_path"]
