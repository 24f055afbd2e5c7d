"""Skeletons, motions, forward kinematics, the canonical skeleton and retargeting.

Reading and writing BVH: :mod:`mofusion.formats.bvh_motion` (``load_bvh``, ``save_bvh``, ...)."""

from mofusion.skeleton.canonical import canonical_skeleton
from mofusion.skeleton.kinematics import forward_kinematics
from mofusion.skeleton.motion import Motion
from mofusion.skeleton.skeleton import GROUP_NAMES, Skeleton, topology_groups

__all__ = ["GROUP_NAMES", "Motion", "Skeleton", "canonical_skeleton", "forward_kinematics", "topology_groups"]
