"""Alternating control: the paper's zero-shot mixing of two signals that no training clip has together.

At each model call of the sampling chain, at step t, sample b is conditioned on the coarse signal c_c
with probability ``p_t = (t / T) ** gamma``, else on the fine signal c_f. Steps run 1..T for noisy
steps (t = T is pure noise), so early, noisy steps follow c_c (the overall motion) and late steps c_f
(the detail). ``gamma = 0`` gives ``p_t = 1``: c_c alone; ``gamma = inf`` gives ``p_t = 0``: c_f alone;
both are exact (the chosen signal's own tokens, no draw decides). The draws come from their own seeded
generator, so the sampler's noise is the same as a single-signal run's, and ``draws`` records them.

Classifier-free guidance applies to whichever signal is drawn: ``x0_u + w (x0_{c_drawn} - x0_u)``. With a
coarse anchor lambda (:meth:`~mofusion.stages.common.CanonicalSampling.sample`'s ``coarse_anchor``), a fine step
also keeps the coarse signal's direction, ``x0_u + w_f (x0_f - x0_u) + lambda (x0_c - x0_u)``: the conjunction
of Composable Diffusion (Liu et al. 2022) at the fine steps, the coarse steps unchanged. The sampler builds that
sum; these hooks only draw.

**A coarse expert** (:class:`ExpertAlternation`): the coarse signal's prediction may come from another model
of the same backbone, features and schedule, e.g. a music-to-dance fine-tuning for the music while the
pretraining reads the prompt. The same draws decide, per sample and step, which model (each guided with
its own unconditional prediction) gives x0; like eDiff-I's expert denoisers for the noisy and the clean
steps (Balaji et al. 2022), with the split drawn by the schedule above instead of fixed.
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


class Alternation(SamplerHooks):
    """The per-sample, per-step draws of alternating control: ``use`` True where the coarse signal is used,
    with probability :meth:`probability`, from a generator seeded by ``seed`` alone."""

    def __init__(self, gamma: float, T: int, seed: int = 0):
        if not (gamma >= 0):
            raise ValueError(f"gamma must be >= 0 (inf allowed), got {gamma}")
        self.gamma, self.T = float(gamma), int(T)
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

    def draw(self, ctx: StepContext, B: int) -> torch.Tensor:
        """(B,) bool for this model call, recorded in :attr:`draws`."""
        use = torch.rand(B, generator=self.generator) < self.probability(ctx.t)  # drawn even when p is 0 or 1
        self.draws.append((ctx.t, use))
        return use


class AlternatingControl(Alternation):
    """Sampler hooks choosing ``coarse`` or ``fine`` condition tokens per sample and step."""

    def __init__(self, coarse: ConditionTokens, fine: ConditionTokens, gamma: float, T: int, seed: int = 0):
        super().__init__(gamma, T, seed)
        self.coarse, self.fine = coarse, fine
        M = max(coarse.tokens.shape[1], fine.tokens.shape[1])
        self._c, self._f = _pad(coarse, M), _pad(fine, M)

    def before_model(self, ctx: StepContext, x_t: torch.Tensor, t: torch.Tensor, cond):
        use = self.draw(ctx, x_t.shape[0])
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


class ExpertAlternation(Alternation):
    """Alternating control between two models: the draws of :class:`Alternation`, and :meth:`combine` giving
    each sample the coarse model's x0 where its draw says so, else the fine model's. The hook leaves the
    conditions alone; a model that no sample of a call draws is not called."""

    def before_model(self, ctx: StepContext, x_t: torch.Tensor, t: torch.Tensor, cond):
        self.draw(ctx, x_t.shape[0])
        return t, cond

    def combine(self, x: torch.Tensor, t: torch.Tensor, coarse_fn, fine_fn) -> torch.Tensor:
        """x0 (B, N, D) for this call: ``coarse_fn(x, t)`` where the last draw is True, ``fine_fn(x, t)`` elsewhere."""
        use = self.draws[-1][1].to(x.device)
        if bool(use.all()):
            return coarse_fn(x, t)
        if not bool(use.any()):
            return fine_fn(x, t)
        return torch.where(use[:, None, None], coarse_fn(x, t), fine_fn(x, t))
