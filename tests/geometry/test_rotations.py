"""Rotations against scipy's Rotation (the oracle), round trips, batching."""

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation, Slerp

from mofusion.geometry import (
    EULER_ORDERS, axis_angle_to_matrix, axis_angle_to_quat, best_fit_rotation, euler_to_matrix, matrix_slerp,
    matrix_to_6d, matrix_to_axis_angle, matrix_to_euler, matrix_to_quat, minimal_rotation, quat_continuity,
    quat_multiply, quat_rotate, quat_slerp, quat_to_axis_angle, quat_to_matrix, sixd_to_matrix, twist_angle,
)  # fmt: skip

N = 10_000


@pytest.fixture(scope="module")
def rots():
    return Rotation.random(N, random_state=0)


def wxyz(r: Rotation) -> torch.Tensor:
    q = r.as_quat()  # scipy: x, y, z, w
    return torch.tensor(np.concatenate([q[:, 3:], q[:, :3]], axis=1))


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_euler_to_matrix_matches_scipy(order):
    rng = np.random.default_rng(1)
    ang = rng.uniform(-180, 180, size=(N, 3))
    ours = euler_to_matrix(torch.tensor(ang), order).numpy()
    ref = Rotation.from_euler(order, ang, degrees=True).as_matrix()
    assert np.abs(ours - ref).max() < 1e-6


@pytest.mark.parametrize("order", EULER_ORDERS)
def test_matrix_to_euler_roundtrip_on_matrices(order, rots):
    R = torch.tensor(rots.as_matrix())
    ang = matrix_to_euler(R, order)
    back = Rotation.from_euler(order, ang.numpy(), degrees=True).as_matrix()
    assert np.abs(back - R.numpy()).max() < 1e-6  # compare matrices, not angles (gimbal lock)


def test_euler_gimbal_lock_matrices():
    ang = torch.tensor([[30.0, 90.0, 10.0], [-40.0, -90.0, 25.0]], dtype=torch.float64)
    for order in EULER_ORDERS:
        R = euler_to_matrix(ang, order)
        assert torch.allclose(euler_to_matrix(matrix_to_euler(R, order), order), R, atol=1e-6)


def test_bvh_channel_semantics():
    # "Zrotation Xrotation Yrotation" with (a, b, c) is Rz(a) Rx(b) Ry(c)
    a, b, c = 20.0, -35.0, 50.0
    R = euler_to_matrix(torch.tensor([a, b, c], dtype=torch.float64), "ZXY").numpy()
    Rz = Rotation.from_euler("z", a, degrees=True).as_matrix()
    Rx = Rotation.from_euler("x", b, degrees=True).as_matrix()
    Ry = Rotation.from_euler("y", c, degrees=True).as_matrix()
    assert np.allclose(R, Rz @ Rx @ Ry, atol=1e-12)


def test_quaternions_match_scipy(rots):
    q = wxyz(rots)
    assert np.abs(quat_to_matrix(q).numpy() - rots.as_matrix()).max() < 1e-6
    q2 = matrix_to_quat(torch.tensor(rots.as_matrix()))
    assert (q2[:, 0] >= 0).all()
    sign = torch.sign((q2 * q).sum(-1, keepdim=True))
    assert (q2 - sign * q).abs().max() < 1e-6


def test_axis_angle_matches_scipy(rots):
    rv = torch.tensor(rots.as_rotvec())
    assert np.abs(axis_angle_to_matrix(rv).numpy() - rots.as_matrix()).max() < 1e-6
    assert (matrix_to_axis_angle(torch.tensor(rots.as_matrix())) - rv).abs().max() < 1e-6
    assert (quat_to_axis_angle(axis_angle_to_quat(rv)) - rv).abs().max() < 1e-6


def test_quat_multiply_and_rotate_match_scipy(rots):
    other = Rotation.random(N, random_state=2)
    prod = quat_multiply(wxyz(rots), wxyz(other))
    assert np.abs(quat_to_matrix(prod).numpy() - (rots * other).as_matrix()).max() < 1e-6
    v = torch.randn(N, 3, dtype=torch.float64)
    assert np.abs(quat_rotate(wxyz(rots), v).numpy() - rots.apply(v.numpy())).max() < 1e-6


def test_sixd_roundtrip_and_gram_schmidt(rots):
    R = torch.tensor(rots.as_matrix())
    d6 = matrix_to_6d(R)
    assert d6.shape == (N, 6)
    assert torch.equal(d6[:, :3], R[:, :, 0]) and torch.equal(d6[:, 3:], R[:, :, 1])
    assert (sixd_to_matrix(d6) - R).abs().max() < 1e-9
    noisy = sixd_to_matrix(d6 + 0.05 * torch.randn_like(d6))
    eye = torch.eye(3, dtype=torch.float64)
    assert (noisy @ noisy.transpose(-1, -2) - eye).abs().max() < 1e-9
    assert torch.allclose(torch.det(noisy), torch.ones(N, dtype=torch.float64))


def test_batched_equals_unbatched(rots):
    ang = torch.tensor(rots.as_euler("ZXY", degrees=True)[:60]).reshape(3, 4, 5, 3)
    batched = euler_to_matrix(ang, "ZXY")
    for idx in np.ndindex(3, 4, 5):
        assert torch.allclose(batched[idx], euler_to_matrix(ang[idx], "ZXY"), atol=1e-12)
    q = matrix_to_quat(batched)
    assert torch.allclose(q[1, 2, 3], matrix_to_quat(batched[1, 2, 3]))
    d6 = matrix_to_6d(batched)
    assert torch.allclose(sixd_to_matrix(d6)[2, 1], sixd_to_matrix(d6[2, 1]))


def test_slerp_matches_scipy():
    key = Rotation.random(2, random_state=3)
    t = np.linspace(0, 1, 11)
    ref = Slerp([0, 1], key)(t).as_matrix()
    q0, q1 = wxyz(key[:1]).expand(11, 4), wxyz(key[1:]).expand(11, 4)
    ours = quat_to_matrix(quat_slerp(q0, q1, torch.tensor(t))).numpy()
    assert np.abs(ours - ref).max() < 1e-6
    R0 = torch.tensor(key[0].as_matrix()).expand(11, 3, 3)
    R1 = torch.tensor(key[1].as_matrix()).expand(11, 3, 3)
    assert np.abs(matrix_slerp(R0, R1, torch.tensor(t)).numpy() - ref).max() < 1e-6
    # shortest arc: the negated end quaternion gives the same path
    assert torch.allclose(quat_to_matrix(quat_slerp(q0, -q1, torch.tensor(t))), torch.tensor(ref), atol=1e-6)


def test_quat_continuity():
    r = Rotation.from_rotvec(np.linspace(0, 6 * np.pi, 200)[:, None] * np.array([[0, 1, 0]]))
    q = wxyz(r)
    q = q * torch.where(torch.rand(200, 1) < 0.5, -1.0, 1.0).double()
    c = quat_continuity(q[:, None, :], dim=0)[:, 0]
    assert ((c[1:] * c[:-1]).sum(-1) > 0).all()
    assert torch.allclose(c.abs(), q.abs())
    assert torch.equal(c[0], q[0])


def test_minimal_rotation_and_twist():
    u = torch.randn(500, 3, dtype=torch.float64)
    v = torch.randn(500, 3, dtype=torch.float64)
    R = minimal_rotation(u, v)
    un, vn = u / u.norm(dim=-1, keepdim=True), v / v.norm(dim=-1, keepdim=True)
    assert torch.allclose(torch.einsum("nij,nj->ni", R, un), vn, atol=1e-9)
    anti = minimal_rotation(un, -un)
    assert torch.allclose(torch.einsum("nij,nj->ni", anti, un), -un, atol=1e-9)
    axis = torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    ang = torch.linspace(-3, 3, 7, dtype=torch.float64)
    Rz = axis_angle_to_matrix(axis * ang[:, None])
    assert torch.allclose(twist_angle(Rz, axis), ang, atol=1e-9)


def test_best_fit_rotation_recovers_rotation():
    R = torch.tensor(Rotation.random(1, random_state=4).as_matrix()[0])
    src = torch.randn(6, 3, dtype=torch.float64)
    assert torch.allclose(best_fit_rotation(src, src @ R.T), R, atol=1e-9)
