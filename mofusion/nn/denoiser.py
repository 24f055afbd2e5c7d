"""The x0-predicting Transformer denoiser.

``Denoiser(x_t, t, mask, cond) -> x0_hat``:

* x_t (B, N, D) noisy features (D from the feature spec: the stage passes
  ``in_dim``; no width is typed in here);
* t (B,) or (B, N) integer steps in 0..T; row 0 of the step table is the "known"
  step (in-betweening's given frames);
* mask (B, N) bool, True on real frames (key padding);
* cond: :class:`ConditionTokens` or None (no condition in the batch: the
  cross-attention is skipped).

Each token is ``in_proj(x_t) + step_embedding[t] + sinusoid(position)``. The
sinusoidal position code is defined for any N; the model is trained on the
window lengths of its data (8-512 frames by default) and longer sequences, up to
and beyond 1024, run but are extrapolation. Blocks are pre-norm: bidirectional
self-attention with a key-padding mask, cross-attention to the condition tokens,
and a GELU FFN, all on ``nn.Linear`` plus ``F.scaled_dot_product_attention``
(``nn.MultiheadAttention`` copies weights under bf16 autocast; attention dropout
would knock SDPA off its fast kernel, so there is none).

A dropped condition is gated to zero per sample (``ConditionTokens.keep``);
its key mask is opened to every token so that SDPA never sees a fully masked
row (which yields NaN), and the gate zeroes the result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch
import torch.nn.functional as F
from torch import nn


@dataclass
class DenoiserConfig:
    """Width and depth. ``ffn``: hidden width of the feed-forward layer; ``cond_dim``: width of the
    condition tokens coming from the frozen encoders; ``num_steps``: T."""

    layers: int = 4
    heads: int = 4
    width: int = 256
    ffn: int = 1024
    cond_dim: int = 384
    num_steps: int = 200
    dropout: float = 0.0
    #: a frame-aligned condition path: frame k's condition token (music) is projected and added to motion
    #: token k, besides cross-attention; zero-initialised, so a backbone gains it without changing
    frame_cond: bool = False


PRESETS: dict[str, DenoiserConfig] = {
    # about 4.3M parameters: CPU work and tests
    "tiny": DenoiserConfig(layers=4, heads=4, width=256, ffn=1024),
    # about 50M
    "small": DenoiserConfig(layers=12, heads=8, width=512, ffn=2048),
    # the paper's 250M: 12 layers, 16 heads, hidden 1024; FFN 6144 reaches ~252M (4x would give ~201M)
    "paper": DenoiserConfig(layers=12, heads=16, width=1024, ffn=6144),
}


def preset(name: str, **overrides) -> DenoiserConfig:
    if name not in PRESETS:
        raise KeyError(f"unknown model preset {name!r}; valid: {sorted(PRESETS)}")
    return replace(PRESETS[name], **overrides)


@dataclass
class ConditionTokens:
    """Encoded conditions. tokens (B, M, C); mask (B, M) bool, True on real tokens; keep (B,) bool,
    False where the condition is dropped (classifier-free training) or absent. ``frame`` (B, N, C): the
    frame-aligned tokens (music: token k is motion frame k), zero where absent or dropped; or None."""

    tokens: torch.Tensor
    mask: torch.Tensor
    keep: torch.Tensor
    frame: torch.Tensor | None = None


class ConditionEncoder(nn.Module):
    """The typed interface of a frozen condition encoder (text: a Hugging Face model; music: audio
    features). ``kind`` names the :class:`~mofusion.data.batch.Conditions` field it reads;
    ``forward(conditions)`` returns ``(tokens (B, M, dim), mask (B, M) bool)`` for those samples."""

    kind: str = ""
    dim: int = 0

    def forward(self, conditions) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError


def sinusoid(n: int, width: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """(n, width) sinusoidal position code (Vaswani et al. 2017, sec. 3.5)."""
    pos = torch.arange(n, device=device, dtype=torch.float32)[:, None]
    freq = torch.exp(torch.arange(0, width, 2, device=device, dtype=torch.float32) * (-math.log(10000.0) / width))
    pe = torch.zeros(n, width, device=device)
    pe[:, 0::2] = torch.sin(pos * freq)
    pe[:, 1::2] = torch.cos(pos * freq[: width // 2])
    return pe.to(dtype)


class SelfAttention(nn.Module):
    def __init__(self, width: int, heads: int):
        super().__init__()
        if width % heads:
            raise ValueError(f"width {width} is not divisible by heads {heads}")
        self.heads = heads
        self.qkv = nn.Linear(width, 3 * width)
        self.out = nn.Linear(width, width)

    def forward(self, x: torch.Tensor, key_mask: torch.Tensor | None) -> torch.Tensor:
        B, N, W = x.shape
        q, k, v = self.qkv(x).view(B, N, 3, self.heads, W // self.heads).permute(2, 0, 3, 1, 4)
        am = None if key_mask is None else key_mask[:, None, None, :]
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=am)
        return self.out(y.transpose(1, 2).reshape(B, N, W))


class CrossAttention(nn.Module):
    def __init__(self, width: int, heads: int):
        super().__init__()
        self.heads = heads
        self.q = nn.Linear(width, width)
        self.kv = nn.Linear(width, 2 * width)
        self.out = nn.Linear(width, width)

    def forward(self, x: torch.Tensor, ctx: torch.Tensor, key_mask: torch.Tensor) -> torch.Tensor:
        B, N, W = x.shape
        M = ctx.shape[1]
        h = self.heads
        q = self.q(x).view(B, N, h, W // h).transpose(1, 2)
        k, v = self.kv(ctx).view(B, M, 2, h, W // h).permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=key_mask[:, None, None, :])
        return self.out(y.transpose(1, 2).reshape(B, N, W))


class Block(nn.Module):
    """Pre-norm: x += SA(LN x); x += gate * CA(LN x, cond); x += FFN(LN x)."""

    def __init__(self, cfg: DenoiserConfig):
        super().__init__()
        w = cfg.width
        self.norm1, self.attn = nn.LayerNorm(w), SelfAttention(w, cfg.heads)
        self.norm2, self.cross = nn.LayerNorm(w), CrossAttention(w, cfg.heads)
        self.norm3 = nn.LayerNorm(w)
        self.ffn = nn.Sequential(nn.Linear(w, cfg.ffn), nn.GELU(), nn.Linear(cfg.ffn, w))
        self.drop = nn.Dropout(cfg.dropout)

    def forward(self, x, key_mask, ctx=None, ctx_mask=None, gate=None):
        x = x + self.drop(self.attn(self.norm1(x), key_mask))
        if ctx is not None:
            x = x + self.drop(self.cross(self.norm2(x), ctx, ctx_mask)) * gate
        return x + self.drop(self.ffn(self.norm3(x)))


class Denoiser(nn.Module):
    """f(x_t, t, c) -> x0 (see the module docstring). ``in_dim`` = D of the feature spec."""

    def __init__(self, cfg: DenoiserConfig, in_dim: int):
        super().__init__()
        self.cfg, self.in_dim = cfg, int(in_dim)
        w = cfg.width
        self.in_proj = nn.Linear(self.in_dim, w)
        self.step_embedding = nn.Embedding(cfg.num_steps + 1, w)
        self.cond_proj = nn.Linear(cfg.cond_dim, w)
        self.frame_proj = nn.Linear(cfg.cond_dim, w) if cfg.frame_cond else None
        self.blocks = nn.ModuleList(Block(cfg) for _ in range(cfg.layers))
        self.norm = nn.LayerNorm(w)
        self.out_proj = nn.Linear(w, self.in_dim)
        # whether row 0 ("known") of the step table has been trained; a stage that marks tokens known
        # and starts from a checkpoint where it was not initialises it from row 1
        self.register_buffer("known_step_trained", torch.zeros((), dtype=torch.bool))
        self.apply(self._init)
        if self.frame_proj is not None:  # zero: a backbone gains the path without changing
            nn.init.zeros_(self.frame_proj.weight)

    @staticmethod
    def _init(m: nn.Module):
        if isinstance(m, nn.Linear):
            nn.init.normal_(m.weight, std=0.02)
            nn.init.zeros_(m.bias)
        elif isinstance(m, nn.Embedding):
            nn.init.normal_(m.weight, std=0.02)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    @torch.no_grad()
    def init_known_step_from_first(self) -> bool:
        """Copy step row 1 into row 0 if row 0 never trained; returns whether it copied."""
        if bool(self.known_step_trained):
            return False
        self.step_embedding.weight[0].copy_(self.step_embedding.weight[1])
        return True

    def forward(self, x_t: torch.Tensor, t: torch.Tensor, mask: torch.Tensor | None = None,
                cond: ConditionTokens | None = None) -> torch.Tensor:
        B, N, _ = x_t.shape
        if t.dim() == 1:
            t = t[:, None].expand(B, N)
        if self.training:
            self.known_step_trained.logical_or_((t == 0).any())  # no host sync
        if mask is not None and bool(mask.all()):
            mask = None  # no padding: SDPA may then pick its fastest (flash) kernel
        h = self.in_proj(x_t) + self.step_embedding(t) + sinusoid(N, self.cfg.width, x_t.device, x_t.dtype)
        ctx = ctx_mask = gate = None
        if cond is not None:
            keep = cond.keep & cond.mask.any(1)
            if bool(keep.any()):
                ctx = self.cond_proj(cond.tokens)
                # dropped rows attend to everything (never a fully masked row) and are gated to zero
                ctx_mask = cond.mask | ~keep[:, None]
                gate = keep.to(h.dtype)[:, None, None]
            if self.frame_proj is not None and cond.frame is not None and cond.frame.shape[1] == N:
                h = h + self.frame_proj(cond.frame.to(h.dtype))
        for blk in self.blocks:
            h = blk(h, mask, ctx, ctx_mask, gate)
        return self.out_proj(self.norm(h))
