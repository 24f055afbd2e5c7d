"""Beat Alignment Score: hand-made motions whose speed minima sit on the beats (or off them), and the two
variants' different answers to jitter."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mofusion.metrics.dance import BeatAlignmentScore, beat_alignment, kinematic_beats
from mofusion.skeleton import canonical_skeleton

FPS, BPM = 30.0, 120.0  # a beat every 15 frames


def stepping(beats: np.ndarray, seconds: float = 8.0, jitter: float = 0.0) -> np.ndarray:
    """The rest pose travelling forward with speed sin^2(pi u) (u: beats since the first), so it stops
    exactly on every beat; ``jitter`` adds a 7.5 Hz wobble of that many metres."""
    t = np.arange(int(seconds * FPS) + 1) / FPS
    u = (t - beats[0]) * BPM / 60.0
    x = 0.5 * u - np.sin(2 * np.pi * u) / (4 * np.pi)  # d/du = sin^2(pi u)
    x = x + jitter * np.sin(2 * np.pi * 7.5 * t)
    rest = canonical_skeleton().rest_positions()
    P = np.repeat(rest[None], len(t), 0)
    P[..., 2] += x[:, None]
    return P


BEATS = np.arange(10, 230, 15) / FPS


def test_stops_on_the_beats_score_one_in_both_variants():
    kb = kinematic_beats(stepping(BEATS), FPS)
    inner = BEATS[(BEATS > 0.5) & (BEATS < 7.5)]  # away from the ends, where smoothing pads
    kb = kb[(kb > 0.5) & (kb < 7.5)]
    assert np.allclose(kb, inner)  # the minima are the beats, to the frame
    for variant in ("kinematic", "music"):
        assert beat_alignment(kb, inner, variant=variant) == pytest.approx(1.0)
    # half a beat off: exp(-0.25^2 / (2 * 0.1^2)) = exp(-3.125)
    assert beat_alignment(kb, inner + 0.25, variant="kinematic") == pytest.approx(np.exp(-3.125), rel=1e-6)


def test_jitter_costs_the_kinematic_variant_only():
    # unsmoothed speed, so the wobble's minima survive (the default smoothing, 1/6 s, would erase 7.5 Hz)
    clean = kinematic_beats(stepping(BEATS), FPS, smooth_s=0)
    noisy = kinematic_beats(stepping(BEATS, jitter=0.01), FPS, smooth_s=0)
    assert len(noisy) > 1.5 * len(clean)  # spurious minima between the beats
    music, kin = (beat_alignment(noisy, BEATS, variant=v) for v in ("music", "kinematic"))
    assert music > 0.9 and kin < music - 0.2  # every beat still has a stop near it; most stops are off-beat


def test_the_metric_averages_sequences():
    m = BeatAlignmentScore("music")
    m.update([torch.as_tensor(stepping(BEATS)), stepping(BEATS)], [BEATS, BEATS + 0.25], FPS)
    on = beat_alignment(kinematic_beats(stepping(BEATS), FPS), BEATS, variant="music")
    off = beat_alignment(kinematic_beats(stepping(BEATS), FPS), BEATS + 0.25, variant="music")
    assert float(m.compute()) == pytest.approx((on + off) / 2, rel=1e-5)
    with pytest.raises(ValueError, match="variant"):
        BeatAlignmentScore("both")


def test_physical_foot_contact_by_hand():
    from mofusion.metrics.dance import PhysicalFootContact, physical_foot_contact

    feet = (7, 10, 8, 11)  # L_ankle, L_foot, R_ankle, R_foot
    t = np.arange(31) / FPS
    rest = canonical_skeleton().rest_positions()
    # the whole body skating forward with constant acceleration: a_root / max = 1 on every frame, so the
    # score is the mean of (foot displacement per frame)^2 over frames 1..N-2
    skate = np.repeat(rest[None], len(t), 0)
    skate[..., 2] += (1.5 * t ** 2)[:, None]
    x = 1.5 * t ** 2
    expect = np.mean((x[2:] - x[1:-1]) ** 2)
    assert physical_foot_contact(skate, FPS, feet) == pytest.approx(expect, rel=1e-9)
    # the same body with its left foot planted: no cost
    planted = skate.copy()
    planted[:, [7, 10]] = skate[0, [7, 10]]
    assert physical_foot_contact(planted, FPS, feet) == 0.0
    # free fall with sliding feet: the downward acceleration is clamped, nothing pushes: no cost
    fall = np.repeat(rest[None], len(t), 0)
    fall[..., 1] -= (4.9 * t ** 2)[:, None]
    fall[:, [7, 8, 10, 11], 0] += 0.3 * t[:, None]
    assert physical_foot_contact(fall, FPS, feet) == 0.0
    m = PhysicalFootContact()
    m.update([skate, torch.as_tensor(planted)], FPS)
    assert float(m.compute()) == pytest.approx(expect / 2, rel=1e-5)
