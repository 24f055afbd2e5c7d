"""Foot skating: how often a foot near the floor slides, and how fast."""

from __future__ import annotations

import torch
from torchmetrics import Metric

from mofusion.motion.features import foot_contacts


class FootSkating(Metric):
    """Share of frames in which a foot is within ``height`` metres of the floor yet moves faster than
    ``speed`` m/s horizontally, and the mean horizontal speed of those skating feet (the skid speed).

    ``FootSkating(feet, fps, height=0.05, speed=0.5)``; ``update(positions, mask=None)``:
    (B, N, J, 3) positions in metres, Y up; the floor is each clip's lowest foot height. Contacts
    use :func:`mofusion.motion.features.foot_contacts` with an unlimited speed (height only).
    ``compute()`` returns ``{"skate_ratio", "skid_speed"}`` (m/s).
    """

    full_state_update = False

    def __init__(self, feet: list[int], fps: float, height: float = 0.05, speed: float = 0.5, **kwargs):
        super().__init__(**kwargs)
        self.feet, self.fps, self.height, self.speed = list(feet), float(fps), float(height), float(speed)
        for name in ("skating", "frames", "skid", "skid_count"):
            self.add_state(name, default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, positions: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        """positions (B, N, J, 3); mask (B, N) bool with the real frames first (padding at the end):
        each clip's floor and speeds use its real frames only, so padding changes nothing."""
        B, N = positions.shape[:2]
        lengths = [N] * B if mask is None else mask.sum(1).tolist()
        for b, L in enumerate(lengths):
            p = positions[b, : int(L)].double()
            if p.shape[0] == 0:
                continue
            near = foot_contacts(p, self.fps, self.feet, self.height, float("inf"))  # (L, F)
            f = p[:, self.feet][..., [0, 2]]
            v = torch.gradient(f, dim=0)[0].norm(dim=-1) * self.fps if p.shape[0] > 1 else torch.zeros_like(near, dtype=p.dtype)
            skate = near & (v > self.speed)
            self.skating += skate.any(-1).sum()
            self.frames += p.shape[0]
            self.skid += v[skate].sum()
            self.skid_count += skate.sum()

    def compute(self) -> dict[str, torch.Tensor]:
        ratio = self.skating / self.frames.clamp_min(1)
        speed = self.skid / self.skid_count.clamp_min(1)
        return {"skate_ratio": ratio.float(), "skid_speed": speed.float()}
