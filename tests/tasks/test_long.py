"""Long sequences: window plans, in-painted joins that keep the previous window's frames, and the join
discontinuity measured by hand."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mofusion.tasks.long import join_discontinuity, joins, window_starts
from tests.tasks.test_alternating import text_model  # noqa: F401  (the tiny text checkpoint fixture)


def test_window_plans():
    assert window_starts(16, 16, 4) == [0]
    assert window_starts(40, 16, 4) == [0, 12, 24]
    assert window_starts(30, 16, 4) == [0, 12, 14]  # the last window ends at the last frame
    assert joins(40, 16, 4) == [16, 28]
    with pytest.raises(ValueError, match="overlap"):
        window_starts(40, 16, 16)


def test_join_discontinuity_by_hand():
    t = np.arange(30) / 30.0
    P = np.zeros((30, 2, 3))
    P[..., 0] = t[:, None]  # 1 m/s: no acceleration
    P[10:, :, 0] += 0.05  # a 5 cm jump entering frame 10
    at, inside = join_discontinuity(P, 30.0, [10])
    assert inside == pytest.approx(0.0, abs=1e-9)
    assert at == pytest.approx(0.05 * 900, rel=1e-9)  # |second difference| = 5 cm at frames 9 and 10


def test_long_sampling_keeps_each_window_and_inpaints_the_overlap(text_model):  # noqa: F811
    m = text_model
    text = ["a person walks forward"] * 2
    g = lambda: torch.Generator().manual_seed(2)  # noqa: E731
    long = m.sample_long(2, 40, window=16, overlap=4, steps=4, generator=g(), text=text, guidance=2.0)
    first = m.sample(2, 16, steps=4, generator=g(), text=text, guidance=2.0)
    assert long.shape == (2, 40, m.backbone.feature_dim) and torch.isfinite(long).all()
    assert torch.allclose(long[:, :16], first, atol=1e-5)  # the first window, then in-painted windows after it
    naive = m.sample_long(2, 40, window=16, overlap=4, steps=4, generator=g(), text=text, guidance=2.0,
                          independent=True)
    # the naive windows sit at the same places, each sampled alone, so the second overwrites frames 12..15
    assert torch.allclose(naive[:, :12], first[:, :12], atol=1e-5) and not torch.allclose(naive[:, 12:16], first[:, 12:])


def test_generate_long_clips_in_windows(text_model, tmp_path):  # noqa: F811
    from mofusion.cli.main import main

    out = tmp_path / "long"
    assert main(["generate", "--ckpt", str(text_model.path), "--text", "a person walks forward", "--seconds", "4",
                 "--window-seconds", "1.6", "--overlap-seconds", "0.4", "--steps", "2", "--out", str(out),
                 "--no-progress"]) == 0
    (npz,) = sorted(out.glob("*.npz"))
    assert np.load(npz)["positions"].shape[0] == 50  # 4 s at 12.5 fps, in windows of 20 frames
    assert main(["generate", "--ckpt", str(text_model.path), "--text", "a", "--window-seconds", "1",
                 "--overlap-seconds", "1", "--out", str(tmp_path / "bad")]) == 2


def test_long_windows_meet_at_the_joins_by_delta_in_painting(text_model, monkeypatch):  # noqa: F811
    """A stand-in model that predicts the same root ramp in every window (x = 0.1 f in normalised units at
    the window's frame f). Delta in-painting carries each window's offset to the known overlap onto its own
    frames, so the long sequence continues the ramp exactly across every join; vanilla replacement would step
    back by the previous windows' length at each join."""
    m = text_model

    def ramp(x, t, mask):
        out = torch.zeros_like(x)
        out[..., 0] = 0.1 * torch.arange(x.shape[1], dtype=x.dtype, device=x.device)
        return out

    monkeypatch.setattr(m, "_guided", lambda net, num, text, w, music=None: ramp)
    long = m.sample_long(2, 40, window=16, overlap=4, steps=3, generator=torch.Generator().manual_seed(0))
    x = (long[..., 0] - m.backbone.norm_mean[0]) / m.backbone.norm_std[0]
    assert torch.allclose(x, 0.1 * torch.arange(40, dtype=x.dtype).expand(2, 40), atol=1e-4)
