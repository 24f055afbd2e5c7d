"""The feature codec: a :class:`Motion` <-> a tensor ``x`` of shape (N, D).

A frame holds, in this order (:class:`FeatureSpec` gives the slices):

=================  ======  ==============================================================
slice              width   content
=================  ======  ==============================================================
``root_position``  3       root (pelvis) position in metres, world frame
``rotations``      6J      6D rotation per joint: the root's global, the others local
``positions``      3J      joint positions in a rotation-invariant frame: relative to the
                           root projected on the floor, heading removed (Holden et al.
                           2016); the heading comes from positions (hips + shoulders)
``root_velocity``  3       root velocity in the heading frame of the frame (x, z; m/s),
                           then the heading's angular velocity about +Y (rad/s)
=================  ======  ==============================================================

``root_velocity`` is the forward difference ``frame t+1 - frame t`` (the last
frame repeats its predecessor's), so integrating it from frame 0 rebuilds the
trajectory (:func:`integrate_root`, given frame 0's heading). :func:`decode` reads the root position
slice; it does not integrate velocities. Every non-rotation slice can be
computed from positions alone, so IK can encode a positions-only input and mask
just the rotations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from mofusion.geometry import matrix_to_6d, sixd_to_matrix
from mofusion.skeleton.kinematics import forward_kinematics
from mofusion.skeleton.motion import Motion
from mofusion.skeleton.skeleton import Skeleton
from mofusion.geometry import matrix_to_quat, quat_continuity, quat_slerp, quat_to_matrix
from mofusion.utils.io import atomic_torch_save

#: bump when the layout or semantics of the features change (caches key on it)
CODEC_VERSION = 1


@dataclass(frozen=True)
class FeatureSpec:
    """Named slices of a frame for one skeleton. ``D = 3 + 6J + 3J + 3``."""

    num_joints: int

    @classmethod
    def for_skeleton(cls, skeleton: Skeleton) -> "FeatureSpec":
        return cls(skeleton.num_joints)

    @classmethod
    def from_dim(cls, dim: int) -> "FeatureSpec":
        """The spec whose frames are ``dim`` wide (``dim = 6 + 9 J``); other widths are an error."""
        if dim < 15 or (dim - 6) % 9:
            raise ValueError(f"{dim}-d frames are no feature layout: D = 6 + 9 J for J joints")
        return cls((dim - 6) // 9)

    @property
    def root_position(self) -> slice:
        return slice(0, 3)

    @property
    def rotations(self) -> slice:
        return slice(3, 3 + 6 * self.num_joints)

    @property
    def positions(self) -> slice:
        s = 3 + 6 * self.num_joints
        return slice(s, s + 3 * self.num_joints)

    @property
    def root_velocity(self) -> slice:
        s = 3 + 9 * self.num_joints
        return slice(s, s + 3)

    @property
    def dim(self) -> int:
        return 6 + 9 * self.num_joints

    def slices(self) -> dict[str, slice]:
        return {
            "root_position": self.root_position,
            "rotations": self.rotations,
            "positions": self.positions,
            "root_velocity": self.root_velocity,
        }

    def rotation_mask(self) -> torch.Tensor:
        """(D,) bool, True on the 6D rotation features."""
        m = torch.zeros(self.dim, dtype=torch.bool)
        m[self.rotations] = True
        return m


def heading_angle(forward: torch.Tensor) -> torch.Tensor:
    """Yaw (radians) of a floor direction (..., 3): 0 faces +Z, positive turns toward +X."""
    return torch.atan2(forward[..., 0], forward[..., 2])


def yaw_matrix(angle: torch.Tensor) -> torch.Tensor:
    """Rotation (..., 3, 3) about +Y by ``angle`` radians."""
    c, s = torch.cos(angle), torch.sin(angle)
    z, o = torch.zeros_like(c), torch.ones_like(c)
    return torch.stack([c, z, s, z, o, z, -s, z, c], dim=-1).reshape(*angle.shape, 3, 3)


def invariant_positions(positions: torch.Tensor, skeleton: Skeleton) -> tuple[torch.Tensor, torch.Tensor]:
    """World positions (..., J, 3) -> (root-relative, heading-free positions (..., J, 3), yaw (...)).

    The root's x and z are subtracted (height kept), then the heading is
    rotated to face +Z.
    """
    yaw = heading_angle(skeleton.forward(positions))
    rel = positions.clone()
    rel[..., [0, 2]] = rel[..., [0, 2]] - positions[..., :1, [0, 2]]
    R_inv = yaw_matrix(-yaw)
    return torch.einsum("...ij,...kj->...ki", R_inv, rel), yaw


def _wrap(a: torch.Tensor) -> torch.Tensor:
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi


def encode(motion: Motion) -> torch.Tensor:
    """A motion (skeleton units converted to metres) -> features (N, D), float32."""
    skel = motion.skeleton
    m = motion.to(torch.float64)
    unit = skel.unit
    G, P = m.fk()
    P = P * unit
    N, J = P.shape[0], P.shape[1]
    rot6 = matrix_to_6d(m.rotations).clone()
    rot6[:, 0] = matrix_to_6d(G[:, 0])  # the root's global rotation (equal to its local one)
    inv, yaw = invariant_positions(P, skel)
    root = P[:, 0]
    vel = torch.zeros((N, 3), dtype=torch.float64)
    if N > 1:
        d = root[1:] - root[:-1]
        dl = torch.einsum("nij,nj->ni", yaw_matrix(-yaw[:-1]), d)
        dyaw = _wrap(yaw[1:] - yaw[:-1])
        vel[:-1, 0], vel[:-1, 1], vel[:-1, 2] = dl[:, 0], dl[:, 2], dyaw
        vel[:-1] *= motion.fps
        vel[-1] = vel[-2]
    x = torch.cat([root, rot6.reshape(N, 6 * J), inv.reshape(N, 3 * J), vel], dim=-1)
    return x.to(torch.float32)


def decode(x: torch.Tensor, skeleton: Skeleton, fps: float, name: str = "") -> Motion:
    """Features (N, D) -> a :class:`Motion` on ``skeleton`` (units: metres, unit=1).

    Rotations come back through Gram-Schmidt; the root from the root slice.
    The skeleton's offsets are converted to metres.
    """
    spec = FeatureSpec.for_skeleton(skeleton)
    if x.shape[-1] != spec.dim:
        raise ValueError(f"features have D={x.shape[-1]}, skeleton {skeleton.name!r} needs D={spec.dim}")
    x = x.to(torch.float64)
    N, J = x.shape[0], skeleton.num_joints
    R = sixd_to_matrix(x[:, spec.rotations].reshape(N, J, 6))
    trans = torch.as_tensor(skeleton.offsets * skeleton.unit, dtype=torch.float64).expand(N, J, 3).clone()
    trans[:, 0] = x[:, spec.root_position]
    return Motion(_metric(skeleton), R, trans, fps=fps, name=name)


def _metric(skeleton: Skeleton) -> Skeleton:
    if skeleton.unit == 1.0:
        return skeleton
    from dataclasses import replace

    return replace(
        skeleton,
        offsets=skeleton.offsets * skeleton.unit,
        end_sites={k: v * skeleton.unit for k, v in skeleton.end_sites.items()},
        unit=1.0,
    )


def _integrate(root0: torch.Tensor, v: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    steps = torch.stack([v[:-1, 0], torch.zeros_like(v[:-1, 0]), v[:-1, 1]], -1)
    world = torch.einsum("nij,nj->ni", yaw_matrix(yaw[:-1]), steps)
    out = torch.cat([root0[None], root0[None] + torch.cumsum(world, 0)], 0)
    return out


def integrate_root(x: torch.Tensor, spec: FeatureSpec, fps: float, yaw0: float | torch.Tensor) -> torch.Tensor:
    """Root trajectory (N, 3) from the velocity slice, given frame 0's root and heading ``yaw0``.

    The vertical coordinate is not integrated: it is the root slice's height.
    """
    v = x[..., spec.root_velocity].to(torch.float64) / fps
    yaw = torch.as_tensor(yaw0, dtype=torch.float64) + torch.cat(
        [torch.zeros(1, dtype=torch.float64), torch.cumsum(v[:-1, 2], 0)]
    )
    traj = _integrate(x[0, spec.root_position].to(torch.float64), v, yaw)
    traj[:, 1] = x[:, spec.root_position][:, 1].to(torch.float64)
    return traj


def fk_consistency(x: torch.Tensor, skeleton: Skeleton) -> torch.Tensor:
    """Mean distance (metres) per frame between FK(rotations, root) and the position slice.

    x (..., N, D) -> (..., N). FK's positions go through the same
    rotation-invariant transform as :func:`encode`, so 0 means consistent.
    IK uses this to tell how far the rotations are from the given positions.
    """
    spec = FeatureSpec.for_skeleton(skeleton)
    J = skeleton.num_joints
    lead = x.shape[:-1]
    R = sixd_to_matrix(x[..., spec.rotations].reshape(*lead, J, 6))
    off = torch.as_tensor(skeleton.offsets * skeleton.unit, dtype=x.dtype, device=x.device)
    trans = off.expand(*lead, J, 3).clone()
    trans[..., 0, :] = x[..., spec.root_position]
    _, P = forward_kinematics(R, trans, skeleton.parents)
    inv, _ = invariant_positions(P, skeleton)
    given = x[..., spec.positions].reshape(*lead, J, 3)
    return (inv - given).norm(dim=-1).mean(-1)


# ----------------------------------------------------------------------------- foot contacts
def foot_contacts(
    positions: torch.Tensor,
    fps: float,
    feet: list[int],
    height_threshold: float = 0.05,
    speed_threshold: float = 0.5,
    floor: float | None = None,
) -> torch.Tensor:
    """Foot contact labels (..., N, F) bool.

    A foot joint is in contact when it is within ``height_threshold`` metres of
    the floor and its horizontal speed is under ``speed_threshold`` m/s.
    positions (..., N, J, 3) in metres; the floor defaults to the lowest foot
    height of the clip. Speeds are central differences (one-sided at the ends).
    """
    p = positions[..., feet, :]
    if floor is None:
        floor = p[..., 1].amin(dim=(-1, -2), keepdim=True)
    h = p[..., 1] - floor
    vel = torch.zeros_like(p[..., [0, 2]])
    if p.shape[-3] > 1:
        g = torch.gradient(p[..., [0, 2]], dim=-3)[0]
        vel = g * fps
    speed = vel.norm(dim=-1)
    return (h < height_threshold) & (speed < speed_threshold)


# ----------------------------------------------------------------------------- normalizer
class Normalizer:
    """Per-feature Z-normalisation: ``(x - mean) / std`` with ``std >= std_floor``.

    Statistics are accumulated in float64 over any number of clips
    (:meth:`update`), so a corpus need not fit in memory.
    """

    def __init__(self, dim: int, std_floor: float = 1e-2):
        self.dim = dim
        self.std_floor = std_floor
        self.count = 0
        self._sum = torch.zeros(dim, dtype=torch.float64)
        self._sq = torch.zeros(dim, dtype=torch.float64)
        self.mean = torch.zeros(dim)
        self.std = torch.ones(dim)

    def update(self, x: torch.Tensor) -> "Normalizer":
        x = x.reshape(-1, self.dim).to(torch.float64)
        self.count += x.shape[0]
        self._sum += x.sum(0)
        self._sq += (x * x).sum(0)
        mean = self._sum / self.count
        var = (self._sq / self.count - mean * mean).clamp_min(0.0)
        self.mean = mean.float()
        self.std = var.sqrt().clamp_min(self.std_floor).float()
        return self

    @classmethod
    def fit(cls, clips, std_floor: float = 1e-2) -> "Normalizer":
        clips = list(clips)
        n = cls(clips[0].shape[-1], std_floor)
        for c in clips:
            n.update(c)
        return n

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean.to(x)) / self.std.to(x)

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.std.to(x) + self.mean.to(x)

    def state_dict(self) -> dict:
        return {"mean": self.mean.clone(), "std": self.std.clone(), "count": self.count, "std_floor": self.std_floor}

    @classmethod
    def from_state_dict(cls, state: dict) -> "Normalizer":
        n = cls(int(state["mean"].numel()), float(state["std_floor"]))
        n.mean, n.std, n.count = state["mean"].float(), state["std"].float(), int(state["count"])
        return n

    def save(self, path) -> None:
        atomic_torch_save(self.state_dict(), path)

    @classmethod
    def load(cls, path) -> "Normalizer":
        return cls.from_state_dict(torch.load(path, map_location="cpu", weights_only=True))


# ----------------------------------------------------------------------------- resampling
#: the highest frame rate anything resamples to (mocap runs at up to 480 Hz): a typo such as 1e7
#: would otherwise allocate gigabytes
MAX_FPS = 1000.0


def resample(motion: Motion, fps: float) -> Motion:
    """Resample to ``fps``: slerp for rotations, linear for translations.

    Output frame k sits at time k / fps; frames run while that time is within
    the clip (the last input frame's time). 30 -> 12.5 fps or 120 -> 30 fps work
    alike; an exact multiple just picks frames.
    """

    N = motion.num_frames
    if math.isclose(fps, motion.fps):
        return motion
    duration = (N - 1) / motion.fps
    M = int(math.floor(duration * fps + 1e-9)) + 1
    t = torch.arange(M, dtype=torch.float64) * (motion.fps / fps)
    i0 = t.floor().long().clamp(max=N - 1)
    i1 = (i0 + 1).clamp(max=N - 1)
    a = (t - i0.to(torch.float64)).to(motion.rotations.dtype)
    q = quat_continuity(matrix_to_quat(motion.rotations), dim=0)
    qi = quat_slerp(q[i0], q[i1], a[:, None].expand(-1, q.shape[1]))
    tr = motion.translations
    ti = tr[i0] + (tr[i1] - tr[i0]) * a[:, None, None]
    return Motion(motion.skeleton, quat_to_matrix(qi), ti, fps=fps, name=motion.name)
