"""One checkpoint contract for every stage, and one reader.

Every stage writes the same versioned block, ``checkpoint["mofusion"]``: the stage, the checkpoint
format, the codec version, the feature spec, the skeleton, fps, the canonical normaliser, the
resolved run config, and its parent (the ``init_from`` checkpoint's path and sha256). Weights sit in
Lightning's ``state_dict``, the backbone's under ``backbone.``, whatever the stage.

:func:`read_checkpoint` reads and validates that block; :func:`load_stage` rebuilds the stage's
module through the registry (:func:`register_stage`), so a stage defined anywhere, a test included,
loads without an edit under ``run/`` or ``cli/``. A checkpoint of the wrong stage, of an older format
or without the block gets a one-line :class:`~mofusion.errors.ConfigError` naming the file, what it
is and what was expected.
"""

from __future__ import annotations

import hashlib
import importlib
import pickle
import zipfile
from dataclasses import dataclass
from pathlib import Path

import lightning as L
import torch

from mofusion.errors import ConfigError
from mofusion.motion.features import CODEC_VERSION
from mofusion.stages.common import check_coarse_expert, clip_gradients

#: the layout of ``checkpoint["mofusion"]`` and of the state dict (2: one backbone under ``backbone.``)
CHECKPOINT_FORMAT = 2
META_KEYS = ("format", "stage", "codec_version", "feature_spec", "skeleton", "fps", "normalizer", "run_config",
             "parent")

#: stage name -> LightningModule class
STAGES: dict[str, type] = {}
#: the modules that define the built-in stages (imported on first use of the registry)
BUILTIN_STAGE_MODULES = ("mofusion.stages.pretrain", "mofusion.stages.adapter_warmup",
                         "mofusion.stages.finetune_inbetween", "mofusion.stages.finetune_text2motion",
                         "mofusion.stages.finetune_music2dance")


def register_stage(name: str):
    """Class decorator: make ``name`` a stage that :func:`load_stage` can rebuild."""

    def deco(cls):
        cls.stage_name = name
        STAGES[name] = cls
        return cls

    return deco


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def parent_of(path: str | Path | None) -> dict | None:
    """The ``parent`` entry for a stage started from ``path`` (None for a fresh start)."""
    if not path:
        return None
    return {"path": str(Path(path).resolve()), "sha256": file_sha256(path)}


def stage_metadata(stage: str, *, num_joints: int, skeleton: dict, fps: float, norm_mean: torch.Tensor,
                   norm_std: torch.Tensor, run_config: dict | None, parent: dict | None) -> dict:
    """The block every stage writes into its checkpoints (``on_save_checkpoint``)."""
    return {
        "format": CHECKPOINT_FORMAT, "stage": stage, "codec_version": CODEC_VERSION,
        "feature_spec": {"num_joints": int(num_joints)}, "skeleton": skeleton, "fps": float(fps),
        "normalizer": {"mean": norm_mean.detach().cpu(), "std": norm_std.detach().cpu()},
        "run_config": run_config, "parent": parent,
    }


@dataclass
class StageCheckpoint:
    """A validated checkpoint: its path, stage, metadata block, hyperparameters and state dict."""

    path: Path
    stage: str
    meta: dict
    hparams: dict
    state_dict: dict

    def prefixed(self, prefix: str) -> dict:
        """The state-dict entries under ``prefix`` with the prefix removed (``"backbone."``, ``"adapter."``)."""
        return {k[len(prefix):]: v for k, v in self.state_dict.items() if k.startswith(prefix)}


def _expected(expect) -> tuple[str, ...]:
    if expect is None:
        return ()
    return (expect,) if isinstance(expect, str) else tuple(expect)


def read_checkpoint(path: str | Path, expect: str | tuple[str, ...] | None = None, hint: str = "") -> StageCheckpoint:
    """Read ``path`` and validate its metadata block; ``expect``: the stage(s) the caller can use; ``hint``
    ends the wrong-stage message (what the command needs, and which command makes it)."""
    path = Path(path)
    want = _expected(expect)
    wanted = " or ".join(want) if want else "a MoFusion stage"
    if not path.is_file():
        raise ConfigError(f"{path}: no checkpoint there (expected {wanted})")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=False, mmap=True)
    except (RuntimeError, pickle.UnpicklingError, EOFError, zipfile.BadZipFile, ValueError, OSError) as e:
        raise ConfigError(f"{path}: not a readable checkpoint ({str(e).splitlines()[0][:120]}); expected {wanted}") from None
    meta = ck.get("mofusion") if isinstance(ck, dict) else None
    if not isinstance(meta, dict):
        raise ConfigError(f"{path}: not a MoFusion checkpoint (no 'mofusion' block); expected {wanted}")
    fmt = meta.get("format", 1)
    if fmt != CHECKPOINT_FORMAT:
        raise ConfigError(f"{path}: a {meta.get('stage', 'MoFusion')} checkpoint of format {fmt}, this MoFusion reads "
                          f"format {CHECKPOINT_FORMAT}; retrain it, or use the release that wrote it")
    missing = [k for k in META_KEYS if k not in meta]
    if missing:
        raise ConfigError(f"{path}: the checkpoint's 'mofusion' block lacks {missing}")
    if meta["codec_version"] != CODEC_VERSION:
        raise ConfigError(f"{path}: features of codec version {meta['codec_version']}, this MoFusion reads "
                          f"{CODEC_VERSION}; re-prepare the data and retrain, or use the release that wrote it")
    stage = meta["stage"]
    if want and stage not in want:
        article = "an" if str(stage)[:1].lower() in "aeiou" else "a"
        raise ConfigError(f"{path}: {article} {stage} checkpoint; expected {wanted}" + (f" ({hint})" if hint else ""))
    return StageCheckpoint(path, stage, meta, dict(ck.get("hyper_parameters") or {}), ck.get("state_dict") or {})


def load_stage(path: str | Path, expect: str | tuple[str, ...] | None = None, map_location="cpu", hint: str = ""):
    """The stage module saved at ``path``, rebuilt by its registered class, in eval mode."""
    ck = read_checkpoint(path, expect, hint)
    for name in BUILTIN_STAGE_MODULES:
        importlib.import_module(name)
    cls = STAGES.get(ck.stage)
    if cls is None:
        raise ConfigError(f"{path}: stage {ck.stage!r} is not registered here (known: {sorted(STAGES)}); import the "
                          "module that defines it")
    return cls.load_from_checkpoint(str(path), map_location=map_location, weights_only=False).eval()


class StageModule(L.LightningModule):
    """What every stage shares: the checkpoint block and gradient clipping. A stage subclasses it,
    registers itself (:func:`register_stage`), owns one :class:`~mofusion.nn.backbone.Backbone` as
    ``self.backbone``, and adds its loss and hooks. ``parent`` is the hand-off it started from."""

    stage_name: str = ""
    parent: dict | None = None

    def data_description(self) -> dict:
        """``num_joints``, ``skeleton`` (dict) and ``fps`` of the data this stage trains on."""
        raise NotImplementedError

    # the backbone's parts, by their usual names
    @property
    def denoiser(self):
        return self.backbone.denoiser

    @property
    def schedule(self):
        return self.backbone.schedule

    @property
    def ema(self):
        return self.backbone.ema

    @property
    def norm_mean(self) -> torch.Tensor:
        return self.backbone.norm_mean

    @property
    def norm_std(self) -> torch.Tensor:
        return self.backbone.norm_std

    def eval_denoiser(self):
        """The weights to validate and sample with: the backbone's EMA where kept."""
        return self.backbone.eval_denoiser()

    def extra_metadata(self) -> dict:
        """Stage-specific entries of the checkpoint block (a text encoder's identity, say)."""
        return {}

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        d = self.data_description()
        checkpoint["mofusion"] = stage_metadata(
            self.stage_name, num_joints=d["num_joints"], skeleton=d["skeleton"], fps=d["fps"],
            norm_mean=self.backbone.norm_mean, norm_std=self.backbone.norm_std,
            run_config=self.hparams.get("run_config"), parent=self.parent)
        checkpoint["mofusion"].update(self.extra_metadata())

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        meta = checkpoint.get("mofusion") or {}
        if meta.get("format", 1) != CHECKPOINT_FORMAT or meta.get("codec_version") != CODEC_VERSION:
            raise ConfigError(f"a {meta.get('stage', 'MoFusion')} checkpoint of format {meta.get('format', 1)} "
                              f"(codec {meta.get('codec_version')}); this MoFusion reads format {CHECKPOINT_FORMAT} "
                              f"(codec {CODEC_VERSION}): retrain it, or use the release that wrote it")
        self.parent = meta.get("parent")  # a resumed run keeps its lineage

    def configure_gradient_clipping(self, optimizer, gradient_clip_val=None, gradient_clip_algorithm=None):
        clip_gradients(self, optimizer, gradient_clip_val, gradient_clip_algorithm)


def load_music_expert(ckpt, module):
    """A music-trained checkpoint (a path, or a loaded stage module) as a coarse expert of ``module``: a
    one-line :class:`ConfigError` naming it when it has no music encoder or does not match
    (:func:`check_coarse_expert`)."""
    expert = ckpt if not isinstance(ckpt, (str, Path)) else load_stage(
        ckpt, expect=("pretrain", "finetune_music2dance"), hint="a music expert is a music-trained checkpoint")
    if "music" not in expert.encoders:
        raise ConfigError(f"{ckpt}: trained without music (music.enabled=false), so it cannot read the music")
    try:
        check_coarse_expert(module, expert)
    except ConfigError as e:
        raise ConfigError(f"{ckpt}: {e}") from None
    return expert
