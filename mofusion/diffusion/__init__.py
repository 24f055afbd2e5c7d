"""Diffusion on tensors: (B, N, D) features and (B,) or (B, N) integer steps. No skeletons, no datasets."""

from mofusion.diffusion.schedule import CosineSchedule

__all__ = ["CosineSchedule"]
