"""The cosine noise schedule (Nichol and Dhariwal 2021), the forward process and the DDPM posterior.

Step convention (used everywhere in MoFusion):

* noising steps are ``t = 1..T``; ``t = 0`` is a clean, known token, with
  ``alpha_bar[0] = 1``: ``q_sample(x0, 0) == x0`` exactly, and the posterior passes
  a ``t = 0`` token through unchanged;
* ``alpha_bar[t]`` (ours) equals diffusers' ``alphas_cumprod[t - 1]``: our ``t`` is
  diffusers' ``t - 1``.

Tables are computed in float64 and kept as buffers; lookups cast to the input's
dtype. Motion features are Z-normalised but unbounded, so the predicted x0 is
never clipped.

Shapes: ``x`` is (B, N, D); a step ``t`` is (B,) (one per sample) or (B, N) (one
per token, e.g. step 0 on the known frames of in-betweening).
"""

from __future__ import annotations

import math

import torch
from torch import nn


def cosine_alpha_bar(T: int, s: float = 0.008, max_beta: float = 0.999) -> torch.Tensor:
    """(T + 1,) float64 alpha-bar with ``alpha_bar[0] = 1``.

    ``f(t) = cos^2(((t / T) + s) / (1 + s) * pi / 2)``; betas
    ``1 - f(t) / f(t - 1)`` are capped at ``max_beta`` (Nichol and Dhariwal, eq. 17),
    as diffusers' "squaredcos_cap_v2".
    """
    f = lambda u: math.cos((u + s) / (1 + s) * math.pi / 2) ** 2  # noqa: E731
    betas = torch.tensor([min(1 - f(i / T) / f((i - 1) / T), max_beta) for i in range(1, T + 1)], dtype=torch.float64)
    return torch.cat([torch.ones(1, dtype=torch.float64), torch.cumprod(1 - betas, 0)])


def expand_steps(v: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """Table values at (B,) or (B, N) steps -> broadcastable against x (B, N, D)."""
    while v.dim() < x.dim():
        v = v.unsqueeze(-1)
    return v.to(x.dtype)


class CosineSchedule(nn.Module):
    """Tables of a T-step cosine schedule, indexed by step ``t`` in ``0..T``.

    Buffers (float64, (T + 1,)): ``alpha_bar``, ``betas`` (``betas[0] = 0``), ``alphas``.
    """

    def __init__(self, num_steps: int = 200):
        super().__init__()
        if num_steps < 1:
            raise ValueError(f"num_steps must be >= 1, got {num_steps}")
        self.num_steps = int(num_steps)
        ab = cosine_alpha_bar(self.num_steps)
        self.register_buffer("alpha_bar", ab, persistent=False)
        betas = torch.cat([torch.zeros(1, dtype=torch.float64), 1 - ab[1:] / ab[:-1]])
        self.register_buffer("betas", betas, persistent=False)
        self.register_buffer("alphas", 1 - betas, persistent=False)

    @property
    def T(self) -> int:
        return self.num_steps

    # -------------------------------------------------------------- forward process
    def q_sample(self, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """x_t = sqrt(ab_t) x0 + sqrt(1 - ab_t) noise (DDPM eq. 4); exactly x0 where t == 0."""
        ab = self.alpha_bar[t]
        out = expand_steps(ab.sqrt(), x0) * x0 + expand_steps((1 - ab).sqrt(), x0) * noise
        return torch.where(expand_steps(t == 0, x0).bool(), x0, out)

    def renoise(self, x_s: torch.Tensor, s: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """Sample q(x_t | x_s) for t > s (RePaint's jump back up): sqrt(ab_t / ab_s) x_s + sqrt(1 - ab_t / ab_s) noise."""
        a = self.alpha_bar[t] / self.alpha_bar[s]
        return expand_steps(a.sqrt(), x_s) * x_s + expand_steps((1 - a).sqrt(), x_s) * noise

    # -------------------------------------------------------------- posterior
    def posterior(self, x_t: torch.Tensor, x0: torch.Tensor, t: torch.Tensor, s: torch.Tensor | None = None):
        """Mean and variance of q(x_s | x_t, x0) for s < t (default s = t - 1): DDPM eqs. 6-7.

        With ``a = ab_t / ab_s`` (one step of the respaced chain) and ``b = 1 - a``:
        ``mean = sqrt(ab_s) b / (1 - ab_t) x0 + sqrt(a) (1 - ab_s) / (1 - ab_t) x_t`` and
        ``var = (1 - ab_s) / (1 - ab_t) b``. Tokens with ``t == 0`` pass through (mean x_t, var 0).
        Returns (mean, variance), both broadcast to x_t.
        """
        if s is None:
            s = (t - 1).clamp_min(0)
        ab_t, ab_s = self.alpha_bar[t], self.alpha_bar[s]
        a = ab_t / ab_s
        b = 1 - a
        known = t == 0
        denom = torch.where(known, torch.ones_like(ab_t), 1 - ab_t)
        c0 = ab_s.sqrt() * b / denom
        ct = a.sqrt() * (1 - ab_s) / denom
        var = (1 - ab_s) / denom * b
        c0, ct, var = (torch.where(known, torch.zeros_like(v), v) for v in (c0, ct, var))
        ct = torch.where(known, torch.ones_like(ct), ct)
        mean = expand_steps(c0, x_t) * x0 + expand_steps(ct, x_t) * x_t
        return mean, expand_steps(var, x_t).expand_as(x_t)

    def predict_noise(self, x_t: torch.Tensor, x0: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """The noise implied by an x0 prediction: (x_t - sqrt(ab_t) x0) / sqrt(1 - ab_t) (0 where t == 0)."""
        ab = self.alpha_bar[t]
        denom = torch.where(t == 0, torch.ones_like(ab), (1 - ab).sqrt())
        eps = (x_t - expand_steps(ab.sqrt(), x_t) * x0) / expand_steps(denom, x_t)
        return torch.where(expand_steps(t == 0, x_t).bool(), torch.zeros_like(eps), eps)

    def timesteps(self, num_steps: int | None = None) -> list[int]:
        """Descending steps for a K-step chain, "trailing" spacing: ``round(T - i T / K)``, ending > 0.

        K = T gives ``[T, T - 1, ..., 1]``; the chain then goes from the last step to 0.
        """
        K = self.T if num_steps is None else int(num_steps)
        if not 1 <= K <= self.T:
            raise ValueError(f"need 1 <= steps <= T={self.T}, got {K}")
        # diffusers' trailing spacing: round(arange(T, 0, -T / K)) - 1 in its indexing, +1 in ours
        import numpy as np

        steps = np.round(np.arange(self.T, 0, -self.T / K)).astype(int)
        return [int(v) for v in steps]
