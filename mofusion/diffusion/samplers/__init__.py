"""Samplers, one algorithm per file, all driven by an explicit list of steps and two hooks."""

from __future__ import annotations

from mofusion.diffusion.samplers.ancestral import AncestralSampler
from mofusion.diffusion.samplers.base import Sampler, SamplerHooks, StepContext
from mofusion.diffusion.samplers.ddim import DDIMSampler
from mofusion.diffusion.samplers.respaced import RespacedSampler

SAMPLERS = {"ancestral": AncestralSampler, "respaced": RespacedSampler, "ddim": DDIMSampler}


def make_sampler(schedule, kind: str, steps: int | None) -> Sampler:
    """The chain of ``kind`` over ``steps`` model calls; ``ancestral``, None steps or ``steps >= T`` give the
    full ancestral chain (T calls). An unknown kind is an error naming the valid ones."""
    if kind not in SAMPLERS:
        raise ValueError(f"unknown sampler {kind!r}; valid: {sorted(SAMPLERS)}")
    if kind == "ancestral" or steps is None or int(steps) >= schedule.T:
        return AncestralSampler(schedule)
    return SAMPLERS[kind](schedule, int(steps))

__all__ = ["AncestralSampler", "DDIMSampler", "RespacedSampler", "SAMPLERS", "make_sampler", "Sampler", "SamplerHooks", "StepContext"]
