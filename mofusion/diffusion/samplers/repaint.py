"""RePaint's resampling schedule (Lugmayr et al. 2022, Algorithm 1 and sec. 4.2) as a step list.

The base sampler already handles a list that goes back up: ``s > t`` draws
``x_s ~ q(x_s | x_t)`` for the unknown tokens with no model call, known tokens stay
clean. RePaint is then only this list: walk down the chain, and every ``jump``
positions go back up ``jump`` positions, ``repeats - 1`` times, before going on, so
each stretch of the chain is denoised ``repeats`` times and the unknown region keeps
being re-harmonised with the known one. ``jump = 1, repeats = 1`` is the plain chain.
"""

from __future__ import annotations

from typing import Sequence


def repaint_steps(steps: Sequence[int], jump: int, repeats: int) -> list[int]:
    """The chain ``steps`` (descending, e.g. :meth:`CosineSchedule.timesteps`) with RePaint's jumps.

    After each stretch of ``jump`` transitions (landing at ``steps[i + 1]``) the list jumps back up
    to the stretch's top and walks it down again, ``repeats - 1`` times; the last stretch (to 0) is
    not redone. ``[10, 8, 6, 4, 2]`` with jump 2, repeats 2 gives
    ``[10, 8, 6, 10, 8, 6, 4, 2, 6, 4, 2]``. Model calls: ``len(steps)`` plus ``(repeats - 1) * jump``
    per redone stretch.
    """
    steps = [int(s) for s in steps]
    if jump < 1 or repeats < 1:
        raise ValueError(f"RePaint needs jump >= 1 and repeats >= 1, got jump={jump}, repeats={repeats}")
    if any(a <= b for a, b in zip(steps, steps[1:])):
        raise ValueError("repaint_steps: the base chain must be strictly descending")
    K = len(steps)
    out: list[int] = []
    for i in range(K):
        out.append(steps[i])
        if (i + 1) % jump == 0 and i + 1 < K:
            bottom = steps[i + 1]
            stretch = steps[i - jump + 1: i + 1]  # the stretch's top down to steps[i]
            for _ in range(repeats - 1):
                out.append(bottom)  # finish the descent, then jump back up to the top and walk down again
                out.extend(stretch)
    return out
