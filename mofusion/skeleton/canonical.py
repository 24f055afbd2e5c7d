"""The canonical pretraining skeleton: the SMPL-H body, 22 joints, T-pose, Y up, metres.

Offsets are SMPL's neutral mean-shape rest offsets to the parent, with +x to
the body's left and +z forward.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from mofusion.skeleton.skeleton import Skeleton

CANONICAL_JOINTS = (
    "pelvis", "L_hip", "R_hip", "spine1", "L_knee", "R_knee", "spine2", "L_ankle", "R_ankle", "spine3",
    "L_foot", "R_foot", "neck", "L_collar", "R_collar", "head", "L_shoulder", "R_shoulder", "L_elbow",
    "R_elbow", "L_wrist", "R_wrist",
)  # fmt: skip
CANONICAL_PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)
CANONICAL_OFFSETS = np.array([
    [0.0, 0.0, 0.0],
    [0.0695, -0.0914, -0.0068], [-0.0677, -0.0905, -0.0043], [-0.0025, 0.1090, -0.0267],
    [0.0343, -0.3752, -0.0045], [-0.0383, -0.3826, -0.0089], [0.0055, 0.1352, 0.0011],
    [-0.0136, -0.3980, -0.0437], [0.0158, -0.3984, -0.0423], [0.0015, 0.0529, 0.0254],
    [0.0264, -0.0558, 0.1193], [-0.0254, -0.0481, 0.1233], [-0.0028, 0.2139, -0.0429],
    [0.0788, 0.1217, -0.0341], [-0.0818, 0.1188, -0.0386], [0.0052, 0.0650, 0.0513],
    [0.0910, 0.0305, -0.0089], [-0.0960, 0.0326, -0.0091], [0.2596, -0.0128, -0.0275],
    [-0.2537, -0.0133, -0.0214], [0.2492, 0.0090, -0.0012], [-0.2553, 0.0078, -0.0056],
])  # fmt: skip
#: the pelvis rest position of SMPL's neutral mean shape in the body-model frame (metres): the
#: pelvis sits at ``trans + SMPL_PELVIS_REST`` for SMPL parameters (AMASS, AIST++)
SMPL_PELVIS_REST = np.array([-0.00179506, -0.22333345, 0.02821913])
#: feet used for contacts and floors: ankles and toes
CANONICAL_FEET = ("L_ankle", "R_ankle", "L_foot", "R_foot")


@lru_cache(maxsize=1)
def _canonical() -> Skeleton:
    return Skeleton(
        joint_names=CANONICAL_JOINTS,
        parents=CANONICAL_PARENTS,
        offsets=CANONICAL_OFFSETS,
        end_sites={10: np.array([0.0, 0.0, 0.05]), 11: np.array([0.0, 0.0, 0.05]), 15: np.array([0.0, 0.1, 0.0]),
                   20: np.array([0.08, 0.0, 0.0]), 21: np.array([-0.08, 0.0, 0.0])},
        unit=1.0,
        name="canonical",
    )


def canonical_skeleton() -> Skeleton:
    """The shared canonical :class:`Skeleton` (do not mutate it)."""
    return _canonical()
