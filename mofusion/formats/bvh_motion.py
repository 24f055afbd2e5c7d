"""The bridge between BVH files and :class:`~mofusion.skeleton.motion.Motion`: channels to rotations and
translations and back, the redundant-root collapse, file units. ``formats`` sits above ``skeleton`` in
the one-way flow, so this is the one place that knows both."""

from __future__ import annotations

import os

import numpy as np
import torch

from mofusion.errors import SkeletonError
from mofusion.formats.bvh import POSITION_CHANNELS, BvhData, read_bvh, write_bvh
from mofusion.geometry import euler_to_matrix, matrix_to_euler
from mofusion.skeleton.motion import UNIT_CANDIDATES, Motion, guess_unit
from mofusion.skeleton.skeleton import CollapsedRoot, Skeleton


def motion_from_bvh(
    bvh: BvhData,
    collapse_root: bool | None = None,
    unit: float | str | None = None,
    dtype: torch.dtype = torch.float64,
    name: str = "",
) -> Motion:
    """Turn BVH channels into a :class:`Motion`.

    * Rotation channels form an intrinsic Euler rotation in their listed order.
    * Position channels replace the joint's OFFSET (components a joint lacks keep
      the OFFSET's). A non-root translation constant over the clip becomes the
      skeleton offset; one that varies stays a per-frame translation.
    * ``collapse_root`` (default: automatic) removes a root that never rotates
      and has exactly one child, folding its translation into the child, so the
      hips are the root. Writing restores it.
    * ``unit``: metres per file unit, a name from :data:`UNIT_CANDIDATES`, or
      None to guess from the skeleton's height.
    """
    N, J = bvh.num_frames, bvh.num_joints
    offsets = bvh.offsets.copy()
    trans = np.broadcast_to(offsets, (N, J, 3)).copy()
    euler = np.zeros((N, J, 3))
    orders: list[str] = []
    has_pos = []
    for j, chans in enumerate(bvh.channels):
        vals = bvh.joint_channels(j)
        rot_order = ""
        rot_cols = []
        hp = False
        for k, c in enumerate(chans):
            if c in POSITION_CHANNELS:
                trans[:, j, POSITION_CHANNELS.index(c)] = vals[:, k]
                hp = True
            else:
                rot_order += c[0]
                rot_cols.append(k)
        has_pos.append(hp)
        if len(rot_order) == 3:
            euler[:, j] = vals[:, rot_cols]
        elif rot_order:
            # fewer than three rotation channels: pad with zero angles on the missing axes
            missing = [a for a in "XYZ" if a not in rot_order]
            full = rot_order + "".join(missing)
            euler[:, j, : len(rot_cols)] = vals[:, rot_cols]
            rot_order = full
        else:
            rot_order = "ZYX"
        orders.append(rot_order)
    rotations = _euler_to_matrices(euler, orders, dtype)
    translated = [True] + [False] * (J - 1)
    for j in range(1, J):
        if has_pos[j]:
            if np.ptp(trans[:, j], axis=0).max() <= 1e-6 * max(1.0, np.abs(trans[:, j]).max()):
                offsets[j] = trans[0, j]
            else:
                translated[j] = True
    translations = torch.as_tensor(trans, dtype=dtype)
    skel_kwargs = dict(
        joint_names=tuple(bvh.names),
        parents=tuple(bvh.parents),
        offsets=offsets,
        end_sites={k: v.copy() for k, v in bvh.end_sites.items()},
        translated=tuple(translated),
        channels=tuple(bvh.channels),
        name=os.path.basename(bvh.path),
    )
    root_static = bool(np.all(euler[:, 0] == 0.0))
    if collapse_root is None:
        collapse_root = J > 1 and sum(p == 0 for p in bvh.parents) == 1 and root_static
    collapsed = None
    if collapse_root:
        if not root_static or sum(p == 0 for p in bvh.parents) != 1:
            raise ValueError(f"{bvh.path}: root {bvh.names[0]!r} rotates or has several children; cannot collapse")
        collapsed = CollapsedRoot(bvh.names[0], tuple(float(x) for x in bvh.offsets[0]), tuple(bvh.channels[0]))
        # the root never rotates, so the child's translation is the root's plus its own
        translations = translations[:, 1:].clone()
        translations[:, 0] = translations[:, 0] + torch.as_tensor(trans[:, 0], dtype=dtype)
        rotations = rotations[:, 1:]
        skel_kwargs.update(
            joint_names=tuple(bvh.names[1:]),
            parents=tuple(p - 1 if p > 0 else -1 for p in bvh.parents[1:]),
            offsets=offsets[1:],
            end_sites={k - 1: v for k, v in skel_kwargs["end_sites"].items() if k > 0},
            translated=(True,) + tuple(translated[2:]),
            channels=tuple(bvh.channels[1:]),
        )
    skel = Skeleton(**skel_kwargs, collapsed_root=collapsed)
    if unit is None:
        try:
            unit = guess_unit(skel.height())[1]
        except SkeletonError:
            unit = 1.0  # not a humanoid the grouping understands: keep file units
    elif isinstance(unit, str):
        if unit not in UNIT_CANDIDATES:
            raise SkeletonError(f"unknown unit {unit!r}; valid: {', '.join(UNIT_CANDIDATES)}")
        unit = UNIT_CANDIDATES[unit]
    if not (np.isfinite(float(unit)) and float(unit) > 0):
        raise SkeletonError(f"unit must be a positive number of metres per file unit, got {unit!r}")
    skel.unit = float(unit)
    return Motion(skel, rotations, translations, fps=bvh.fps, name=name or os.path.basename(bvh.path))


def _euler_to_matrices(euler: np.ndarray, orders: list[str], dtype) -> torch.Tensor:
    N, J, _ = euler.shape
    out = torch.empty((N, J, 3, 3), dtype=dtype)
    e = torch.as_tensor(euler, dtype=dtype)
    for order in set(orders):
        idx = [j for j, o in enumerate(orders) if o == order]
        out[:, idx] = euler_to_matrix(e[:, idx], order)
    return out


def load_bvh(path: str | os.PathLike, **kwargs) -> Motion:
    """Read a BVH file into a :class:`Motion` (see :func:`motion_from_bvh`)."""
    return motion_from_bvh(read_bvh(path), **kwargs)


def motion_to_bvh(motion: Motion) -> BvhData:
    """The inverse of :func:`motion_from_bvh`, in the skeleton's channel layout.

    A collapsed root is restored with all-zero channels, so the hierarchy
    matches the input and world positions are equal.
    """
    skel = motion.skeleton
    N = motion.num_frames
    rot = motion.rotations.detach().to(torch.float64)
    tr = motion.translations.detach().to(torch.float64).numpy()
    cols = []
    for j, chans in enumerate(skel.channels):
        rot_order = "".join(c[0] for c in chans if c.endswith("rotation"))
        eul = None
        if rot_order:
            full = rot_order if len(rot_order) == 3 else rot_order + "".join(a for a in "XYZ" if a not in rot_order)
            eul = matrix_to_euler(rot[:, j], full).numpy()
        k = 0
        for c in chans:
            if c in POSITION_CHANNELS:
                cols.append(tr[:, j, POSITION_CHANNELS.index(c)])
            else:
                cols.append(eul[:, k])
                k += 1
    motion_arr = np.stack(cols, axis=1) if cols else np.zeros((N, 0))
    names = list(skel.joint_names)
    parents = list(skel.parents)
    offsets = skel.offsets.copy()
    offsets[0] = tr[0, 0] if not skel.channels[0] else offsets[0]
    channels = list(skel.channels)
    end_sites = dict(skel.end_sites)
    if skel.collapsed_root is not None:
        cr = skel.collapsed_root
        names = [cr.name] + names
        parents = [-1] + [p + 1 if p >= 0 else 0 for p in parents]
        offsets = np.vstack([np.asarray(cr.offset), offsets])
        channels = [cr.channels] + channels
        end_sites = {k + 1: v for k, v in end_sites.items()}
        root_vals = np.zeros((N, len(cr.channels)))
        if not any(c in POSITION_CHANNELS for c in skel.channels[0]):
            # the child cannot carry the folded translation: put it back on the restored root
            for k, c in enumerate(cr.channels):
                if c in POSITION_CHANNELS:
                    a = POSITION_CHANNELS.index(c)
                    root_vals[:, k] = tr[:, 0, a] - skel.offsets[0, a]
        if not any(c in POSITION_CHANNELS for c in cr.channels):
            offsets[0] = 0.0  # its offset was folded into the child's translation
        motion_arr = np.concatenate([root_vals, motion_arr], axis=1)
    return BvhData(
        names=names,
        parents=parents,
        offsets=offsets,
        channels=channels,
        end_sites=end_sites,
        frame_time=1.0 / motion.fps,
        motion=motion_arr,
    )


def save_bvh(path: str | os.PathLike, motion: Motion, precision: int = 6) -> None:
    write_bvh(path, motion_to_bvh(motion), precision=precision)
