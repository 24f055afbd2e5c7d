"""IK: targets into the codec, the refinement by hand, and the command read back by joint name."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from mofusion.cli.main import main
from mofusion.skeleton import canonical_skeleton
from mofusion.tasks.ik import (IKTargets, geodesic_deg, heading_from_targets, ik_features, initial_pose, polish,
                               refine, swing_to_targets, target_error)


def _walk(seconds=1.5, fps=30.0):
    from mofusion.data import procedural as P

    spec = P.clip_spec(0, 0)
    return P.generate(P.ClipSpec(0, "walk", seconds, spec.params), fps=fps).motion


def test_full_targets_encode_as_the_codec_does():
    from mofusion.motion.features import FeatureSpec, encode

    m = _walk()
    P = m.positions().double()
    t = IKTargets(P, list(range(22)), m.fps)
    x, known = ik_features(t, m.skeleton)
    spec = FeatureSpec(22)
    ref = encode(m).double()
    for sl in (spec.root_position, spec.positions, spec.root_velocity):
        assert known[:, sl].all()
        torch.testing.assert_close(x[:, sl], ref[:, sl], atol=1e-4, rtol=1e-4)
    assert not known[:, spec.rotations].any()


def test_sparse_heading_from_the_pelvis_trajectory():
    sk = canonical_skeleton()
    N = 40
    root = torch.zeros(N, 3, dtype=torch.float64)
    root[:, 0] = torch.arange(N) / 30.0 * 1.2  # walking along +X at 1.2 m/s: yaw +90 degrees
    t = IKTargets(root[:, None], [0], 30.0)
    yaw = heading_from_targets(t, sk)
    torch.testing.assert_close(yaw, torch.full((N,), np.pi / 2, dtype=torch.float64), atol=1e-6, rtol=0)
    still = IKTargets(torch.zeros(5, 1, 3, dtype=torch.float64), [0], 30.0)
    assert torch.equal(heading_from_targets(still, sk), torch.zeros(5, dtype=torch.float64))
    with pytest.raises(ValueError, match="pelvis"):
        heading_from_targets(IKTargets(torch.zeros(5, 1, 3), [7], 30.0), sk)


def test_refinement_lands_the_targets_from_the_rest_pose():
    m = _walk(1.0)
    sk = m.skeleton
    P = m.positions().double()
    joints = [0, 7, 8, 20, 21, 15]
    t = IKTargets(P[:, joints], joints, m.fps)
    R0, root0 = initial_pose(sk, P.shape[0], "rest", t)
    R, root = refine(sk, t, R0, root0, iters=400, lr=0.02)
    tr = sk.translations(R.shape[0], root)
    from mofusion.skeleton.kinematics import forward_kinematics

    _, Q = forward_kinematics(R, tr, sk.parents)
    e = (Q[:, joints] - P[:, joints]).norm(dim=-1)
    assert float(e.max()) < 1e-6  # metres: the damped least-squares polish closes what Adam leaves

    def worst(**kw):
        R_, root_ = refine(sk, t, R0, root0, iters=400, lr=0.02, **kw)
        _, Q_ = forward_kinematics(R_, sk.translations(R_.shape[0], root_), sk.parents)
        return (Q_[:, joints] - P[:, joints]).norm(dim=-1)

    # Adam alone: from the rest pose a few frames settle in a local optimum (a bent limb the wrong way), or
    # short of a limb near full extension; restarted from their nearest landed frame they land within a
    # centimetre, most to a fraction of a millimetre
    stuck, restarted = worst(restarts=0, polish_iters=0), worst(polish_iters=0)
    assert float(stuck.max()) > 0.01 > float(restarted.max()) and float(restarted.median()) < 1e-3
    assert float(geodesic_deg(R0, R0).max()) < 1e-4
    assert float(geodesic_deg(torch.eye(3)[None], torch.tensor([[[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]])).item()) == pytest.approx(90.0, abs=1e-4)


def test_ik_command_with_the_prior_and_without(tmp_path, tiny_text_ckpt, capsys):
    from mofusion.formats.bvh_motion import save_bvh
    from tests.bvh_oracle import world_by_name

    m = _walk(1.0)
    ref = tmp_path / "ref.bvh"
    save_bvh(ref, m)
    P = m.positions().double().numpy()
    names = ["pelvis", "L_ankle", "R_ankle", "L_wrist", "R_wrist", "head"]
    idx = [m.skeleton.joint_names.index(n) for n in names]
    tj = tmp_path / "t.json"
    tj.write_text(json.dumps({"fps": 30, "unit": "cm", "joints": {n: (P[:, i] * 100).tolist() for n, i in zip(names, idx)}}))
    for method in ("prior", "rest"):
        out = tmp_path / f"{method}.bvh"
        assert main(["ik", "--ckpt", str(tiny_text_ckpt), "--targets", str(tj), "--skeleton", str(ref), "--out", str(out),
                     "--method", method, "--steps", "3", "--iters", "300"]) == 0
        seen = world_by_name(out)
        err = np.array([np.linalg.norm(seen[n] - P[:, i], axis=-1) for n, i in zip(names, idx)])
        assert np.median(err) < 0.005, (method, err.max())  # metres: the targets land
        if method == "prior":  # the prior's start avoids the rest pose's local optima (bent-back limbs)
            assert (err < 0.01).mean() > 0.9, err.max()
    assert "target error mean" in capsys.readouterr().out
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"fps": 30, "joints": {"tail": [[0, 0, 0]]}}))
    assert main(["ik", "--targets", str(bad), "--skeleton", str(ref), "--out", str(tmp_path / "x.bvh"),
                 "--method", "rest"]) == 2
    assert "joint 'tail' is not in the skeleton" in capsys.readouterr().err
    assert main(["ik", "--targets", str(tj), "--skeleton", str(ref), "--out", str(tmp_path / "x.bvh")]) == 2
    assert "needs --ckpt" in capsys.readouterr().err


def test_swing_lands_full_targets_exactly_from_a_random_pose():
    """Every joint a target: the bones swung onto the targets from random rotations land every joint on the
    clip's own positions to 1e-9 m; with sparse targets, joints with no target child keep their local
    rotations exactly."""
    m = _walk(0.5)
    sk = m.skeleton
    P = m.positions().double()
    full = IKTargets(P, list(range(sk.num_joints)), m.fps)
    R0, root0 = initial_pose(sk, P.shape[0], "random", full, seed=3)
    R = swing_to_targets(sk, full, R0)
    assert float(target_error(sk, full, R, root0).max()) < 1e-9
    assert float(target_error(sk, full, R0, root0).max()) > 0.1
    sparse = [0, 7, 8, 10, 11]  # pelvis, ankles, feet: only the ankles have target children
    t = IKTargets(P[:, sparse], sparse, m.fps)
    Rs = swing_to_targets(sk, t, R0)
    others = [j for j in range(sk.num_joints) if j not in (7, 8)]
    assert torch.equal(Rs[:, others], R0[:, others].double())
    assert not torch.allclose(Rs[:, [7, 8]], R0[:, [7, 8]].double())
    # the refinement descends from both starts: with full targets every frame lands (the swung start), from random
    R1, root1 = refine(sk, full, R0, root0, iters=100)
    assert float(target_error(sk, full, R1, root1).max()) < 2e-3



def test_polish_lands_sparse_targets_to_micrometres_and_never_raises_the_error():
    """Damped least squares from the clip's rotations turned 0.15 rad at random (hands, feet, head and the
    pelvis as targets, the limbs near full extension in a walk): every target lands within a micrometre,
    joints with no target below them keep their rotations exactly (their Jacobian columns are zero, so
    the minimal-norm step leaves them), and targets no pose meets (stretched 1.3 times) end no farther off
    than they started."""
    from mofusion.geometry import axis_angle_to_matrix

    m = _walk(1.0)
    sk = m.skeleton
    P = m.positions().double()
    joints = [0, 7, 8, 10, 11, 20, 21, 15]
    t = IKTargets(P[:, joints], joints, m.fps)
    g = torch.Generator().manual_seed(0)
    R0 = m.rotations.double() @ axis_angle_to_matrix(0.15 * torch.randn(P.shape[0], sk.num_joints, 3, generator=g,
                                                                         dtype=torch.float64))
    root0 = P[:, 0]
    assert float(target_error(sk, t, R0, root0).min()) > 0.01
    R, root = polish(sk, t, R0, root0, iters=30)
    assert float(target_error(sk, t, R, root).max()) < 1e-6
    free = [j for j in range(sk.num_joints) if not any(e != j and j in _ancestors(sk, e) for e in joints)]
    assert free and torch.equal(R[:, free], R0[:, free])
    far = IKTargets(1.3 * (P[:, joints] - P[:, :1]) + P[:, :1], joints, m.fps)
    Rf, rootf = polish(sk, far, R0, root0, iters=10)
    assert float(target_error(sk, far, R0, root0).min()) > 0.05
    assert bool((_sse(sk, far, Rf, rootf) <= _sse(sk, far, R0, root0)).all())


def _sse(sk, t, R, root):
    """(N,) the targets' summed squared error (m^2), the quantity :func:`polish` lowers."""
    from mofusion.skeleton.kinematics import forward_kinematics

    tr = sk.translations(R.shape[0], dtype=torch.float64) * sk.unit
    tr[:, 0] = root
    return (forward_kinematics(R, tr, sk.parents)[1][:, t.joints] - t.positions).pow(2).sum((-1, -2))


def _ancestors(sk, j):
    out = []
    while sk.parents[j] >= 0:
        j = sk.parents[j]
        out.append(j)
    return out
