"""Ancestral DDPM sampling: x_s ~ q(x_s | x_t, x0_hat) with the closed-form posterior (DDPM eq. 6-7).

Over the full chain ``T, T-1, ..., 1`` this is Ho et al.'s Algorithm 2 written for an
x0-predicting model (diffusers' DDPMScheduler with ``prediction_type="sample"`` and
``variance_type="fixed_small"``).
"""

from __future__ import annotations


from mofusion.diffusion.samplers.base import Sampler


class AncestralSampler(Sampler):
    def transition(self, x_t, x0, t, s, noise):
        mean, var = self.schedule.posterior(x_t, x0, t, s)
        if noise is None:
            return mean
        return mean + var.clamp_min(0).sqrt() * noise
