"""FK against closed form and an independent scipy composition of the BVH transforms."""

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from mofusion.formats.bvh import read_bvh
from mofusion.skeleton import forward_kinematics
from mofusion.formats.bvh_motion import motion_from_bvh
from tests.conftest import bandai_files, cmu_files


def test_three_joint_chain_closed_form():
    # planar chain in the XY plane: links of length 1 and 2, angles a (root) and b (elbow)
    a, b = 0.3, -0.7
    R = torch.zeros(1, 3, 3, 3, dtype=torch.float64)
    for j, ang in enumerate([a, b, 0.0]):
        R[0, j] = torch.tensor(Rotation.from_euler("z", ang).as_matrix())
    t = torch.tensor([[[0.5, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]], dtype=torch.float64)
    _, P = forward_kinematics(R, t, [-1, 0, 1])
    expect = np.array([
        [0.5, 0.0, 0.0],
        [0.5 + np.cos(a), np.sin(a), 0.0],
        [0.5 + np.cos(a) + 2 * np.cos(a + b), np.sin(a) + 2 * np.sin(a + b), 0.0],
    ])  # fmt: skip
    assert np.abs(P[0].numpy() - expect).max() < 1e-12


def test_fk_is_differentiable():
    R = torch.eye(3, dtype=torch.float64).repeat(2, 3, 1, 1).requires_grad_(True)
    t = torch.randn(2, 3, 3, dtype=torch.float64, requires_grad=True)
    _, P = forward_kinematics(R, t, [-1, 0, 1])
    P.sum().backward()
    assert R.grad is not None and t.grad is not None and torch.isfinite(R.grad).all()
    assert torch.autograd.gradcheck(lambda tt: forward_kinematics(R.detach(), tt, [-1, 0, 1])[1], (t,))


def test_batched_equals_unbatched():
    R = torch.tensor(Rotation.random(4 * 5 * 3, random_state=0).as_matrix()).reshape(4, 5, 3, 3, 3)
    t = torch.randn(4, 5, 3, 3, dtype=torch.float64)
    G, P = forward_kinematics(R, t, [-1, 0, 0])
    g1, p1 = forward_kinematics(R[2, 3], t[2, 3], [-1, 0, 0])
    assert torch.allclose(G[2, 3], g1) and torch.allclose(P[2, 3], p1)


def _scipy_world_positions(path, frame):
    """Independent per-frame composition of the BVH transforms, straight from the channels."""
    d = read_bvh(path)
    vals = d.motion[frame]
    glob_R, glob_p = [], []
    for j, chans in enumerate(d.channels):
        v = vals[d.channel_start[j] : d.channel_start[j] + len(chans)]
        t = d.offsets[j].copy()
        order, ang = "", []
        for c, x in zip(chans, v):
            if c.endswith("position"):
                t["XYZ".index(c[0])] = x
            else:
                order += c[0]
                ang.append(x)
        R = Rotation.from_euler(order, ang, degrees=True) if order else Rotation.identity()
        p = d.parents[j]
        if p < 0:
            glob_R.append(R)
            glob_p.append(t)
        else:
            glob_R.append(glob_R[p] * R)
            glob_p.append(glob_p[p] + glob_R[p].apply(t))
    return np.array(glob_p)


def test_fk_matches_scipy_on_real_clips():
    for path in bandai_files()[::150] + cmu_files()[2::4]:
        m = motion_from_bvh(read_bvh(path), collapse_root=False)
        P = m.positions().numpy()
        for f in (0, m.num_frames // 2, m.num_frames - 1):
            assert np.abs(P[f] - _scipy_world_positions(path, f)).max() < 1e-6, path
