"""Respaced ancestral sampling over K < T steps (Nichol and Dhariwal 2021, sec. 4).

The K-step chain ``T = t_0 > t_1 > ... > t_{K-1}`` ("trailing" spacing, see
:meth:`CosineSchedule.timesteps`) is itself a Markov chain with
``alpha_s' = ab_t / ab_s``; each step samples its posterior q(x_s | x_t, x0_hat)
(DDPM eq. 6-7 with those alphas). This equals DDIM with eta = 1.
"""

from __future__ import annotations

from mofusion.diffusion.samplers.ancestral import AncestralSampler


class RespacedSampler(AncestralSampler):
    default_num_steps = 50
