"""Zero-shot in-betweening: a pretraining checkpoint never fine-tuned fills a gap by vanilla in-painting."""

from __future__ import annotations

import numpy as np
import pytest

from mofusion.cli.main import main


def test_inbetween_command_on_a_pretraining_checkpoint(tmp_path, tiny_text_ckpt, capsys):
    from mofusion.data import procedural as P
    from mofusion.formats.bvh_motion import save_bvh
    from mofusion.motion.features import resample
    from tests.bvh_oracle import world_by_name

    clip = P.generate(P.clip_spec(0, 0), fps=30.0).motion  # a walk
    src = tmp_path / "walk.bvh"
    save_bvh(src, resample(clip, 12.5))  # the checkpoint's rate
    out = tmp_path / "filled.bvh"
    assert main(["inbetween", "--ckpt", str(tiny_text_ckpt), "--bvh", str(src), "--keep", "0-9,25-40", "--steps", "3",
                 "--post", "vanilla", "--strength", "1", "--out", str(out)]) == 0
    assert "vanilla, 3 steps" in capsys.readouterr().out
    a, b = world_by_name(src), world_by_name(out)
    for n in a:
        np.testing.assert_allclose(b[n][list(range(10)) + list(range(25, 41))],
                                   a[n][list(range(10)) + list(range(25, 41))], atol=1e-3, err_msg=n)
    assert max(np.abs(b[n][10:25] - a[n][10:25]).max() for n in a) > 1e-3  # the gap was re-synthesised
    assert main(["inbetween", "--ckpt", str(tiny_text_ckpt), "--bvh", str(src), "--keep", "0-9,25-40",
                 "--steps", "3", "--out", str(out)]) == 0
    assert "delta, 3 steps" in capsys.readouterr().out  # the zero-shot defaults: delta, from the interpolation
    assert main(["inbetween", "--ckpt", str(tiny_text_ckpt), "--bvh", str(src), "--keep", "0-9,25-40", "--post",
                 "repaint", "--out", str(out)]) == 2
    assert "vanilla or delta" in capsys.readouterr().err


def test_gap_roots_are_integrated_from_the_velocities_and_close_on_the_next_known_frame():
    """A straight walk at 1 m/s along +Z whose gap roots were scrambled: re-integration restores them."""
    import torch

    from mofusion.tasks.inbetween import integrated_gap_roots

    m, x, spec, known = _walk_with_gap(40, 10, 30)
    bad = x.clone()
    bad[0, 10:30, 0] += 3.0  # metres of drift in x
    bad[0, 10:30, 2] -= 2.0
    fixed = integrated_gap_roots(bad, known, m.skeleton, 30.0)
    err = (fixed[0, 10:30, [0, 2]] - x[0, 10:30, [0, 2]]).abs().max()
    assert float(err) < 0.02  # the encoder's own velocities integrate back to its trajectory
    assert torch.equal(fixed[0, known[0]], bad[0, known[0]])
    assert torch.equal(fixed[..., 3:], bad[..., 3:]) and torch.equal(fixed[..., 1], bad[..., 1])


def test_interpolation_guess_slerps_rotations_lerps_the_root_and_rederives_the_rest():
    """Oracle: scipy's Slerp of each joint's rotation across the gap; the positions those of the pose by FK."""
    import torch
    from scipy.spatial.transform import Rotation, Slerp

    from mofusion.geometry import sixd_to_matrix
    from mofusion.motion.features import decode, encode
    from mofusion.tasks.inbetween import interpolation_guess

    m, x, spec, known = _walk_with_gap(30, 8, 20)
    g = interpolation_guess(x, known, m.skeleton, 30.0)
    assert torch.equal(g[known], x[known])
    R = sixd_to_matrix(x[0, :, spec.rotations].reshape(30, 22, 6)).numpy()
    Rg = sixd_to_matrix(g[0, :, spec.rotations].reshape(30, 22, 6)).numpy()
    for j in range(22):
        sl = Slerp([7, 20], Rotation.from_matrix(R[[7, 20], j]))
        np.testing.assert_allclose(Rg[8:20, j], sl(np.arange(8, 20)).as_matrix(), atol=1e-5, err_msg=f"joint {j}")
    w = (torch.arange(8, 20, dtype=torch.float64) - 7) / 13
    lerp = x[0, 7, :3] + w[:, None] * (x[0, 20, :3] - x[0, 7, :3])
    assert torch.allclose(g[0, 8:20, :3], lerp, atol=1e-5)
    # the other slices are the interpolated pose's own, not lerped features
    again = encode(decode(g[0], m.skeleton, 30.0)).double()
    assert torch.allclose(g[0, 8:20, spec.positions], again[8:20, spec.positions], atol=1e-5)
    assert torch.allclose(g[0, 8:19, spec.root_velocity], again[8:19, spec.root_velocity], atol=1e-4)


def test_inbetween_command_strength_on_a_pretraining_checkpoint_only(tmp_path, tiny_text_ckpt, capsys):
    from mofusion.data import procedural as P
    from mofusion.formats.bvh_motion import save_bvh
    from mofusion.motion.features import resample
    from tests.bvh_oracle import world_by_name

    clip = P.generate(P.clip_spec(0, 0), fps=30.0).motion
    src = tmp_path / "walk.bvh"
    save_bvh(src, resample(clip, 12.5))
    out = tmp_path / "filled.bvh"
    assert main(["inbetween", "--ckpt", str(tiny_text_ckpt), "--bvh", str(src), "--keep", "0-9,25-40", "--post",
                 "delta", "--steps", "4", "--strength", "0.3", "--out", str(out)]) == 0
    a, b = world_by_name(src), world_by_name(out)
    assert set(a) == set(b)
    keep = list(range(10)) + list(range(25, 41))
    for n in a:
        np.testing.assert_allclose(b[n][keep], a[n][keep], atol=1e-3, err_msg=n)
    assert main(["inbetween", "--ckpt", str(tiny_text_ckpt), "--bvh", str(src), "--keep", "0-9,25-40",
                 "--strength", "1.5", "--out", str(out)]) == 2
    assert "strength must lie in (0, 1]" in capsys.readouterr().err
    assert main(["inbetween", "--ckpt", str(tiny_text_ckpt), "--bvh", str(src), "--keep", "0-9,25-40", "--steps", "2",
                 "--strength", "1", "--samples", "2", "--out", str(out)]) == 0
    assert "mean of 2 samples" in capsys.readouterr().out
    b = world_by_name(out)
    for n in a:
        np.testing.assert_allclose(b[n][keep], a[n][keep], atol=1e-3, err_msg=n)


def _walk_with_gap(n, lo, hi):
    """A procedural walk at 30 fps: its motion, its first ``n`` frames as features (1, n, D), the feature
    spec, and the known mask (1, n) with frames ``lo:hi`` unknown."""
    import torch

    from mofusion.data import procedural as P
    from mofusion.motion.features import FeatureSpec, encode

    m = P.generate(P.clip_spec(0, 0), fps=30.0).motion
    known = torch.ones(1, n, dtype=torch.bool)
    known[0, lo:hi] = False
    return m, encode(m).double()[None, :n], FeatureSpec(m.skeleton.num_joints), known


def test_a_prior_pretrained_with_clean_spans_gets_its_known_frames_clean_at_step_zero():
    """``ZeroShotInbetween`` reads the prior's pretraining: with ``diffusion.clean_spans`` > 0 every model call
    sees the known frames at step 0 and the gap at the chain's step; with the paper's pretraining the known
    frames are noised to the chain's step too."""
    import torch

    from mofusion.skeleton.canonical import canonical_skeleton
    from mofusion.stages.pretrain import PretrainModule
    from mofusion.tasks.inbetween import ZeroShotInbetween

    m0, x, spec, known = _walk_with_gap(41, 10, 40)
    meta = {"feature_dim": spec.dim, "num_joints": 22, "skeleton": canonical_skeleton().to_dict(), "fps": 30.0}
    for p in (0.0, 0.5):
        m = PretrainModule(model={"layers": 1, "width": 32, "heads": 2, "ffn": 64}, diffusion={"clean_spans": p},
                           optim={"ema_decay": None}, data_meta=meta).eval()
        steps = []
        m.eval_denoiser().register_forward_pre_hook(lambda mod, args: steps.append(args[1].clone()))
        zs = ZeroShotInbetween(m, steps=4, strength=1.0)
        assert zs.step0 is (p > 0)
        out = zs.fill(x, known, generator=torch.Generator().manual_seed(0))
        assert len(steps) == 4 and torch.equal(out[known], x[known])
        for t in steps:
            assert bool((t[~known] >= 1).all())
            assert bool((t[known] == 0).all()) if p > 0 else torch.equal(t[known], t[~known][:1].expand(int(known.sum())))


def test_mean_motion_is_the_chordal_rotation_mean_with_the_pose_rederived():
    """Oracle: scipy's ``Rotation.mean`` (the chordal L2 mean) per joint and frame; the root the mean root;
    positions and velocities those of the mean pose by FK; known frames as the first draw has them."""
    import torch
    from scipy.spatial.transform import Rotation

    from mofusion.geometry import matrix_to_6d, sixd_to_matrix
    from mofusion.motion.features import decode, encode
    from mofusion.tasks.inbetween import mean_motion

    m, x, spec, known = _walk_with_gap(20, 5, 15)
    g = torch.Generator().manual_seed(0)
    draws = []
    for _ in range(3):  # the walk with each joint turned at random by up to about 0.3 rad, and the root moved
        R = sixd_to_matrix(x[0, :, spec.rotations].reshape(20, 22, 6))
        turn = torch.from_numpy(Rotation.from_rotvec(0.17 * torch.randn(20 * 22, 3, generator=g, dtype=torch.float64)
                                                     .numpy()).as_matrix()).reshape(20, 22, 3, 3)
        d = x[0].clone()
        d[:, spec.rotations] = matrix_to_6d(turn @ R).reshape(20, -1)
        d[:, spec.root_position] += 0.1 * torch.randn(20, 3, generator=g, dtype=torch.float64)
        draws.append(encode(decode(d, m.skeleton, 30.0)).double())
    D = torch.stack(draws)[:, None]  # (K, 1, N, D)
    out = mean_motion(D, known, m.skeleton, 30.0)[0]
    Rk = sixd_to_matrix(D[:, 0, :, spec.rotations].reshape(3, 20, 22, 6)).numpy()
    Ro = sixd_to_matrix(out[:, spec.rotations].reshape(20, 22, 6)).numpy()
    for f in range(5, 15):
        for j in range(22):
            want = Rotation.from_matrix(Rk[:, f, j]).mean().as_matrix()
            np.testing.assert_allclose(Ro[f, j], want, atol=1e-6, err_msg=f"frame {f} joint {j}")
    assert torch.allclose(out[5:15, spec.root_position], D[:, 0, 5:15, spec.root_position].mean(0))
    again = encode(decode(out, m.skeleton, 30.0)).double()
    assert torch.allclose(out[5:15, spec.positions], again[5:15, spec.positions], atol=1e-6)
    assert torch.equal(out[known[0]], D[0, 0][known[0]])


def test_zero_shot_samples_average_the_draws_one_after_another():
    """``samples=K``: the mean motion of the K fills that K single-sample calls draw from the same generator."""
    import torch

    from mofusion.skeleton.canonical import canonical_skeleton
    from mofusion.stages.pretrain import PretrainModule
    from mofusion.tasks.inbetween import ZeroShotInbetween, mean_motion, meet_gap_borders

    _, x, spec, known = _walk_with_gap(30, 10, 29)
    meta = {"feature_dim": spec.dim, "num_joints": 22, "skeleton": canonical_skeleton().to_dict(), "fps": 30.0}
    m = PretrainModule(model={"layers": 1, "width": 32, "heads": 2, "ffn": 64}, diffusion={"clean_spans": 0.5},
                       optim={"ema_decay": None}, data_meta=meta).eval()
    one = ZeroShotInbetween(m, steps=3, strength=1.0, blend_s=0.0)
    g = torch.Generator().manual_seed(0)
    draws = torch.stack([one.fill(x, known, generator=g) for _ in range(2)])
    two = ZeroShotInbetween(m, steps=3, strength=1.0, samples=2).fill(x, known, generator=torch.Generator().manual_seed(0))
    want = meet_gap_borders(mean_motion(draws, known, m.skeleton, 30.0), known, m.skeleton, 30.0, 0.25)
    assert torch.allclose(two, want)
    assert not torch.allclose(draws[0], draws[1])
    with pytest.raises(ValueError, match="at least 1 sample"):
        ZeroShotInbetween(m, samples=0)
    with pytest.raises(ValueError, match="border blend"):
        ZeroShotInbetween(m, blend_s=-1)


def test_gap_border_blend_continues_the_kept_step_into_each_gap():
    """``meet_gap_borders``: the first frame into each gap moves by the kept frames' own last step (rotations
    and root), exactly; frames past the blend are the fill's; known frames and ``blend_s`` = 0 leave all as is."""
    import torch

    from mofusion.motion.features import decode
    from mofusion.tasks.inbetween import gap_spans, meet_gap_borders

    m, x, spec, known = _walk_with_gap(60, 10, 40)
    known[0, 50:55] = False  # a second gap
    assert gap_spans(known[0]) == [range(10, 40), range(50, 55)]
    fill = x.clone()
    fill[~known] = x[0, 9]  # a fill that holds the last kept pose: a velocity jump at each gap's start
    out = meet_gap_borders(fill, known, m.skeleton, 30.0, 0.25)
    assert torch.equal(meet_gap_borders(fill, known, m.skeleton, 30.0, 0.0), fill)
    assert torch.equal(out[known], fill[known])
    src, got, held = (decode(v[0], m.skeleton, 30.0) for v in (x, out, fill))
    for lo in (9, 49):  # the kept frame before each gap
        R, Rg = src.rotations.double(), got.rotations.double()
        step = R[lo] @ R[lo - 1].transpose(-1, -2)
        assert torch.allclose(Rg[lo + 1], step @ R[lo], atol=1e-5), lo
        T, Tg = src.translations.double(), got.translations.double()
        assert torch.allclose(Tg[lo + 1, 0], 2 * T[lo, 0] - T[lo - 1, 0], atol=1e-5), lo
    assert torch.allclose(got.rotations[25], held.rotations[25], atol=1e-5)  # mid-gap: the fill's own pose
