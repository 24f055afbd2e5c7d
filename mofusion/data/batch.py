"""Typed batch payloads: what the data module hands to every stage."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import torch


@dataclass
class Conditions:
    """Raw conditions of a batch (encoders come later and turn them into tokens).

    Attributes:
        text: (B,) one sentence per sample, None where the clip has none; None when no sample has text.
        music: (B, S) float32 waveform windows aligned with the motion windows, zero-padded; or None.
        music_mask: (B, S) bool, True on real samples; None with ``music``.
        sample_rate: Hz of ``music`` (0 without music).
    """

    text: list[str | None] | None = None
    music: torch.Tensor | None = None
    music_mask: torch.Tensor | None = None
    sample_rate: int = 0

    @property
    def empty(self) -> bool:
        return self.text is None and self.music is None

    def to(self, device) -> "Conditions":
        mv = lambda t: None if t is None else t.to(device, non_blocking=True)  # noqa: E731
        return replace(self, music=mv(self.music), music_mask=mv(self.music_mask))

    def pin_memory(self) -> "Conditions":
        pin = lambda t: None if t is None else t.pin_memory()  # noqa: E731
        return replace(self, music=pin(self.music), music_mask=pin(self.music_mask))


@dataclass
class MotionBatch:
    """A batch of motion windows.

    Attributes:
        features: (B, N, D) float32 Z-normalised features (see :mod:`mofusion.motion.features`).
        mask: (B, N) bool, True on real frames (False on padding).
        skeleton: the skeleton id every sample is on ("canonical" or a source's native rig).
        fps: frames per second of every sample.
        conditions: the raw :class:`Conditions`.
        source: (B,) source names; clip_id: (B,) clip ids; start: (B,) window start frames.
    """

    features: torch.Tensor
    mask: torch.Tensor
    skeleton: str
    fps: float
    conditions: Conditions = field(default_factory=Conditions)
    source: list[str] = field(default_factory=list)
    clip_id: list[str] = field(default_factory=list)
    start: torch.Tensor | None = None

    @property
    def batch_size(self) -> int:
        return int(self.features.shape[0])

    @property
    def num_frames(self) -> int:
        return int(self.features.shape[1])

    def to(self, device) -> "MotionBatch":
        return replace(self, features=self.features.to(device, non_blocking=True),
                       mask=self.mask.to(device, non_blocking=True), conditions=self.conditions.to(device))

    def pin_memory(self) -> "MotionBatch":
        return replace(self, features=self.features.pin_memory(), mask=self.mask.pin_memory(),
                       conditions=self.conditions.pin_memory())
