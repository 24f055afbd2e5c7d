"""Beat Alignment Score: hand-made motions whose speed minima sit on the beats (or off them), and the two
variants' different answers to jitter."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mofusion.metrics.dance import BeatAlignmentScore, beat_alignment, beat_scores, kinematic_beats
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


def test_each_beat_is_scored_by_its_nearest_beat_of_the_other_set_by_hand():
    motion, music = np.array([0.0, 0.1, 1.05]), np.array([0.0, 1.0])
    # kinematic: over the motion's beats, distances 0, 0.1, 0.05 -> exp(-d^2 / 0.02)
    np.testing.assert_allclose(beat_scores(motion, music), [1.0, np.exp(-0.5), np.exp(-0.125)])
    # music: over the music's beats, distances 0 and 0.05
    np.testing.assert_allclose(beat_scores(motion, music, variant="music"), [1.0, np.exp(-0.125)])
    assert beat_alignment(motion, music) == pytest.approx((1 + np.exp(-0.5) + np.exp(-0.125)) / 3)
    assert beat_scores(motion, np.zeros(0)).shape == (0,) and beat_alignment(np.zeros(0), music) == 0.0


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


# ------------------------------------------------------------------ AIST++ kinetic and geometric features
from mofusion.metrics import dance as Dm  # noqa: E402


def _kinetic_oracle(P, fps, w=2):
    """A frame-by-frame transcription of fairmotion's KineticFeatures (the acceleration corrected)."""
    dt, N, J = 1 / fps, len(P), P.shape[1]
    out = []
    for j in range(J):
        kh = kv = ke = 0.0
        for i in range(1, N):
            d, c = np.zeros(3), 0
            for o in range(-w, w + 1):
                if i + o - 1 < 0 or i + o >= N:
                    continue
                d += P[i + o, j] - P[i + o - 1, j]
                c += 1
            v = d / (c * dt)
            kh += v[0] ** 2 + v[2] ** 2
            kv += v[1] ** 2
            a, c = np.zeros(3), 0
            for o in range(-w, w + 1):
                if i + o - 1 < 0 or i + o + 1 >= N:
                    continue
                a += (P[i + o + 1, j] - 2 * P[i + o, j] + P[i + o - 1, j]) / dt ** 2
                c += 1
            ke += np.linalg.norm(a / c) if c else 0.0
        out += [kh / (N - 1), kv / (N - 1), ke / (N - 1)]
    return np.array(out)


def test_kinetic_features_match_the_frame_by_frame_reference():
    rng = np.random.default_rng(0)
    P = np.cumsum(rng.normal(0, 0.01, (40, 22, 3)), axis=0)
    np.testing.assert_allclose(Dm.kinetic_features(P, 30.0), _kinetic_oracle(P, 30.0), rtol=1e-5, atol=1e-6)


def test_kinetic_features_of_uniform_motion_by_hand():
    t = np.arange(30) / 30.0
    v = np.array([0.3, -0.2, 0.4])  # m/s
    P = np.zeros((30, 22, 3)) + t[:, None, None] * v
    k = Dm.kinetic_features(P, 30.0).reshape(22, 3)
    np.testing.assert_allclose(k[:, 0], 0.3 ** 2 + 0.4 ** 2, rtol=1e-5)
    np.testing.assert_allclose(k[:, 1], 0.2 ** 2, rtol=1e-5)
    np.testing.assert_allclose(k[:, 2], 0.0, atol=1e-4)


def _pose(lying=False):
    """The canonical rest pose (T-pose) in metres, standing, or rotated to lie face up along z."""
    from mofusion.skeleton.canonical import canonical_skeleton

    sk = canonical_skeleton()
    p = np.zeros((22, 3))
    for j, par in enumerate(sk.parents):
        p[j] = sk.offsets[j] if par < 0 else p[par] + sk.offsets[j]
    p[:, 1] -= p[:, 1].min()
    if lying:
        p = p[:, [0, 2, 1]] * [1, 1, -1]
    return p


def test_geometric_features_by_hand():
    still = np.repeat(_pose()[None], 10, 0)
    g = Dm.geometric_features(still, 30.0)
    assert g.shape == (32,)
    names = {"fast_rwrist": 12, "fast_lwrist": 13, "fast_root": 31, "lying": 28, "rknee_bent": 19, "lwrist_low": 30}
    for k in ("fast_rwrist", "fast_lwrist", "fast_root", "lying"):
        assert g[names[k]] == 0.0, k
    assert g[names["rknee_bent"]] == 0.0  # the straight leg's hip-knee-ankle angle is 180 degrees, outside (0, 110)
    assert g[names["lwrist_low"]] == 0.0  # T-pose wrists are far above 1.2 humerus lengths
    lying = np.repeat(_pose(lying=True)[None], 10, 0)
    assert Dm.geometric_features(lying, 30.0)[names["lying"]] == 1.0
    assert Dm.geometric_features(lying, 30.0)[names["lwrist_low"]] == 1.0
    moving = still + (np.arange(10) / 30.0 * 2.0)[:, None, None] * np.array([1.0, 0, 0])  # 2 m/s, over 2.3 hl/s
    gm = Dm.geometric_features(moving, 30.0)
    assert gm[names["fast_root"]] == 1.0 and gm[names["fast_rwrist"]] == 1.0


def test_feature_fid_and_diversity():
    rng = np.random.default_rng(1)
    real = [np.cumsum(rng.normal(0, 0.01, (40, 22, 3)), 0) for _ in range(6)]
    fid = Dm.DanceFID("kinetic")
    fid.update(real, 30.0, real=True)
    fid.update(real, 30.0)
    assert float(fid.compute()) == pytest.approx(0.0, abs=1e-5)
    fast = [r * 3 for r in real]
    fid2 = Dm.DanceFID("kinetic")
    fid2.update(real, 30.0, real=True)
    fid2.update(fast, 30.0)
    assert float(fid2.compute()) > 10
    div = Dm.DanceDiversity("geometric")
    div.update(real, 30.0, real=True)
    div.update(real[:3], 30.0)
    feats = Dm.normalise_features(np.stack([Dm.geometric_features(r, 30) for r in real]),
                                  np.stack([Dm.geometric_features(r, 30) for r in real[:3]]))[1]
    d = [np.linalg.norm(feats[a] - feats[b]) for a in range(3) for b in range(a + 1, 3)]
    assert float(div.compute()) == pytest.approx(np.mean(d), rel=1e-5)
    with pytest.raises(ValueError, match="at least 2 real"):
        Dm.DanceFID("geometric").compute()
