"""diffusers as the oracle: its schedulers with float64 tables (our t = theirs + 1)."""

from __future__ import annotations

import torch

T = 200


def f64(sched):
    """diffusers keeps float32 tables; the same betas in float64, so agreement is tested to 1e-5, not to
    float32 round-off (about 1e-4 where 1 - alpha_bar is tiny)."""
    sched.betas = sched.betas.double()
    sched.alphas = 1.0 - sched.betas
    sched.alphas_cumprod = torch.cumprod(sched.alphas, 0)
    if hasattr(sched, "final_alpha_cumprod"):
        sched.final_alpha_cumprod = torch.tensor(1.0, dtype=torch.float64)
    return sched
