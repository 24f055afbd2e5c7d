"""Forward kinematics, batched and differentiable (IK descends through it)."""

from __future__ import annotations

from typing import Sequence

import torch


def forward_kinematics(
    rotations: torch.Tensor, translations: torch.Tensor, parents: Sequence[int]
) -> tuple[torch.Tensor, torch.Tensor]:
    """Local rotations and translations to global rotations and positions.

    Args:
        rotations: local rotation matrices (..., J, 3, 3). The root's is global.
        translations: local translations (..., J, 3) in the skeleton's units:
            the root position for joint 0, the rest offset (or the per-frame
            translation channel) for the others.
        parents: parent index per joint, topologically ordered, -1 for the root.

    Returns:
        (global rotations (..., J, 3, 3), global positions (..., J, 3)).

    Joint j: ``G_j = G_p @ R_j`` and ``P_j = P_p + G_p @ t_j``. A Python loop over
    joints (J <= ~60) keeps it out-of-place, hence differentiable; every op is
    batched over all leading dimensions.
    """
    J = rotations.shape[-3]
    if translations.shape[-2] != J or len(parents) != J:
        raise ValueError(f"FK: {J} rotations, {translations.shape[-2]} translations, {len(parents)} parents")
    g_rot: list[torch.Tensor] = []
    g_pos: list[torch.Tensor] = []
    for j, p in enumerate(parents):
        R = rotations[..., j, :, :]
        t = translations[..., j, :]
        if p < 0:
            g_rot.append(R)
            g_pos.append(t)
        else:
            if p >= j:
                raise ValueError(f"FK: parents must be topologically ordered (joint {j} has parent {p})")
            Gp = g_rot[p]
            g_rot.append(Gp @ R)
            g_pos.append(g_pos[p] + (Gp @ t[..., None])[..., 0])
    return torch.stack(g_rot, dim=-3), torch.stack(g_pos, dim=-2)
