"""Samplers, one algorithm per file, all driven by an explicit list of steps and two hooks."""

from mofusion.diffusion.samplers.ancestral import AncestralSampler
from mofusion.diffusion.samplers.base import Sampler, SamplerHooks, StepContext
from mofusion.diffusion.samplers.ddim import DDIMSampler
from mofusion.diffusion.samplers.respaced import RespacedSampler

SAMPLERS = {"ancestral": AncestralSampler, "respaced": RespacedSampler, "ddim": DDIMSampler}

__all__ = ["AncestralSampler", "DDIMSampler", "RespacedSampler", "SAMPLERS", "Sampler", "SamplerHooks", "StepContext"]
