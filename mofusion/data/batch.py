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

    def has(self, kind: str) -> torch.Tensor:
        """(B,) bool: which samples carry a condition of ``kind`` ("text" or "music")."""
        if kind == "text":
            n = len(self.text) if self.text is not None else (0 if self.music is None else self.music.shape[0])
            return torch.tensor([t is not None for t in self.text] if self.text is not None else [False] * n)
        if kind == "music":
            if self.music is None:
                return torch.zeros(len(self.text or []), dtype=torch.bool)
            return self.music_mask.any(1).cpu()
        raise ValueError(f"unknown condition kind {kind!r}")

    def select(self, idx: list[int]) -> "Conditions":
        """The conditions of samples ``idx`` (so an encoder runs only where a condition is kept)."""
        ix = torch.as_tensor(idx, dtype=torch.long)
        return Conditions(
            text=None if self.text is None else [self.text[i] for i in idx],
            music=None if self.music is None else self.music.index_select(0, ix.to(self.music.device)),
            music_mask=None if self.music_mask is None else self.music_mask.index_select(0, ix.to(self.music_mask.device)),
            sample_rate=self.sample_rate)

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
