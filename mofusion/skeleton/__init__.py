"""Skeletons, motions, forward kinematics, the canonical skeleton and retargeting."""

from mofusion.skeleton.canonical import canonical_skeleton
from mofusion.skeleton.kinematics import forward_kinematics
from mofusion.skeleton.motion import Motion, load_bvh, motion_from_bvh, motion_to_bvh, save_bvh
from mofusion.skeleton.skeleton import GROUP_NAMES, Skeleton, topology_groups

__all__ = [
    "GROUP_NAMES", "Motion", "Skeleton", "canonical_skeleton", "forward_kinematics", "load_bvh",
    "motion_from_bvh", "motion_to_bvh", "save_bvh", "topology_groups",
]
