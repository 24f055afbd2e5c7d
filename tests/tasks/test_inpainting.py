"""In-painting post-processors: the bracket interpolation, delta in-painting's algebra, the hooks."""

from __future__ import annotations

import math

import torch
from scipy.spatial.transform import Rotation

from mofusion.diffusion import CosineSchedule
from mofusion.diffusion.samplers import RespacedSampler
from mofusion.geometry import matrix_to_6d, sixd_to_matrix
from mofusion.tasks.inpainting import (
    FeatureLayout,
    KnownFrames,
    bracket,
    delta_correct,
    inpaint,
)


def _layout(J=2, extra=3):
    D = 6 * J + extra
    return FeatureLayout(slice(0, 6 * J), torch.zeros(D), torch.ones(D)), D


def _random_features(B, N, J, extra, seed=0):
    R = torch.as_tensor(Rotation.random(B * N * J, random_state=seed).as_matrix(), dtype=torch.float32)
    rot = matrix_to_6d(R).reshape(B, N, 6 * J)
    return torch.cat([rot, torch.randn(B, N, extra, generator=torch.Generator().manual_seed(seed))], -1)


def test_bracket_by_hand():
    m = torch.tensor([[1, 1, 0, 0, 0, 1, 0]]).bool()
    prev, nxt, w = bracket(m)
    assert prev.tolist() == [[0, 1, 1, 1, 1, 5, 5]]
    assert nxt.tolist() == [[0, 1, 5, 5, 5, 5, 5]]
    assert torch.allclose(w, torch.tensor([[0, 0, 0.25, 0.5, 0.75, 0, 0]]))
    # before the first known frame: hold it
    prev, nxt, w = bracket(torch.tensor([[0, 0, 1]]).bool())
    assert prev.tolist() == nxt.tolist() == [[2, 2, 2]] and torch.all(w == 0)


def test_delta_is_exact_at_known_frames_and_continuous():
    B, N, J = 2, 9, 2
    layout, D = _layout(J)
    known = KnownFrames(_random_features(B, N, J, 3, seed=1), torch.tensor([[1, 1, 1, 0, 0, 0, 0, 0, 1]] * B).bool())
    pred = _random_features(B, N, J, 3, seed=2)
    out = delta_correct(pred, known, layout)
    assert torch.allclose(out[known.mask], known.values[known.mask])
    # gap frames: linear part = pred + lerp of the border offsets
    off_a = known.values[:, 2, 6 * J:] - pred[:, 2, 6 * J:]
    off_b = known.values[:, 8, 6 * J:] - pred[:, 8, 6 * J:]
    for i in range(3, 8):
        w = (i - 2) / 6
        assert torch.allclose(out[:, i, 6 * J:], pred[:, i, 6 * J:] + (1 - w) * off_a + w * off_b, atol=1e-5)


def test_delta_removes_a_constant_rotation_and_offset():
    """A prediction that is the truth rotated by a constant R_c (on the left) and shifted by a constant
    comes back as the truth: I(R_k) I(R_p)^-1 R_p = R_k when R_p = R_c R_k along the whole window."""
    N, J = 8, 2
    layout, D = _layout(J)
    # a smooth truth: rotations about a fixed axis with angles linear in time, so slerp is exact
    ang = torch.linspace(0.0, 1.2, N)
    R = torch.as_tensor(Rotation.from_rotvec((ang[:, None] * torch.tensor([[0.0, 0.6, 0.8]])).numpy()).as_matrix(),
                        dtype=torch.float64)
    truth_rot = matrix_to_6d(R)[:, None].expand(N, J, 6).reshape(1, N, 6 * J)
    lin = torch.stack([ang, 2 * ang, -ang], -1)[None].double()
    truth = torch.cat([truth_rot, lin], -1).float()
    Rc = torch.as_tensor(Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix(), dtype=torch.float64)
    pred_rot = matrix_to_6d(Rc @ R)[:, None].expand(N, J, 6).reshape(1, N, 6 * J)
    pred = torch.cat([pred_rot, lin + 0.7], -1).float()
    mask = torch.tensor([[1, 1, 0, 0, 0, 0, 0, 1]]).bool()
    out = delta_correct(pred, KnownFrames(truth, mask), layout)
    assert torch.allclose(sixd_to_matrix(out[..., :12].reshape(1, N, J, 6)).double(),
                          sixd_to_matrix(truth[..., :12].reshape(1, N, J, 6)).double(), atol=1e-5)
    assert torch.allclose(out[..., 12:], truth[..., 12:], atol=1e-5)


def test_batched_equals_unbatched():
    B, N, J = 3, 7, 2
    layout, D = _layout(J)
    vals, pred = _random_features(B, N, J, 3, seed=3), _random_features(B, N, J, 3, seed=4)
    mask = torch.rand(B, N, generator=torch.Generator().manual_seed(0)) > 0.5
    mask[:, 0] = True
    out = delta_correct(pred, KnownFrames(vals, mask), layout)
    for b in range(B):
        one = delta_correct(pred[b: b + 1], KnownFrames(vals[b: b + 1], mask[b: b + 1]), layout)
        assert torch.allclose(out[b: b + 1], one, atol=1e-6)


def _chain(steps):
    """A T=20 cosine chain respaced to ``steps``, a one-joint layout (D features), known values (2, 6, D) and
    their mask (2, 6): frames 0, 1 and 5 known."""
    sched = CosineSchedule(20)
    B, N, J = 2, 6, 1
    layout, D = _layout(J, extra=2)
    mask = torch.tensor([[1, 1, 0, 0, 0, 1]] * B).bool()
    return sched, RespacedSampler(sched, steps), layout, D, _random_features(B, N, J, 2, seed=5), mask


def test_hooks_feed_known_tokens_clean_at_step_zero():
    sched, sampler, layout, D, values, mask = _chain(5)
    seen = []

    def model(x, t, c):
        seen.append((t.clone(), x.clone()))
        return torch.zeros_like(x)

    for post in ("vanilla", "repaint", "delta"):
        seen.clear()
        out = inpaint(model, sampler, KnownFrames(values, mask), post, layout=layout,
                      generator=torch.Generator().manual_seed(0), repaint_jump=2, repaint_repeats=2)
        assert torch.allclose(out[mask], values[mask], atol=1e-6), post
        for t, x in seen:
            assert bool((t[mask] == 0).all()) and bool((t[~mask] > 0).all()), post
            assert torch.allclose(x[mask], values[mask], atol=1e-6), post  # clean known tokens at every call
        calls = len(seen)
        # repaint: stretches ending at positions 2 and 4 (of 5) are walked twice: 2 x 2 more calls
        assert calls == (5 if post != "repaint" else 5 + 2 * 2), (post, calls)
    # delta keeps the gap continuous with the known frames where vanilla jumps: with a zero prediction,
    # vanilla's gap is exactly 0 while delta's moves between the border values
    g = torch.Generator().manual_seed(0)
    d = inpaint(lambda x, t, c: torch.zeros_like(x), sampler, KnownFrames(values, mask), "delta", layout=layout, generator=g)
    i = 6  # past the one joint's 6D rotation
    expect = values[:, 1, i:] + (values[:, 5, i:] - values[:, 1, i:]) * 0.25
    assert torch.allclose(d[:, 2, i:], expect, atol=1e-5)
    assert math.isfinite(float(d.abs().sum()))


def test_delta_leaves_kept_slices_as_predicted():
    J = 1
    layout, D = _layout(J, extra=3)
    keep = FeatureLayout(layout.rotations, layout.mean, layout.std, keep=(slice(6, 9),))
    vals, pred = _random_features(1, 6, J, 3, seed=7), _random_features(1, 6, J, 3, seed=8)
    mask = torch.tensor([[1, 1, 0, 0, 0, 1]]).bool()
    out = delta_correct(pred, KnownFrames(vals, mask), keep)
    assert torch.equal(out[..., 6:9], pred[..., 6:9])
    assert torch.allclose(out[..., :6], delta_correct(pred, KnownFrames(vals, mask), layout)[..., :6])


def test_delta_hook_shares_the_known_interpolation_across_steps():
    from mofusion.tasks.inpainting import DeltaInpainting, interpolate_known

    B, N, J = 2, 9, 2
    layout, D = _layout(J)
    known = KnownFrames(_random_features(B, N, J, 3, seed=3), torch.tensor([[1, 1, 0, 0, 0, 0, 0, 1, 1]] * B).bool())
    hook = DeltaInpainting(known, layout)
    lin, R = interpolate_known(known.values, known.mask, layout)
    assert torch.equal(hook.known_interp[0], lin) and torch.equal(hook.known_interp[1], R)
    for seed in (4, 5):  # two different predictions: the cached path is the uncached one exactly
        pred = _random_features(B, N, J, 3, seed=seed)
        assert torch.equal(hook.correct(pred), delta_correct(pred, known, layout).to(pred.dtype))


def test_delta_with_a_per_feature_mask_copies_whole_features_and_interpolates_the_edited_ones():
    from mofusion.tasks.inpainting import DeltaInpainting

    B, N, J = 1, 9, 2
    layout, D = _layout(J)
    values = _random_features(B, N, J, 3, seed=6)
    frames = torch.tensor([[1, 1, 1, 0, 0, 0, 0, 1, 1]]).bool()
    mask = torch.ones(B, N, D, dtype=torch.bool)
    edited = list(range(6, 12)) + [12]  # the second joint's rotation and one extra feature
    mask[:, :, edited] = frames[..., None]
    hook = DeltaInpainting(KnownFrames(values, mask), layout)
    pred = _random_features(B, N, J, 3, seed=7)
    out = hook.correct(pred)
    whole = [d for d in range(D) if d not in edited]
    assert torch.equal(out[..., whole], values[..., whole])  # unselected features exactly as given
    ref = delta_correct(pred, KnownFrames(values, frames), layout)
    assert torch.allclose(out[..., edited], ref[..., edited])
    assert torch.allclose(out[frames][:, edited], values[frames][:, edited])
    bad = mask.clone()
    bad[:, 4, 13] = False  # another feature with another range of frames
    import pytest

    with pytest.raises(ValueError, match="share one range"):
        DeltaInpainting(KnownFrames(values, bad), layout)


def test_strength_starts_part_way_from_the_guess_and_runs_the_chain_below_it():
    """SDEdit: strength 0.5 of a 10-step chain over T=20 runs steps 10, 8, 6, 4, 2 from the guess noised to 10."""
    import pytest

    sched, sampler, layout, D, values, mask = _chain(10)
    B, N = mask.shape
    guess = _random_features(B, N, 1, 2, seed=6)
    for step0 in (True, False):
        seen = []

        def model(x, t, c):
            seen.append((t.clone(), x.clone()))
            return guess.clone()  # a denoiser that always predicts the guess

        out = inpaint(model, sampler, KnownFrames(values, mask), "vanilla", step0=step0,
                      generator=torch.Generator().manual_seed(0), strength=0.5, init=guess)
        assert [int(t[~mask].max()) for t, _ in seen] == [10, 8, 6, 4, 2]
        noise = torch.randn((B, N, D), generator=torch.Generator().manual_seed(0))
        start = sched.q_sample(guess, torch.full((B, N), 10), noise)  # the first draw noises the guess
        assert torch.allclose(seen[0][1][~mask], start[~mask], atol=1e-6)
        if step0:
            assert torch.allclose(seen[0][1][mask], values[mask], atol=1e-6)
        # the chain ends on the prediction: the guess in the gap, the known values at the known frames
        assert torch.allclose(out[~mask], guess[~mask], atol=1e-5) and torch.allclose(out[mask], values[mask], atol=1e-6)
    # strength 1 is the plain chain, draw for draw
    a = inpaint(lambda x, t, c: x * 0.5, sampler, KnownFrames(values, mask), "delta", layout=layout,
                generator=torch.Generator().manual_seed(1))
    b = inpaint(lambda x, t, c: x * 0.5, sampler, KnownFrames(values, mask), "delta", layout=layout,
                generator=torch.Generator().manual_seed(1), strength=1.0, init=guess)
    assert torch.equal(a, b)
    with pytest.raises(ValueError, match="strength must lie in"):
        inpaint(model, sampler, KnownFrames(values, mask), "vanilla", strength=0.0, init=guess)
    with pytest.raises(ValueError, match="pass init"):
        inpaint(model, sampler, KnownFrames(values, mask), "vanilla", strength=0.5)
