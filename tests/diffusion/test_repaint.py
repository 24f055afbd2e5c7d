"""RePaint's resampling step list, and the base sampler walking it (jumps up keep the known tokens)."""

from __future__ import annotations

import pytest
import torch

from mofusion.diffusion import CosineSchedule
from mofusion.diffusion.samplers import RespacedSampler
from mofusion.diffusion.samplers.repaint import repaint_steps


def test_repaint_steps_worked_example():
    assert repaint_steps([10, 8, 6, 4, 2], 2, 2) == [10, 8, 6, 10, 8, 6, 4, 2, 6, 4, 2]
    assert repaint_steps([10, 8, 6, 4, 2], 1, 1) == [10, 8, 6, 4, 2]
    # three repeats of stretches of one transition
    assert repaint_steps([3, 2, 1], 1, 3) == [3, 2, 3, 2, 3, 2, 1, 2, 1, 2, 1]


def test_repaint_model_calls():
    steps = CosineSchedule(200).timesteps(50)
    out = repaint_steps(steps, 5, 3)
    downs = sum(1 for a, b in zip(out, out[1:] + [0]) if b < a)
    # every stretch but the last one (the tail to 0) is walked 3 times
    assert downs == 50 + 2 * 5 * (50 // 5 - 1)
    assert max(out) == steps[0] and min(out) == steps[-1]


def test_repaint_rejects_bad_arguments():
    with pytest.raises(ValueError, match="jump"):
        repaint_steps([3, 2, 1], 0, 2)
    with pytest.raises(ValueError, match="descending"):
        repaint_steps([1, 2, 3], 1, 2)


def test_sampler_follows_a_repaint_list():
    sched = CosineSchedule(20)
    s = RespacedSampler(sched, 5)
    calls = []

    def model(x, t, c):
        calls.append(int(t.flatten()[0]))
        return torch.zeros_like(x)

    steps = repaint_steps(s.default_steps(), 2, 2)
    x = s.sample(model, (1, 3, 2), steps=steps, generator=torch.Generator().manual_seed(0))
    assert torch.isfinite(x).all()
    assert calls == [t for t, nxt in zip(steps, steps[1:] + [0]) if nxt < t]
