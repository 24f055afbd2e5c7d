"""Deterministic DDIM (Song et al. 2021, eq. 12 with eta = 0) for an x0-predicting model.

``x_s = sqrt(ab_s) x0_hat + sqrt(1 - ab_s) eps_hat`` with
``eps_hat = (x_t - sqrt(ab_t) x0_hat) / sqrt(1 - ab_t)``; no noise after x_T.
"""

from __future__ import annotations

import torch

from mofusion.diffusion.samplers.base import Sampler
from mofusion.diffusion.schedule import expand_steps


class DDIMSampler(Sampler):
    default_num_steps = 50

    def transition(self, x_t, x0, t, s, noise):
        eps = self.schedule.predict_noise(x_t, x0, t)
        ab_s = self.schedule.alpha_bar[s]
        out = expand_steps(ab_s.sqrt(), x_t) * x0 + expand_steps((1 - ab_s).sqrt(), x_t) * eps
        return torch.where(expand_steps(t == 0, x_t).bool(), x_t, out)
