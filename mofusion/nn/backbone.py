"""The backbone every stage receives: the denoiser, its diffusion schedule, the canonical normaliser
(buffers, so a checkpoint is usable alone) and the EMA of the denoiser's weights.

``nn`` may use ``diffusion``: the backbone holds the schedule its denoiser was trained on. Stages
add only their loss and hooks around it (pretraining, adapter warm-up, fine-tuning); none nests
another LightningModule.
"""

from __future__ import annotations

from dataclasses import asdict, replace

import torch
from torch import nn

from mofusion.configs import DiffusionConfig
from mofusion.diffusion import CosineSchedule
from mofusion.motion.features import Normalizer
from mofusion.nn.denoiser import Denoiser, DenoiserConfig
from mofusion.nn.ema import EMA


class Backbone(nn.Module):
    """Denoiser, schedule, normaliser and EMA.

    Args:
        model: the denoiser's configuration (its ``num_steps`` is taken from ``diffusion``).
        diffusion: T and the condition dropout.
        feature_dim: D, from the feature spec of the data it was trained on.
        ema_decay: None for no EMA.

    Buffers ``norm_mean``, ``norm_std`` (D,) are the Z-normaliser of the canonical features.
    """

    def __init__(self, model: DenoiserConfig, diffusion: DiffusionConfig, feature_dim: int,
                 ema_decay: float | None = None):
        super().__init__()
        self.diffusion_cfg = diffusion
        # derived, never typed in: T from the diffusion config, D from the feature spec
        self.model_cfg = replace(model, num_steps=diffusion.num_steps)
        self.feature_dim = int(feature_dim)
        self.denoiser = Denoiser(self.model_cfg, in_dim=self.feature_dim)
        self.schedule = CosineSchedule(diffusion.num_steps)
        self.register_buffer("norm_mean", torch.zeros(self.feature_dim))
        self.register_buffer("norm_std", torch.ones(self.feature_dim))
        self.ema = EMA(self.denoiser, ema_decay) if ema_decay else None

    @classmethod
    def from_hparams(cls, model: dict, diffusion: dict, feature_dim: int, ema_decay: float | None) -> "Backbone":
        """From the plain dicts a checkpoint's hyperparameters hold."""
        return cls(DenoiserConfig(**model), DiffusionConfig(**diffusion), feature_dim, ema_decay)

    def hparams(self) -> dict:
        return {"model": asdict(self.model_cfg), "diffusion": asdict(self.diffusion_cfg)}

    # ------------------------------------------------------------------ normaliser
    def set_normalizer(self, norm: Normalizer) -> None:
        self.norm_mean.copy_(norm.mean)
        self.norm_std.copy_(norm.std)

    @property
    def normalizer(self) -> Normalizer:
        n = Normalizer(self.feature_dim)
        n.mean, n.std = self.norm_mean.detach().cpu().float(), self.norm_std.detach().cpu().float()
        return n

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """Canonical features (..., D) -> Z-normalised."""
        return (x - self.norm_mean) / self.norm_std

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        """Z-normalised canonical features (..., D) -> features."""
        return x * self.norm_std + self.norm_mean

    # ------------------------------------------------------------------ weights
    def eval_denoiser(self) -> Denoiser:
        """The weights to validate and sample with: the EMA where kept, else the trained ones."""
        return self.ema.module if self.ema is not None else self.denoiser

    def update_ema(self) -> None:
        if self.ema is not None:
            self.ema.update(self.denoiser)

    def freeze(self) -> "Backbone":
        """No gradients, eval mode: a backbone that adapter warm-up trains around."""
        self.requires_grad_(False)
        self.eval()
        return self
