"""Rotation conversions, batched over any leading dimensions.

Glossary of conventions (the one place they are defined for all of MoFusion)
---------------------------------------------------------------------------
* **Frame.** Right-handed, **Y up**, lengths in **metres** unless a function
  says otherwise. The canonical skeleton faces +Z with +X on the body's left.
* **Matrices** act on column vectors: ``v_world = R @ v_local``. A joint's global
  rotation is ``G_j = G_parent @ R_j``.
* **Quaternions** are ``(w, x, y, z)``, scalar first. roma and scipy order them
  ``(x, y, z, w)``; we convert at that boundary only (``_to_xyzw`` / ``_to_wxyz``).
  ``matrix_to_quat`` returns the representative with ``w >= 0``.
* **Euler angles** are in **degrees** and *intrinsic*, applied in the listed
  order: ``order="ZXY"`` with angles ``(a, b, c)`` is ``Rz(a) @ Rx(b) @ Ry(c)``.
  That is BVH semantics (channels apply in the order they are listed) and
  scipy's upper-case orders (``Rotation.from_euler("ZXY", ...)``).
* **6D** is ``[column 0; column 1]`` of the matrix, shape ``(..., 6)``
  (Zhou et al. 2019); :func:`sixd_to_matrix` is Gram-Schmidt back to SO(3).
* **Axis-angle** is a rotation vector ``angle * unit_axis`` in radians.
"""

from __future__ import annotations

import math

import roma
import torch

EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")


def _to_xyzw(q: torch.Tensor) -> torch.Tensor:
    return torch.cat([q[..., 1:], q[..., :1]], dim=-1)


def _to_wxyz(q: torch.Tensor) -> torch.Tensor:
    return torch.cat([q[..., 3:], q[..., :3]], dim=-1)


def _check_order(order: str) -> str:
    up = order.upper()
    if up not in EULER_ORDERS:
        raise ValueError(f"Euler order {order!r} is not one of {EULER_ORDERS}")
    return up


# --------------------------------------------------------------------------- quaternions
def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) wxyz unit quaternions -> (..., 3, 3) rotation matrices."""
    return roma.unitquat_to_rotmat(_to_xyzw(q))


def matrix_to_quat(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation matrices -> (..., 4) wxyz quaternions with w >= 0."""
    q = _to_wxyz(roma.rotmat_to_unitquat(R))
    return torch.where(q[..., :1] < 0, -q, q)


def quat_normalize(q: torch.Tensor) -> torch.Tensor:
    return q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)


def quat_multiply(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Hamilton product ``a * b`` of wxyz quaternions (rotation b, then a)."""
    return _to_wxyz(roma.quat_product(_to_xyzw(a), _to_xyzw(b)))


def quat_conjugate(q: torch.Tensor) -> torch.Tensor:
    return torch.cat([q[..., :1], -q[..., 1:]], dim=-1)


def quat_rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors v (..., 3) by wxyz quaternions q (..., 4)."""
    return roma.quat_action(_to_xyzw(q), v, is_normalized=True)


def axis_angle_to_quat(rotvec: torch.Tensor) -> torch.Tensor:
    """(..., 3) rotation vectors (radians) -> (..., 4) wxyz."""
    return _to_wxyz(roma.rotvec_to_unitquat(rotvec))


def quat_to_axis_angle(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) wxyz -> (..., 3) rotation vectors with angle in [0, pi]."""
    return roma.unitquat_to_rotvec(_to_xyzw(q))


def axis_angle_to_matrix(rotvec: torch.Tensor) -> torch.Tensor:
    return roma.rotvec_to_rotmat(rotvec)


def matrix_to_axis_angle(R: torch.Tensor) -> torch.Tensor:
    return roma.rotmat_to_rotvec(R)


# --------------------------------------------------------------------------- Euler
def euler_to_matrix(angles_deg: torch.Tensor, order: str) -> torch.Tensor:
    """Intrinsic Euler angles in degrees (..., 3), BVH channel order -> (..., 3, 3).

    ``angles_deg[..., i]`` is the angle about axis ``order[i]``; the result is
    ``R_order[0] @ R_order[1] @ R_order[2]``.
    """
    order = _check_order(order)
    # Built from the three elementary matrices: roma composes quaternions one
    # axis at a time, about 3x slower on the millions of joints a corpus holds.
    rad = torch.deg2rad(angles_deg)
    c, s = torch.cos(rad), torch.sin(rad)
    one, zero = torch.ones_like(c[..., 0]), torch.zeros_like(c[..., 0])
    mats = []
    for k, axis in enumerate(order):
        ck, sk = c[..., k], s[..., k]
        if axis == "X":
            m = [one, zero, zero, zero, ck, -sk, zero, sk, ck]
        elif axis == "Y":
            m = [ck, zero, sk, zero, one, zero, -sk, zero, ck]
        else:
            m = [ck, -sk, zero, sk, ck, zero, zero, zero, one]
        mats.append(torch.stack(m, dim=-1).reshape(*ck.shape, 3, 3))
    return mats[0] @ mats[1] @ mats[2]


def matrix_to_euler(R: torch.Tensor, order: str) -> torch.Tensor:
    """(..., 3, 3) -> intrinsic Euler angles in degrees (..., 3) for ``order``.

    At gimbal lock the split between the first and last angle is arbitrary, so
    compare matrices, not angles.
    """
    order = _check_order(order)
    return roma.rotmat_to_euler(order, R, degrees=True)


# --------------------------------------------------------------------------- 6D
def matrix_to_6d(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 6) = [column 0; column 1]."""
    return torch.cat([R[..., :, 0], R[..., :, 1]], dim=-1)


def sixd_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3, 3) by Gram-Schmidt (column 0 kept, column 1 made orthogonal)."""
    M = torch.stack([d6[..., :3], d6[..., 3:6]], dim=-1)
    return roma.special_gramschmidt(M, epsilon=1e-12)


IDENTITY_6D = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)


# --------------------------------------------------------------------------- interpolation
def quat_slerp(q0: torch.Tensor, q1: torch.Tensor, t: torch.Tensor | float) -> torch.Tensor:
    """Elementwise spherical interpolation of wxyz quaternions, shortest arc.

    ``q0, q1`` (..., 4); ``t`` broadcasts against (...,) (a float, or (...,)).
    roma's ``unitquat_slerp`` takes an outer list of steps, not a per-element t,
    hence this implementation. Falls back to normalised lerp when the angle is
    tiny (``1 - |dot| < 1e-6``), where slerp's ratio is ill-conditioned.
    """
    t = torch.as_tensor(t, dtype=q0.dtype, device=q0.device)
    if t.dim() < q0.dim():
        t = t[..., None]
    dot = (q0 * q1).sum(-1, keepdim=True)
    q1 = torch.where(dot < 0, -q1, q1)
    dot = dot.abs().clamp(max=1.0)
    theta = torch.acos(dot)
    sin_theta = torch.sin(theta)
    near = (1.0 - dot) < 1e-6
    safe_sin = torch.where(near, torch.ones_like(sin_theta), sin_theta)
    w0 = torch.where(near, 1.0 - t, torch.sin((1.0 - t) * theta) / safe_sin)
    w1 = torch.where(near, t, torch.sin(t * theta) / safe_sin)
    return quat_normalize(w0 * q0 + w1 * q1)


def matrix_slerp(R0: torch.Tensor, R1: torch.Tensor, t: torch.Tensor | float) -> torch.Tensor:
    """Elementwise geodesic interpolation of rotation matrices (..., 3, 3)."""
    return quat_to_matrix(quat_slerp(matrix_to_quat(R0), matrix_to_quat(R1), t))


def quat_continuity(q: torch.Tensor, dim: int = 0) -> torch.Tensor:
    """Flip quaternion signs along ``dim`` (time) so consecutive ones have dot >= 0.

    q (..., 4) with time on axis ``dim``. The first frame is kept; each later
    frame takes the sign that makes it closest to its (already fixed)
    predecessor, as the LaFAN1 reference code does.
    """
    dim = dim % (q.dim() - 1) if dim < 0 else dim
    qt = q.movedim(dim, 0)
    if qt.shape[0] < 2:
        return q.clone()
    dots = (qt[1:] * qt[:-1]).sum(-1)
    flips = (dots < 0).to(torch.int64)
    # sign of frame k = (-1)^(number of flips up to k)
    parity = torch.cumsum(flips, dim=0) % 2
    sign = torch.cat([torch.ones_like(parity[:1]), 1 - 2 * parity], dim=0).to(q.dtype)
    return (qt * sign[..., None]).movedim(0, dim)


# --------------------------------------------------------------------------- helpers
def rotation_about_axis(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rotation matrix (..., 3, 3) about unit ``axis`` (..., 3) by ``angle`` (...) radians."""
    return axis_angle_to_matrix(axis * angle[..., None])


def minimal_rotation(u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Smallest rotation (..., 3, 3) taking direction u (..., 3) onto direction v.

    For antiparallel inputs any perpendicular axis is valid; one is picked
    deterministically.
    """
    u = u / u.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    v = v / v.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    axis = torch.cross(u, v, dim=-1)
    s = axis.norm(dim=-1)
    c = (u * v).sum(-1).clamp(-1.0, 1.0)
    angle = torch.atan2(s, c)
    # antiparallel: rotate by pi about an axis perpendicular to u
    helper = torch.where(
        (u[..., :1].abs() < 0.9), torch.tensor([1.0, 0.0, 0.0], dtype=u.dtype), torch.tensor([0.0, 1.0, 0.0], dtype=u.dtype)
    )
    perp = torch.cross(u, helper, dim=-1)
    perp = perp / perp.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    small = (s < 1e-9)[..., None]
    unit_axis = torch.where(small, perp, axis / s.clamp_min(1e-12)[..., None])
    angle = torch.where(s < 1e-9, torch.where(c < 0, torch.full_like(angle, math.pi), torch.zeros_like(angle)), angle)
    return rotation_about_axis(unit_axis, angle)


def twist_angle(R: torch.Tensor, axis: torch.Tensor) -> torch.Tensor:
    """Twist of R about unit ``axis`` in the swing-twist split ``R = swing @ twist``.

    R (..., 3, 3); axis (..., 3) or (3,). Returns radians in (-pi, pi].
    """
    q = matrix_to_quat(R)
    proj = (q[..., 1:] * axis).sum(-1)
    return 2.0 * torch.atan2(proj, q[..., 0])


def best_fit_rotation(src: torch.Tensor, dst: torch.Tensor, weights: torch.Tensor | None = None) -> torch.Tensor:
    """Rotation R (..., 3, 3) minimising sum_k w_k |R src_k - dst_k|^2 (Kabsch).

    src, dst (..., K, 3). Uses roma's special Procrustes on the weighted
    cross-covariance.
    """
    if weights is None:
        weights = torch.ones(src.shape[:-1], dtype=src.dtype, device=src.device)
    M = torch.einsum("...k,...ki,...kj->...ij", weights, dst, src)
    return roma.special_procrustes(M)
