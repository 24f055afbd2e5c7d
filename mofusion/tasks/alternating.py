"""Alternating control: the paper's zero-shot mixing of two signals that no training clip has together.

At each model call of the sampling chain, at step t, sample b is conditioned on the coarse signal c_c
with probability ``p_t = (t / T) ** gamma``, else on the fine signal c_f. Steps run 1..T for noisy
steps (t = T is pure noise), so early, noisy steps follow c_c (the overall motion) and late steps c_f
(the detail). ``gamma = 0`` gives ``p_t = 1``: c_c alone; ``gamma = inf`` gives ``p_t = 0``: c_f alone;
both are exact (the chosen signal's own tokens, no draw decides). The draws come from their own seeded
generator, so the sampler's noise is the same as a single-signal run's, and ``draws`` records them.

Classifier-free guidance applies to whichever signal is drawn: ``x0_u + w (x0_{c_drawn} - x0_u)``.
"""

from __future__ import annotations

import math

import torch

from mofusion.diffusion.samplers.base import SamplerHooks, StepContext
from mofusion.nn import ConditionTokens


def _pad(c: ConditionTokens, M: int) -> ConditionTokens:
    B, m, C = c.tokens.shape
    if m == M:
        return c
    tokens = torch.cat([c.tokens, c.tokens.new_zeros(B, M - m, C)], 1)
    mask = torch.cat([c.mask, torch.zeros(B, M - m, dtype=torch.bool, device=c.mask.device)], 1)
    return ConditionTokens(tokens, mask, c.keep, c.frame)


class AlternatingControl(SamplerHooks):
    """Sampler hooks choosing ``coarse`` or ``fine`` condition tokens per sample and step."""

    def __init__(self, coarse: ConditionTokens, fine: ConditionTokens, gamma: float, T: int, seed: int = 0):
        if not (gamma >= 0):
            raise ValueError(f"gamma must be >= 0 (inf allowed), got {gamma}")
        self.coarse, self.fine, self.gamma, self.T = coarse, fine, float(gamma), int(T)
        M = max(coarse.tokens.shape[1], fine.tokens.shape[1])
        self._c, self._f = _pad(coarse, M), _pad(fine, M)
        self.generator = torch.Generator().manual_seed(int(seed))
        #: (t, (B,) bool: True where the coarse signal was used) per model call
        self.draws: list[tuple[int, torch.Tensor]] = []

    def probability(self, t: int) -> float:
        """p_t = (t / T) ** gamma, with gamma = 0 -> 1 and gamma = inf -> 0 exactly."""
        if self.gamma == 0:
            return 1.0
        if math.isinf(self.gamma):
            return 0.0
        return (t / self.T) ** self.gamma

    def before_model(self, ctx: StepContext, x_t: torch.Tensor, t: torch.Tensor, cond):
        B = x_t.shape[0]
        p = self.probability(ctx.t)
        use = torch.rand(B, generator=self.generator) < p  # drawn even when p is 0 or 1: one stream for every gamma
        self.draws.append((ctx.t, use))
        if bool(use.all()):
            return t, self.coarse
        if not bool(use.any()):
            return t, self.fine
        u = use.to(self._c.tokens.device)
        fc, ff = self._c.frame, self._f.frame
        frame = None
        if fc is not None or ff is not None:  # the frame-aligned tokens follow the drawn signal too
            ref = fc if fc is not None else ff
            fc = fc if fc is not None else torch.zeros_like(ref)
            ff = ff if ff is not None else torch.zeros_like(ref)
            frame = torch.where(u[:, None, None], fc, ff)
        return t, ConditionTokens(torch.where(u[:, None, None], self._c.tokens, self._f.tokens),
                                  torch.where(u[:, None], self._c.mask, self._f.mask),
                                  torch.where(u, self._c.keep, self._f.keep), frame)
