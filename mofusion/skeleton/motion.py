"""The :class:`Motion` data structure, and the file units a skeleton may be in.

The bridge to BVH files (:func:`mofusion.formats.bvh_motion.load_bvh` and friends) lives in
``formats``, which sits above ``skeleton`` in the one-way flow."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch

from mofusion.skeleton.kinematics import forward_kinematics
from mofusion.errors import SkeletonError
from mofusion.skeleton.skeleton import Skeleton

UNIT_CANDIDATES = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "cmu": 0.0254 / 0.45}


@dataclass(eq=False)
class Motion:
    """A clip on one skeleton.

    Attributes:
        skeleton: the :class:`Skeleton`.
        rotations: local rotation matrices (N, J, 3, 3); the root's is global.
        translations: local translations (N, J, 3) in skeleton units; joint 0
            holds the root position, the others their offset (or per-frame
            translation where ``skeleton.translated``).
        fps: frames per second.
        name: a clip id.
    """

    skeleton: Skeleton
    rotations: torch.Tensor
    translations: torch.Tensor
    fps: float
    name: str = ""

    @property
    def num_frames(self) -> int:
        return int(self.rotations.shape[0])

    @property
    def root_position(self) -> torch.Tensor:
        return self.translations[:, 0]

    def fk(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(global rotations (N, J, 3, 3), global positions (N, J, 3)) in skeleton units."""
        return forward_kinematics(self.rotations, self.translations, self.skeleton.parents)

    def positions(self) -> torch.Tensor:
        return self.fk()[1]

    def slice(self, start: int, stop: int) -> "Motion":
        return replace(self, rotations=self.rotations[start:stop], translations=self.translations[start:stop])

    def to(self, dtype: torch.dtype) -> "Motion":
        return replace(self, rotations=self.rotations.to(dtype), translations=self.translations.to(dtype))

    def reordered(self, names) -> "Motion":
        """The clip with its joints in the order ``names`` (see :meth:`Skeleton.reordered`)."""
        skel, perm = self.skeleton.reordered(names)
        return Motion(skel, self.rotations[:, perm], self.translations[:, perm], fps=self.fps, name=self.name)

    def conformed(self, skeleton: Skeleton, what: str = "clip") -> "Motion":
        """The clip with its joints matched by name to ``skeleton``'s order and tree.

        A BVH read back arrives in file (depth-first) order, whatever order the skeleton it was written
        from used; this is the one place that puts it back. Raises :class:`SkeletonError` naming
        ``what`` when the joint names or the parent of any joint differ.
        """
        mine, theirs = self.skeleton.joint_names, skeleton.joint_names
        if set(mine) != set(theirs) or len(mine) != len(theirs):
            missing = [n for n in theirs if n not in mine]
            extra = [n for n in mine if n not in theirs]
            raise SkeletonError(f"{what}: its joints do not match skeleton {skeleton.name!r} ({skeleton.num_joints} "
                                f"joints): missing {missing[:8]}, unexpected {extra[:8]}")
        out = self if mine == theirs else self.reordered(theirs)
        for j, (p, q) in enumerate(zip(out.skeleton.parents, skeleton.parents)):
            if p != q:
                pn = lambda k: theirs[k] if k >= 0 else None  # noqa: E731
                raise SkeletonError(f"{what}: joint {theirs[j]!r} has parent {pn(p)!r}, skeleton "
                                    f"{skeleton.name!r} gives it {pn(q)!r}")
        return out


def guess_unit(height: float) -> tuple[str, float]:
    """Pick the unit whose scale turns a foot-to-head bone-length sum into ~1.65 m.

    Returns (unit name, metres per unit). Chooses in log space among m, cm, mm,
    inch and CMU units (1/0.45 inch).
    """
    target = 1.65
    best = min(UNIT_CANDIDATES.items(), key=lambda kv: abs(np.log(max(height, 1e-9) * kv[1] / target)))
    return best
