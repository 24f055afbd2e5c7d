"""Neural networks: the Transformer denoiser and its presets."""

from mofusion.nn.denoiser import ConditionTokens, Denoiser, DenoiserConfig, PRESETS, preset

__all__ = ["ConditionTokens", "Denoiser", "DenoiserConfig", "PRESETS", "preset"]
