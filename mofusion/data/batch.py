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
        music_features: (B, N, 35) AIST++ music features aligned with the motion frames (``data.music_features``),
            zero where a sample has none or its song has ended; or None.
        music_features_mask: (B, N) bool, True on real feature frames; None with ``music_features``.
    """

    text: list[str | None] | None = None
    music: torch.Tensor | None = None
    music_mask: torch.Tensor | None = None
    sample_rate: int = 0
    music_features: torch.Tensor | None = None
    music_features_mask: torch.Tensor | None = None

    @property
    def empty(self) -> bool:
        return self.text is None and self.music is None and self.music_features is None

    def has(self, kind: str) -> torch.Tensor:
        """(B,) bool: which samples carry a condition of ``kind`` ("text" or "music")."""
        if kind == "text":
            n = len(self.text) if self.text is not None else (0 if self.music is None else self.music.shape[0])
            return torch.tensor([t is not None for t in self.text] if self.text is not None else [False] * n)
        if kind == "music":
            mask = self.music_features_mask if self.music_features is not None else self.music_mask
            if mask is None:
                return torch.zeros(len(self.text or []), dtype=torch.bool)
            return mask.any(1).cpu()
        raise ValueError(f"unknown condition kind {kind!r}")

    def select(self, idx: list[int]) -> "Conditions":
        """The conditions of samples ``idx`` (so an encoder runs only where a condition is kept)."""
        ix = torch.as_tensor(idx, dtype=torch.long)
        return Conditions(
            text=None if self.text is None else [self.text[i] for i in idx],
            music=None if self.music is None else self.music.index_select(0, ix.to(self.music.device)),
            music_mask=None if self.music_mask is None else self.music_mask.index_select(0, ix.to(self.music_mask.device)),
            sample_rate=self.sample_rate,
            music_features=None if self.music_features is None else self.music_features.index_select(
                0, ix.to(self.music_features.device)),
            music_features_mask=None if self.music_features_mask is None else self.music_features_mask.index_select(
                0, ix.to(self.music_features_mask.device)))

    def _map(self, fn) -> "Conditions":
        f = lambda t: None if t is None else fn(t)  # noqa: E731
        return replace(self, music=f(self.music), music_mask=f(self.music_mask),
                       music_features=f(self.music_features), music_features_mask=f(self.music_features_mask))

    def to(self, device) -> "Conditions":
        return self._map(lambda t: t.to(device, non_blocking=True))

    def pin_memory(self) -> "Conditions":
        return self._map(lambda t: t.pin_memory())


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
