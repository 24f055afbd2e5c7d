"""Weight-space merges of stage checkpoints: a weighted mean of their weights, written as a checkpoint of
the same contract.

Two uses, one rule:

* **Interpolating a fine-tuning with its prior** (WiSE-FT: Wortsman et al. 2022, "Robust fine-tuning of
  zero-shot models"): ``(1 - alpha) * prior + alpha * fine-tuned``. A fine-tuning that fits its training
  conditions closely can lose what the prior knew of conditions it never saw; the interpolation trades
  the two, and the paper finds it often beats both ends on the unseen ones.
* **Averaging checkpoints of one run** (a uniform "model soup" of steps along one trajectory).

The rule: every floating tensor that all sources hold with the same shape is replaced by the weighted mean
of the sources' tensors (computed in float64, stored in the base's dtype). The **base** is the last source:
its stage, hyperparameters, metadata block and every tensor the others lack (a fine-tuning's buffers, an
adapter) are kept as they are. Integer tensors are the base's. Every ``backbone.`` tensor of the base must be
in every source with its shape, and the sources must share codec, feature spec, skeleton, fps, normaliser
and text encoder: otherwise a one-line :class:`~mofusion.errors.ConfigError` names the file and what
differs. The merged file records its sources (path, sha256, stage, weight) under
``checkpoint["mofusion"]["merged"]``; it holds no optimizer state, so it samples and initialises later
stages (``init_from``) but does not resume a training run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import torch

from mofusion.errors import ConfigError
from mofusion.stages.checkpoint import StageCheckpoint, file_sha256, read_checkpoint
from mofusion.utils.io import atomic_torch_save

#: Lightning's training-state entries, dropped from a merged file (no optimizer state is a mean of others)
TRAINING_STATE = ("optimizer_states", "lr_schedulers", "loops", "callbacks", "MixedPrecision")


@dataclass
class MergeReport:
    """What :func:`merge_checkpoints` wrote: the file, its stage, the sources with their normalised weights,
    how many tensors were averaged and which the base kept alone."""

    out: Path
    stage: str
    sources: list[dict]
    averaged: int
    kept: list[str] = field(default_factory=list)

    def summary(self) -> str:
        # the run folder too: a fine-tuning and its prior are both ".../checkpoints/last.ckpt"
        ws = ", ".join(f"{_short(s['path'])}: {s['weight']:.3g}" for s in self.sources)
        kept = f"; {len(self.kept)} kept from the base alone" if self.kept else ""
        return (f"wrote {self.out}: a {self.stage} checkpoint, the weighted mean of {len(self.sources)} checkpoints "
                f"({ws}); {self.averaged} tensors averaged{kept}")


def _short(path: str) -> str:
    p = Path(path)
    run = p.parent.parent.name if p.parent.name == "checkpoints" else p.parent.name
    return f"{run}/{p.name}" if run else p.name


def normalised_weights(weights: Sequence[float] | None, n: int) -> list[float]:
    """``weights`` (one per source, >= 0, not all 0) scaled to sum to 1; None: uniform."""
    if weights is None:
        return [1.0 / n] * n
    w = [float(x) for x in weights]
    if len(w) != n:
        raise ConfigError(f"{len(w)} weights for {n} checkpoints: give one weight per checkpoint")
    if any(not math.isfinite(x) or x < 0 for x in w) or sum(w) <= 0:
        raise ConfigError(f"weights {w}: each must be finite and >= 0, and not all 0")
    s = sum(w)
    return [x / s for x in w]


def _same(a, b) -> bool:
    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        return (isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor) and a.shape == b.shape
                and torch.allclose(a.double(), b.double(), rtol=1e-5, atol=1e-7))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return a == b


def _check_compatible(base: StageCheckpoint, other: StageCheckpoint) -> None:
    """Raise naming ``other`` where its data, normaliser or text encoder differ from the base's."""
    for key in ("feature_spec", "fps", "skeleton", "normalizer"):
        if not _same(base.meta[key], other.meta[key]):
            raise ConfigError(f"{other.path}: its {key} differs from the base's ({base.path}); only checkpoints of "
                              "the same data and normaliser can be merged")
    te_b, te_o = base.meta.get("text_encoder"), other.meta.get("text_encoder")
    if te_b and te_o and (te_b.get("weights_sha256"), te_b.get("hidden_size")) != (
            te_o.get("weights_sha256"), te_o.get("hidden_size")):
        raise ConfigError(f"{other.path}: trained with text encoder {te_o.get('path')}, the base "
                          f"({base.path}) with {te_b.get('path')}")
    for k, v in base.state_dict.items():
        if not k.startswith("backbone."):
            continue
        o = other.state_dict.get(k)
        if o is None:
            raise ConfigError(f"{other.path}: lacks the base's backbone tensor {k!r} (a different model or "
                              "condition path); only backbones of one architecture can be merged")
        if tuple(o.shape) != tuple(v.shape):
            raise ConfigError(f"{other.path}: backbone tensor {k!r} is {tuple(o.shape)}, the base's "
                              f"{tuple(v.shape)}; only backbones of one architecture can be merged")


def merge_checkpoints(paths: Sequence[str | Path], out: str | Path,
                      weights: Sequence[float] | None = None) -> MergeReport:
    """Write the weighted mean of the checkpoints at ``paths`` to ``out`` (the last path is the base; see the
    module docstring). ``weights``: one per path, normalised to sum 1 (None: uniform)."""
    paths = [Path(p) for p in paths]
    if len(paths) < 2:
        raise ConfigError("merging needs at least 2 checkpoints")
    out = Path(out)
    for p in paths:
        if p.exists() and out.exists() and out.resolve() == p.resolve():
            raise ConfigError(f"--out {out}: that is one of the checkpoints being merged; write elsewhere")
    w = normalised_weights(weights, len(paths))
    cks = [read_checkpoint(p) for p in paths]
    base = cks[-1]
    for ck in cks[:-1]:
        _check_compatible(base, ck)
    merged, kept, averaged = {}, [], 0
    for k, v in base.state_dict.items():
        shared = all(k in ck.state_dict and tuple(ck.state_dict[k].shape) == tuple(v.shape) for ck in cks[:-1])
        if not torch.is_floating_point(v) or not shared:
            merged[k] = v.clone()
            if torch.is_floating_point(v):
                kept.append(k)
            continue
        acc = torch.zeros(v.shape, dtype=torch.float64)
        for wi, ck in zip(w, cks):
            acc += wi * ck.state_dict[k].double()
        merged[k] = acc.to(v.dtype)
        averaged += 1
    raw = torch.load(base.path, map_location="cpu", weights_only=False)
    for key in TRAINING_STATE:
        raw.pop(key, None)
    raw["state_dict"] = merged
    sources = [{"path": str(ck.path.resolve()), "sha256": file_sha256(ck.path), "stage": ck.stage, "weight": wi}
               for ck, wi in zip(cks, w)]
    raw["mofusion"] = {**raw["mofusion"], "merged": {"sources": sources, "base": str(base.path.resolve())}}
    atomic_torch_save(raw, out)
    return MergeReport(out, base.stage, sources, averaged, kept)
