"""Neural networks: the Transformer denoiser and its presets."""

from mofusion.nn.denoiser import ConditionEncoder, ConditionTokens, Denoiser, DenoiserConfig, PRESETS, preset

__all__ = ["ConditionEncoder", "ConditionTokens", "Denoiser", "DenoiserConfig", "PRESETS", "preset"]
