"""The sampler loop shared by every algorithm.

A sampler walks an explicit list of steps ``[t_0, t_1, ..., t_{K-1}]`` and ends at
0. At position ``i`` it goes from ``t = steps[i]`` to ``s = steps[i + 1]`` (0 after
the last):

* ``s < t``: one denoising transition. The ``before_model`` hook may choose the
  conditions and the per-token steps (B, N) (alternating control picks its signal
  there; known frames get step 0); the model predicts x0; the ``after_model`` hook
  gets the prediction and a ``transition`` function, and returns the (possibly
  replaced) prediction and next x (the in-painting variants plug in there);
* ``s > t``: a jump back up, ``x_s ~ q(x_s | x_t)``, with no model call (RePaint's
  resampling is just a step list that goes up again).

No task-specific branch lives here; algorithms differ only in :meth:`transition`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

import torch

from mofusion.diffusion.schedule import CosineSchedule

#: model(x_t (B, N, D), t (B, N) long, cond) -> x0 prediction (B, N, D)
Denoise = Callable[[torch.Tensor, torch.Tensor, Any], torch.Tensor]


@dataclass(frozen=True)
class StepContext:
    """Where the loop is: position ``index`` in ``steps``, from step ``t`` to step ``s``."""

    index: int
    t: int
    s: int
    steps: tuple[int, ...]


class SamplerHooks:
    """Override either method; the defaults change nothing."""

    def before_model(self, ctx: StepContext, x_t: torch.Tensor, t: torch.Tensor, cond: Any) -> tuple[torch.Tensor, Any]:
        """Return the per-token steps (B, N) and the conditions for this model call."""
        return t, cond

    def after_model(self, ctx: StepContext, x_t: torch.Tensor, x0: torch.Tensor,
                    transition: Callable[[torch.Tensor], torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Return (x0 prediction, next x); ``transition(x0)`` gives the algorithm's next x."""
        return x0, transition(x0)


class Sampler:
    """Base sampler over a :class:`CosineSchedule`; subclasses implement :meth:`transition`."""

    #: model calls of the default chain; None runs every step T..1
    default_num_steps: int | None = None

    def __init__(self, schedule: CosineSchedule, num_steps: int | None = None):
        self.schedule = schedule
        self.num_steps = self.default_num_steps if num_steps is None else int(num_steps)

    def default_steps(self) -> list[int]:
        """T..1, or the trailing-spaced K-step chain when ``num_steps`` is set."""
        if self.num_steps is None:
            return list(range(self.schedule.T, 0, -1))
        return self.schedule.timesteps(self.num_steps)

    def transition(self, x_t: torch.Tensor, x0: torch.Tensor, t: torch.Tensor, s: torch.Tensor,
                   noise: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    @torch.no_grad()
    def sample(self, model: Denoise, shape: Sequence[int], steps: Sequence[int] | None = None, cond: Any = None,
               hooks: SamplerHooks | None = None, generator: torch.Generator | None = None,
               noise_fn: Callable[[int, tuple], torch.Tensor] | None = None, x_T: torch.Tensor | None = None,
               device=None, dtype=torch.float32) -> torch.Tensor:
        """Run the chain and return x at step 0, (B, N, D).

        ``noise_fn(i, shape)`` supplies the noise of position ``i`` (default: standard
        normal from ``generator``); ``x_T`` the start (default: noise).
        """
        steps = tuple(int(v) for v in (self.default_steps() if steps is None else steps))
        if not steps or max(steps) > self.schedule.T or min(steps) < 1:
            raise ValueError(f"steps must lie in 1..{self.schedule.T}, got {steps[:5]}...")
        hooks = hooks or SamplerHooks()
        shape = tuple(shape)
        if noise_fn is None:
            def noise_fn(i, shp):
                # draw where the generator lives, then move: a CPU generator works for a GPU model
                gdev = generator.device if generator is not None else device
                return torch.randn(shp, generator=generator, device=gdev, dtype=dtype).to(device)
        x = noise_fn(-1, shape) if x_T is None else x_T
        B, N = shape[0], shape[1]
        known = torch.zeros((B, N), dtype=torch.bool, device=x.device)  # tokens the last model call held at step 0
        for i, t in enumerate(steps):
            s = steps[i + 1] if i + 1 < len(steps) else 0
            ctx = StepContext(i, t, s, steps)
            if s > t:
                # a jump back up noises the unknown tokens only; known (step 0) tokens stay clean
                up = self.schedule.renoise(x, torch.full((B, N), t, device=x.device),
                                           torch.full((B, N), s, device=x.device), noise_fn(i, shape))
                x = torch.where(known[..., None], x, up)
                continue
            t_tok = torch.full((B, N), t, dtype=torch.long, device=x.device)
            t_tok, c = hooks.before_model(ctx, x, t_tok, cond)
            known = t_tok == 0
            x0 = model(x, t_tok, c)
            # a token the hook marked known (step 0) stays put; others go to s (never above their own step)
            s_tok = torch.where(t_tok == 0, torch.zeros_like(t_tok), torch.clamp(torch.full_like(t_tok, s), max=t_tok - 1))
            s_tok = s_tok.clamp_min(0)
            if not bool(known.any()) and bool((t_tok == t).all()):
                # every token at the same step: 0-d steps make the transition's coefficients scalars
                t_tok, s_tok = torch.tensor(t, device=x.device), torch.tensor(s, device=x.device)
            xt = x
            z = noise_fn(i, shape) if s > 0 else None

            def transition(pred, xt=xt, t_tok=t_tok, s_tok=s_tok, z=z):
                return self.transition(xt, pred, t_tok, s_tok, z)

            _, x = hooks.after_model(ctx, xt, x0, transition)
        return x
