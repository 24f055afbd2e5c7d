"""Music condition tokens: frozen AIST++ features, a small trainable projection, frame-aligned positions.

What is frozen and what trains: the 35-d features (:mod:`mofusion.formats.music`, librosa) are computed
once and never see a gradient; the encoder's standardisation (per-feature mean and std, buffers set by
:meth:`MusicEncoder.fit`) is fixed; the linear projection to the denoiser's ``cond_dim`` trains with the
stage. Token k carries the music of motion frame k and the same sinusoidal position code (Vaswani et al.
2017), so cross-attention can align the two.
"""

from __future__ import annotations

import torch
from torch import nn

from mofusion.formats.music import CHROMA, ENVELOPE, MFCC, MUSIC_DIM
from mofusion.nn.denoiser import ConditionEncoder, sinusoid


#: standardised distance (|z|) past which music lies far outside what an encoder was fitted on: held-out
#: click tracks of the built-in corpus stay under 5 in every group (their onset envelope peaks at 4.8), while
#: the shared real songs' MFCCs reach 6 to 11 against them, and dances to those jump about
#: (benchmarks/README.md, stop 26)
FAR_Z = 6.0


class MusicEncoder(ConditionEncoder):
    """``Conditions.music_features`` (B, N, 35) and their mask -> ``(tokens (B, N, dim), mask (B, N))``."""

    kind = "music"
    #: token k carries motion frame k: a denoiser with ``frame_cond`` also adds it to motion token k
    frame_aligned = True

    def __init__(self, dim: int, in_dim: int = MUSIC_DIM):
        super().__init__()
        self.dim = int(dim)
        self.register_buffer("mean", torch.zeros(in_dim))
        self.register_buffer("std", torch.ones(in_dim))
        self.proj = nn.Linear(in_dim, self.dim)

    @torch.no_grad()
    def fit(self, features: torch.Tensor) -> None:
        """Standardisation from real feature frames (F, 35); one-hot columns keep a floor of 0.1."""
        x = torch.as_tensor(features, dtype=torch.float32).reshape(-1, self.mean.numel())
        self.mean.copy_(x.mean(0))
        self.std.copy_(x.std(0).clamp_min(0.1))

    @torch.no_grad()
    def farthest(self, features) -> dict[str, float]:
        """The largest standardised distance |x - mean| / std of feature frames (F >= 1, 35) from the music this
        encoder was fitted on, per continuous group: ``envelope``, ``mfcc``, ``chroma`` (the one-hot
        peaks and beats are not distances). Compare with :data:`FAR_Z`."""
        x = torch.as_tensor(features, dtype=torch.float32).reshape(-1, self.mean.numel())
        z = ((x - self.mean.float().cpu()) / self.std.float().cpu()).abs()
        return {name: float(z[:, sl].max()) for name, sl in (("envelope", ENVELOPE), ("mfcc", MFCC), ("chroma", CHROMA))}

    def encode_features(self, feats: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = (feats.to(self.proj.weight.dtype) - self.mean) / self.std
        tok = self.proj(x) + sinusoid(x.shape[1], self.dim, x.device, x.dtype)[None]
        return tok * mask[..., None].to(tok.dtype), mask

    def forward(self, conditions) -> tuple[torch.Tensor, torch.Tensor]:
        if conditions.music_features is None:
            raise ValueError("MusicEncoder reads Conditions.music_features: set data.music_features=true")
        return self.encode_features(conditions.music_features, conditions.music_features_mask)
