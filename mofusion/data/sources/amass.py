"""AMASS: SMPL(-H) parameters in ``.npz`` (``poses``, ``trans``, ``mocap_framerate``), Z up, metres.

``poses`` (N, 3K) holds axis-angle rotations in SMPL joint order (root global,
then local); the first 22 are the canonical skeleton's joints. There is no body
model here: the motion is put through FK on the canonical skeleton, whose offsets
are SMPL's neutral mean shape (``betas`` are ignored). The pelvis sits at
``trans + SMPL_PELVIS_REST``. The world is turned to Y up. Per-subject
``shape.npz`` files hold no motion and are not clips. Clip ids are paths relative
to the root without ``.npz`` (``KIT/4/WalkingStraightForward01_poses``), the same
strings KIT-ML's annotations use.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from mofusion.data.source import Clip, DataError, Item, MotionSource, SourceConfig, register
from mofusion.formats.mmm import Z_UP_TO_Y_UP
from mofusion.geometry import axis_angle_to_matrix
from mofusion.skeleton.canonical import SMPL_PELVIS_REST, canonical_skeleton
from mofusion.skeleton.motion import Motion


@dataclass
class AmassConfig(SourceConfig):
    """AMASS options (none beyond the common ones)."""


def smpl_motion(poses: np.ndarray, trans: np.ndarray, fps: float, up: str, name: str = "") -> Motion:
    """Canonical-skeleton :class:`Motion` from SMPL axis-angle ``poses`` (N, >=66) and ``trans`` (N, 3) in metres.

    ``up`` is the world's up axis, "z" (AMASS) or "y" (AIST++).
    """
    skel = canonical_skeleton()
    J = skel.num_joints
    poses = torch.as_tensor(np.asarray(poses, dtype=np.float64))
    N = poses.shape[0]
    R = axis_angle_to_matrix(poses[:, : 3 * J].reshape(N, J, 3))
    root = torch.as_tensor(np.asarray(trans, dtype=np.float64)) + torch.as_tensor(SMPL_PELVIS_REST)
    if up == "z":
        C = torch.as_tensor(Z_UP_TO_Y_UP)
        R[:, 0] = C @ R[:, 0]
        root = root @ C.T
    return Motion(skel, R, skel.translations(N, root), fps=fps, name=name)


@register
class AmassSource(MotionSource):
    name = "amass"
    split_references_from = ("kit",)  # KIT-ML's motions are AMASS's KIT subset

    def exclusion_warning(self, clip_ids: list[str], matched: set[str], entries: list[str]) -> str | None:
        if any(e.startswith("kit:@") for e in entries) and not any(k.startswith("amass:") for k in matched):
            return ("amass: data.exclude lists KIT splits, but no AMASS clip id matches their AMASS paths (ids look "
                    f"like {clip_ids[0] if clip_ids else ''!r}; expected KIT/<subject>/<name>_poses): is "
                    "data.amass.root the AMASS root folder?")
        return None
    config_class = AmassConfig
    folder = "amass"
    convention = "smpl"

    def items(self) -> list[Item]:
        root, files = self.find_files("*.npz", "<dataset>/<subject>/<clip>.npz files with poses, trans, "
                                      "mocap_framerate", keep=lambda p: p.name != "shape.npz")
        return self.limit([Item(p.relative_to(root).with_suffix("").as_posix(), (str(p),), str(p)) for p in files])

    def load(self, item: Item) -> Clip:
        path = Path(item.data)
        try:
            with np.load(path, allow_pickle=False) as z:
                missing = [k for k in ("poses", "trans", "mocap_framerate") if k not in z]
                if missing:
                    raise DataError(f"{path}: missing keys {missing} (has {sorted(z.keys())})")
                poses, trans, fps = z["poses"], z["trans"], float(z["mocap_framerate"])
        except (OSError, ValueError) as e:
            raise DataError(f"{path}: cannot read AMASS npz: {e}") from e
        if poses.ndim != 2 or poses.shape[1] < 66 or trans.shape != (poses.shape[0], 3):
            raise DataError(f"{path}: poses {poses.shape} / trans {trans.shape}: expected (N, >=66) and (N, 3)")
        motion = smpl_motion(poses, trans, fps, up="z", name=item.id)
        return Clip(item.id, motion, keys=(f"amass:{item.id}",))
