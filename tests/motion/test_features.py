"""Feature codec: decode(encode) on real clips, normaliser, resampling, contacts."""

import math

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from mofusion.geometry import matrix_to_quat
from mofusion.motion import FeatureSpec, Normalizer, decode, encode, fk_consistency, foot_contacts, integrate_root, resample
from mofusion.motion.features import heading_angle
from mofusion.skeleton import Motion, canonical_skeleton
from mofusion.formats.bvh_motion import load_bvh
from mofusion.skeleton.retarget import RetargetPlan, retarget
from tests.conftest import bandai_files, cmu_files


def test_spec_width_from_skeleton():
    spec = FeatureSpec.for_skeleton(canonical_skeleton())
    assert spec.dim == 3 + 6 * 22 + 3 * 22 + 3 == 204
    s = spec.slices()
    assert s["rotations"] == slice(3, 135) and s["positions"] == slice(135, 201) and s["root_velocity"] == slice(201, 204)
    assert int(spec.rotation_mask().sum()) == 132


def test_decode_encode_reproduces_fk_on_real_clips():
    for path in [bandai_files()[3], bandai_files()[400], cmu_files()[4]]:
        m = load_bvh(path)
        plan = RetargetPlan.fit(m.skeleton, [m])
        for motion in (m, retarget(m, plan)):
            x = encode(motion)
            assert x.shape == (motion.num_frames, FeatureSpec.for_skeleton(motion.skeleton).dim)
            d = decode(x, motion.skeleton, motion.fps)
            P = motion.positions() * motion.skeleton.unit
            assert (d.positions() - P).abs().max() < 1e-5
            assert fk_consistency(x.double(), motion.skeleton).max() < 1e-5
            spec = FeatureSpec.for_skeleton(motion.skeleton)
            yaw0 = heading_angle(motion.skeleton.forward(P[:1]))[0]
            assert (integrate_root(x.double(), spec, motion.fps, yaw0) - P[:, 0]).abs().max() < 1e-4


def test_fk_consistency_detects_mismatch():
    m = load_bvh(bandai_files()[3])
    x = encode(m).double()
    spec = FeatureSpec.for_skeleton(m.skeleton)
    x2 = x.clone()
    x2[:, spec.positions] += 0.05
    assert fk_consistency(x2, m.skeleton).min() > 0.04


def test_normalizer_roundtrip_and_floor(tmp_path):
    x = torch.randn(500, 10) * torch.linspace(0.0, 3.0, 10) + 5
    n = Normalizer.fit([x[:200], x[200:]], std_floor=0.1)
    assert torch.allclose(n.mean, x.mean(0), atol=1e-5)
    assert n.std[0] == 0.1  # constant feature: the floor
    assert torch.allclose(n.denormalize(n.normalize(x)), x, atol=1e-5)
    n.save(tmp_path / "norm.pt")
    n2 = Normalizer.load(tmp_path / "norm.pt")
    assert torch.equal(n2.mean, n.mean) and torch.equal(n2.std, n.std)


def test_resample_constant_angular_velocity_is_exact():
    skel = canonical_skeleton()
    N, fps, omega = 61, 30.0, 2.0  # rad/s about a fixed axis
    axis = np.array([0.3, 0.9, -0.3]) / np.linalg.norm([0.3, 0.9, -0.3])
    t = np.arange(N) / fps
    R = torch.tensor(Rotation.from_rotvec(omega * t[:, None] * axis).as_matrix())
    rot = torch.eye(3, dtype=torch.float64).repeat(N, 22, 1, 1)
    rot[:, 4] = R
    tr = skel.translations(N, torch.tensor(np.stack([t, 0.9 + 0 * t, 2 * t], 1)))
    m = Motion(skel, rot, tr, fps)
    for target in (12.5, 20.0, 120.0):
        r = resample(m, target)
        tt = np.arange(r.num_frames) / target
        assert tt[-1] <= t[-1] + 1e-9
        ref = torch.tensor(Rotation.from_rotvec(omega * tt[:, None] * axis).as_matrix())
        assert (r.rotations[:, 4] - ref).abs().max() < 1e-9
        assert (r.translations[:, 0, 0] - torch.tensor(tt)).abs().max() < 1e-9
    assert resample(m, 12.5).num_frames == math.floor(2.0 * 12.5) + 1


def test_resample_real_120_to_30_picks_frames():
    m = load_bvh(cmu_files()[3])
    r = resample(m, m.fps / 4)
    q0, q1 = matrix_to_quat(r.rotations[:5]), matrix_to_quat(m.rotations[0:20:4])
    assert torch.allclose(q0.abs(), q1.abs(), atol=1e-4)


def test_foot_contacts_thresholds():
    N = 30
    P = torch.zeros(N, 2, 3, dtype=torch.float64)
    P[:, 1, 1] = torch.linspace(0, 0.3, N)  # rising foot
    P[:15, 0, 0] = 0.0
    P[15:, 0, 0] = torch.arange(15, dtype=torch.float64) * 0.1  # 3 m/s at 30 fps
    c = foot_contacts(P, 30.0, [0, 1], height_threshold=0.05, speed_threshold=0.5, floor=0.0)
    assert c[:14, 0].all() and not c[16:, 0].any()
    h = torch.linspace(0, 0.3, N)
    assert torch.equal(c[:, 1], h < 0.05)


def test_feature_spec_from_dim_inverts_dim():
    import pytest

    assert FeatureSpec.from_dim(204) == FeatureSpec(22) and FeatureSpec.from_dim(FeatureSpec(5).dim).num_joints == 5
    with pytest.raises(ValueError, match="6 \\+ 9 J"):
        FeatureSpec.from_dim(205)
