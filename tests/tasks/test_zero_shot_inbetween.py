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
