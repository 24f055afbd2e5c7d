"""Beat refinement: the speed measured as the metric measures it (scipy and numpy oracles), the slope signs
by hand, the warp, and a built-in dance retimed onto other beats."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mofusion.tasks.beats import (BeatRefineConfig, beat_objective, beat_refine, gaussian_smooth, mean_joint_speed,
                                  positions_objective, resample, resample_taps, select_on_beats, slope_signs, warp,
                                  warp_time)


@pytest.mark.parametrize("M,sigma", [(40, 5.0), (12, 2.08), (5, 2.0), (30, 0.7)])
def test_the_smoothing_is_scipys_reflecting_gaussian(M, sigma):
    from scipy.ndimage import gaussian_filter1d

    v = torch.randn(3, M, generator=torch.Generator().manual_seed(M), dtype=torch.float64)
    want = gaussian_filter1d(v.numpy(), sigma, axis=1)  # mode reflect, truncate 4: the metric's
    assert np.allclose(gaussian_smooth(v, sigma).numpy(), want, atol=1e-12)


def test_the_speed_is_numpys_gradient_and_the_upsampling_the_benchmarks():
    from mofusion.evaluation.resample import upsample

    P = np.random.default_rng(0).normal(size=(2, 17, 4, 3))
    want = np.linalg.norm(np.gradient(P, axis=1), axis=-1).mean(-1)
    assert np.allclose(mean_joint_speed(torch.from_numpy(P)).numpy(), want, atol=1e-9)
    up = resample(torch.from_numpy(P), resample_taps(17, 12.5, 30.0)).numpy()
    assert all(np.allclose(up[b], upsample(P[b], 12.5, 30.0), atol=1e-12) for b in range(2))


def test_slope_signs_by_hand():
    # beats at 0 and 1 s at 10 fps: slopes sit at frames n + 0.5; rising up to the middle's half frame, falling
    # from it, so the peak is frame 5; after the last beat its interval is mirrored: rising out of it
    assert slope_signs(np.array([0.0, 1.0]), 12, 10.0).tolist() == [1, 1, 1, 1, 1, -1, -1, -1, -1, -1, 1]
    # one beat, or none: no sign
    assert slope_signs(np.array([0.25]), 11, 10.0).abs().sum() == 0 and slope_signs(np.zeros(0), 11, 10.0).abs().sum() == 0
    # interval 2..6 (middle 4, on a frame), mirrored to -2..2 before and 6..10 after, their halves at the beats
    s = slope_signs(np.array([0.2, 0.6]), 11, 10.0)
    assert s.tolist() == [-1, -1, 1, 1, -1, -1, 1, 1, 0, 0]
    # interval 2..5 (middle 3.5, between frames): the slope at 3.5 is free
    assert slope_signs(np.array([0.2, 0.5]), 8, 10.0).tolist() == [0, -1, 1, 0, -1, 1, 0]
    # beats past the clip's end only sign the slopes inside it
    assert slope_signs(np.array([0.2, 0.6, 5.0]), 5, 10.0).tolist() == [-1, -1, 1, 1]


def test_the_warp_is_the_identity_at_zero_exact_on_frames_and_smooth_across_them():
    tau, rate = warp_time(torch.zeros(2, 5, dtype=torch.float64))
    assert torch.equal(tau, torch.arange(6.0, dtype=torch.float64).expand(2, 6)) and torch.equal(rate, torch.ones(2, 5))
    tau, rate = warp_time(torch.randn(2, 5, dtype=torch.float64))
    assert float(tau[:, -1].sub(5).abs().max()) == 0 and bool((rate > 0).all()) and bool((tau[:, 1:] > tau[:, :-1]).all())
    x = torch.randn(1, 6, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(warp(x, torch.arange(6.0, dtype=torch.float64)[None]), x, rtol=0, atol=1e-12)
    # Catmull-Rom: a linear sequence inside the clip is reproduced, and at 0.5 between the ends by hand
    lin = torch.arange(18.0, dtype=torch.float64).view(1, 6, 3)
    assert torch.allclose(warp(lin, torch.tensor([[1.5, 3.25]], dtype=torch.float64)), lin[:, [1, 3]] + torch.tensor([1.5, 0.75])[None, :, None])
    assert float(warp(lin, torch.tensor([[0.5]], dtype=torch.float64))[0, 0, 0]) == pytest.approx(0.5 * (1.5 + 1.5 - 0.375))
    grads = []
    for t in (2 - 1e-9, 2.0, 2 + 1e-9):  # the derivative in tau is continuous across a frame
        tt = torch.tensor([[t]], dtype=torch.float64, requires_grad=True)
        grads.append(torch.autograd.grad(warp(x, tt).sum(), tt)[0].item())
    assert max(grads) - min(grads) < 1e-6


def _dances(n: int, fps: float = 12.5, seconds: float = 6.0):
    """Built-in dances at 120, 112, ... bpm (their canonical features), and beats of another song: 100 bpm from
    0.15 s."""
    from mofusion.data import procedural as P
    from mofusion.motion.features import encode

    xs = []
    for i in range(n):
        spec = P.clip_spec(i, 3, kinds=("dance",))
        params = {**spec.params, "bpm": 120.0 - 8 * i, "offset": 0.3}
        xs.append(encode(P.generate(P.ClipSpec(i, "dance", seconds, params), fps=fps).motion))
    return torch.stack(xs), np.arange(0.15, seconds, 0.6)


def _bas(x: torch.Tensor, beats: np.ndarray, fps: float = 12.5) -> tuple[float, float]:
    from mofusion.evaluation.resample import upsample
    from mofusion.metrics.dance import beat_alignment, kinematic_beats
    from mofusion.motion.features import decode
    from mofusion.skeleton import canonical_skeleton

    P = upsample(decode(x.double(), canonical_skeleton(), fps).positions().numpy(), fps, 30.0)
    kb = kinematic_beats(P, 30.0)
    return beat_alignment(kb, beats, 0.1, "kinematic"), beat_alignment(kb, beats, 0.1, "music")


def test_a_dance_retimed_onto_other_beats_keeps_its_poses_and_ends():
    from mofusion.motion.features import FeatureSpec
    from mofusion.skeleton import canonical_skeleton

    x, beats = _dances(3)
    skel = canonical_skeleton()
    r = beat_refine(x, skel, 12.5, [beats] * 3)
    before = [_bas(x[b], beats) for b in range(3)]
    after = [_bas(r.features[b], beats) for b in range(3)]
    for (k0, m0), (k1, m1) in zip(before, after):
        assert k1 > max(k0 + 0.15, 0.9) and m1 > max(m0 + 0.15, 0.75)
    assert bool((r.hinge_after < 0.5 * r.hinge_before).all())
    # a time warp: monotonic, the ends held, every frame a blend of two neighbouring frames of the sample
    assert bool((r.rate > 0).all()) and float(r.time[:, 0].abs().max()) == 0 and float(r.time[:, -1].sub(x.shape[1] - 1).abs().max()) < 1e-9
    pose = slice(0, FeatureSpec.from_dim(x.shape[-1]).root_velocity.start)  # the velocities follow the new timing
    assert torch.allclose(r.features[:, [0, -1], pose], x[:, [0, -1], pose], atol=1e-5)
    assert 0 < float(r.displacement.max()) < 0.2  # metres
    # batched equals one at a time
    one = beat_refine(x[2:], skel, 12.5, [beats])
    assert torch.allclose(one.features, r.features[2:], atol=1e-6) and torch.allclose(one.time, r.time[2:], atol=1e-6)


def _dance_at(bpm: float, offset: float, index: int, fps: float = 12.5, seconds: float = 6.0) -> torch.Tensor:
    from mofusion.data import procedural as P
    from mofusion.motion.features import encode

    spec = P.clip_spec(index, 3, kinds=("dance",))
    params = {**spec.params, "bpm": bpm, "offset": offset}
    return encode(P.generate(P.ClipSpec(index, "dance", seconds, params), fps=fps).motion)


def test_best_of_k_keeps_the_candidate_that_pauses_on_the_beats_and_moves_nothing():
    from mofusion.skeleton import canonical_skeleton

    skel = canonical_skeleton()
    # two dances, each with three candidates: at another tempo, half a beat late, and on the song's own beats
    # (120 bpm from 0.3 s, and 100 bpm from 0.2 s); the one on the beats sits at another place in each row
    songs = [(120.0, 0.3), (100.0, 0.2)]
    beats = [np.arange(o, 6.0, 60.0 / b) for b, o in songs]
    rows = [[_dance_at(90.0, 0.3, 0), _dance_at(120.0, 0.3 + 0.25, 1), _dance_at(120.0, 0.3, 2)],
            [_dance_at(100.0, 0.2, 3), _dance_at(140.0, 0.2, 4), _dance_at(100.0, 0.2 + 0.3, 5)]]
    x = torch.stack([torch.stack(r) for r in rows])  # (2, 3, N, D)
    sel = select_on_beats(x, skel, 12.5, beats)
    assert sel.index.tolist() == [2, 0] and sel.objective.shape == (2, 3)
    # the choice is the best candidate by the metric too, in both variants
    for b in range(2):
        scores = [_bas(x[b, c], beats[b]) for c in range(3)]
        c = int(sel.index[b])
        assert all(scores[c][0] > scores[o][0] and scores[c][1] > scores[o][1] for o in range(3) if o != c), scores
    # nothing is moved: the kept dance is the sample itself, bit for bit
    assert torch.equal(sel.take(x), x[torch.arange(2), sel.index])
    # the objective is the refinement's own, before it moves anything, and batched equals one at a time
    flat = x.reshape(6, *x.shape[2:])
    per = [b for b in beats for _ in range(3)]
    want = beat_refine(flat, skel, 12.5, per, BeatRefineConfig(iters=0)).hinge_before
    assert torch.allclose(beat_objective(flat, skel, 12.5, per), want, rtol=0, atol=1e-12)
    assert torch.allclose(select_on_beats(x[1:], skel, 12.5, beats[1:]).objective, sel.objective[1:], rtol=0, atol=1e-12)
    # the same objective from the benchmark's 30 fps positions (linearly upsampled, as the objective resamples)
    from mofusion.evaluation.resample import upsample
    from mofusion.motion.features import decode

    P30 = torch.from_numpy(np.stack([upsample(decode(f.double(), skel, 12.5).positions().numpy(), 12.5, 30.0)
                                     for f in flat]))
    assert torch.allclose(positions_objective(P30, 30.0, per), want, rtol=1e-6, atol=1e-8)
    # fewer than two beats: every candidate scores 0, and the first is kept
    none = select_on_beats(x, skel, 12.5, [np.array([1.0]), np.zeros(0)])
    assert none.index.tolist() == [0, 0] and float(none.objective.abs().max()) == 0
    with pytest.raises(ValueError, match="1 beat lists for 2 dances"):
        select_on_beats(x, skel, 12.5, beats[:1])


def test_without_two_beats_or_steps_the_sample_is_unchanged_and_bad_input_is_named():
    from mofusion.skeleton import canonical_skeleton

    x, beats = _dances(2, seconds=3.0)
    skel = canonical_skeleton()
    r = beat_refine(x, skel, 12.5, [np.array([1.0]), beats])
    assert torch.equal(r.features[0], x[0]) and not torch.equal(r.features[1], x[1])
    assert float(r.displacement[0]) == 0 and torch.equal(r.rate[0], torch.ones_like(r.rate[0]))
    assert torch.equal(beat_refine(x, skel, 12.5, [beats, beats], BeatRefineConfig(iters=0)).features, x)
    with pytest.raises(ValueError, match="1 beat lists for 2 samples"):
        beat_refine(x, skel, 12.5, [beats])
    with pytest.raises(ValueError, match="needs D="):
        beat_refine(x[..., :-3], skel, 12.5, [beats, beats])
    with pytest.raises(ValueError, match="lr and fps > 0"):
        BeatRefineConfig(lr=0.0)


def test_clips_of_one_and_two_frames_and_beats_past_the_end():
    from mofusion.skeleton import canonical_skeleton

    x, beats = _dances(1, seconds=3.0)
    skel = canonical_skeleton()
    for n in (1, 2, 3):
        r = beat_refine(x[:, :n], skel, 12.5, [beats])
        assert r.time.shape == (1, n) and r.rate.shape == (1, n - 1) and r.features.shape == x[:, :n].shape
        assert float(r.time[0, -1]) == n - 1
        if n < 3:
            assert torch.equal(r.features, x[:, :n])  # nothing to retime
    late = beat_refine(x, skel, 12.5, [np.array([0.6, 1.2, 9.0, 9.6])])  # two beats inside, two past the end
    assert late.time.shape == (1, x.shape[1]) and float(late.hinge_after[0]) <= float(late.hinge_before[0])
    assert not torch.equal(late.features, x)


def test_the_objective_never_ends_higher_a_sample_that_would_is_kept_as_sampled():
    from mofusion.skeleton import canonical_skeleton

    x, beats = _dances(3, seconds=3.0)
    skel = canonical_skeleton()
    kept = 0
    for cfg in (BeatRefineConfig(iters=1, lr=0.5), BeatRefineConfig(iters=3, lr=2.0), BeatRefineConfig(iters=20)):
        r = beat_refine(x, skel, 12.5, [beats] * 3, cfg)
        assert bool((r.hinge_after <= r.hinge_before).all())
        for b in range(3):
            if float(r.displacement[b]) == 0:  # kept: exactly the sample, at its own times
                kept += 1
                assert torch.equal(r.features[b], x[b]) and torch.equal(r.rate[b], torch.ones_like(r.rate[b]))
                assert float(r.hinge_after[b]) == float(r.hinge_before[b])
    assert kept > 0  # the big steps overshoot somewhere


def _beat_column(beats_s: np.ndarray, frames: int, fps: float = 12.5) -> torch.Tensor:
    col = torch.zeros(frames, dtype=torch.bool)
    col[np.rint(np.asarray(beats_s) * fps).astype(int).clip(0, frames - 1)] = True
    return col


def test_the_training_hinge_is_the_refinements_own_per_slope_and_ignores_padding():
    from mofusion.skeleton import canonical_skeleton
    from mofusion.tasks.beats import beat_hinge, slope_signs

    x, _ = _dances(2)
    skel = canonical_skeleton()
    N = x.shape[1]
    # the dances' own beats (120 and 112 bpm from 0.3 s) and another song's (100 bpm from 0.15 s), as columns
    own = [np.arange(0.3, 6.0, 60 / bpm) for bpm in (120.0, 112.0)]
    cols = torch.stack([_beat_column(b, N) for b in own])
    other = torch.stack([_beat_column(np.arange(0.15, 6.0, 0.6), N)] * 2)
    cfg = BeatRefineConfig(margin=0.01)
    h_own, h_other = beat_hinge(x, skel, 12.5, cols, cfg=cfg), beat_hinge(x, skel, 12.5, other, cfg=cfg)
    assert bool((h_own < 0.5 * h_other).all()), (h_own, h_other)  # a dance pauses on its own beats
    # the refinement's objective (summed over slopes) on the same beats, divided by the signed slopes
    beats_s = [np.flatnonzero(c.numpy()) / 12.5 for c in other]
    ref = beat_refine(x, skel, 12.5, beats_s, BeatRefineConfig(iters=0, margin=0.01))
    M = int(np.floor((N - 1) / 12.5 * 30 + 1e-9)) + 1
    count = torch.tensor([float((slope_signs(b, M, 30.0) != 0).sum()) for b in beats_s])
    assert torch.allclose(h_other.double(), ref.hinge_before / count, rtol=1e-4)
    # padding: a window measured on its valid frames, whatever the padded frames hold; batched equals alone
    L = 60
    pad = x.clone().float()
    pad[1, L:] = torch.randn_like(pad[1, L:])
    mask = torch.ones(2, N, dtype=torch.bool)
    mask[1, L:] = False
    h_pad = beat_hinge(pad, skel, 12.5, other, mask, cfg)
    alone = beat_hinge(x[1:, :L], skel, 12.5, other[1:, :L], cfg=cfg)
    assert torch.allclose(h_pad[1], alone[0], rtol=1e-5) and torch.allclose(h_pad[0], h_other[0], rtol=1e-5)
    # fewer than two beats: 0; a gradient reaches the features; bad shapes are named
    one = torch.zeros(1, N, dtype=torch.bool)
    one[0, 10] = True
    assert float(beat_hinge(x[:1], skel, 12.5, one, cfg=cfg)) == 0.0
    xg = x.clone().float().requires_grad_(True)
    beat_hinge(xg, skel, 12.5, other, cfg=cfg).sum().backward()
    assert float(xg.grad.abs().sum()) > 0
    with pytest.raises(ValueError, match="beats have shape"):
        beat_hinge(x, skel, 12.5, other[:, :10])
    # root_relative: the body's travel across the floor changes the world term, not the root-relative one
    from mofusion.motion.features import FeatureSpec

    rp = FeatureSpec.from_dim(x.shape[-1]).root_position
    moved = x.clone().float()
    moved[..., rp.start] += torch.linspace(0, 3.0, N) + 0.2 * torch.sin(torch.linspace(0, 20.0, N))
    rel = beat_hinge(x.float(), skel, 12.5, other, cfg=cfg, root_relative=True)
    assert torch.allclose(beat_hinge(moved, skel, 12.5, other, cfg=cfg, root_relative=True), rel, rtol=1e-4)
    assert not torch.allclose(beat_hinge(moved, skel, 12.5, other, cfg=cfg), h_other, rtol=1e-2)


def test_the_training_hinge_cannot_be_lowered_by_dancing_faster():
    """Every position scaled by c (every speed c times, the timing the same) scores the same hinge; with the
    mean speed in the gradient (the training term) the derivative in c is 0, with it detached (the refinement's
    fit, where a warp cannot change the pace) it is not: a denoiser trained on that one learnt to dance faster."""
    from mofusion.motion.features import decode
    from mofusion.skeleton import canonical_skeleton
    from mofusion.tasks.beats import _hinge, resample_taps, slope_signs

    x, beats = _dances(1)
    P = decode(x[0].double(), canonical_skeleton(), 12.5).positions()[None]
    taps = resample_taps(P.shape[1], 12.5, 30.0)
    S = slope_signs(beats, len(taps[0]), 30.0)[None].double()
    cfg = BeatRefineConfig(margin=0.05)
    grads = {}
    for detach in (True, False):
        c = torch.tensor(1.0, dtype=torch.float64, requires_grad=True)
        h = _hinge(c * P, taps, S, cfg, detach_scale=detach)
        assert torch.allclose(h, _hinge(3.0 * P, taps, S, cfg, detach_scale=detach))
        grads[detach] = float(torch.autograd.grad(h.sum(), c)[0])
    assert abs(grads[False]) < 1e-9 * max(1.0, float(h)) and abs(grads[True]) > 1e-4, grads
