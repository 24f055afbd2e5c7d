"""``mofusion finetune experiment=finetune_text2motion init_from=CKPT``: text-to-motion fine-tuning, run by
the generic :func:`mofusion.run.trainer.train_stage`.

``init_from`` is a text-trained pretraining checkpoint or, for a native skeleton (``data.skeleton=native
adapter=skeleton``), the adapter warm-up started from one (``mofusion adapt``: the paper's stage 2); a
pretraining checkpoint with an adapter starts the adapter fresh.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from mofusion.run.config import ConfigError, ExperimentConfig, to_dict
from mofusion.run.pretrain import load_weights
from mofusion.run.trainer import train_stage
from mofusion.stages.checkpoint import load_stage, parent_of, read_checkpoint
from mofusion.stages.common import canonical_frames
from mofusion.stages.finetune_text2motion import Text2MotionFinetuneModule
from mofusion.stages.pretrain import data_meta

SOURCES = ("pretrain", "adapter_warmup")
HINT = "text fine-tuning starts from a text-trained pretraining (mofusion pretrain text.enabled=true) or its adapter warm-up"


def _backbone_and_text(src, cfg: ExperimentConfig, path: str, encoder_identity: dict | None) -> tuple[dict, dict]:
    """The backbone's hyperparameters and the text encoder's options from the source stage."""
    if src.stage_name == "pretrain":
        hp = src.hparams
        backbone = {k: hp[k] for k in ("model", "diffusion", "optim", "data_meta")}
        text = hp.get("text") or asdict(cfg.text)
    else:  # adapter warm-up: the pretraining's hyperparameters, and its text options where it carried them
        backbone = dict(src.hparams["backbone"])
        text = src.hparams.get("text") or asdict(cfg.text)
    if not (text or {}).get("enabled") or encoder_identity is None:
        raise ConfigError(f"init_from={path}: the backbone was pretrained without text (text.enabled=false); "
                          "pretrain with text.enabled=true first")
    return backbone, text


def run_finetune_text2motion(cfg: ExperimentConfig) -> Path:
    """Fine-tune for text-to-motion; the text encoder is the one the backbone was pretrained with."""
    if not cfg.run.init_from:
        raise ConfigError("text-to-motion fine-tuning starts from a pretraining checkpoint: init_from=PATH")
    ck = read_checkpoint(cfg.run.init_from, expect=SOURCES, hint=HINT)  # the one-line error before any work
    identity = ck.meta.get("text_encoder")
    if ck.stage == "adapter_warmup" and cfg.adapter.kind == "none":
        raise ConfigError(f"init_from={cfg.run.init_from} is an adapter warm-up, but adapter.kind=none: start from "
                          "the pretraining checkpoint on the canonical skeleton, or give adapter=skeleton")

    def make(cfg: ExperimentConfig, dm) -> Text2MotionFinetuneModule:
        path = cfg.run.init_from
        src = load_stage(path, expect=SOURCES)
        backbone, text = _backbone_and_text(src, cfg, path, identity)
        module = Text2MotionFinetuneModule(
            backbone=backbone, text=text, task=asdict(cfg.text2motion), adapter=asdict(cfg.adapter),
            native_meta=data_meta(dm), optim=asdict(cfg.optim), seed=cfg.run.seed,
            total_steps=cfg.optim.total_steps or cfg.trainer.max_steps, run_config=to_dict(cfg))
        now = module.encoder.identity
        if identity["weights_sha256"] != now["weights_sha256"] or identity["hidden_size"] != now["hidden_size"]:
            raise ConfigError(f"init_from={path} was trained with text encoder {identity['path']} (weights "
                              f"{identity['weights_sha256'][:12]}), but {now['path']} holds {now['weights_sha256'][:12]}")
        # the denoiser starts from the source's EMA weights where it kept them; the averages restart there
        load_weights(module.backbone.denoiser, src.backbone.eval_denoiser().state_dict(), path, "the denoiser")
        module.backbone.set_normalizer(src.backbone.normalizer)
        src_adapter = getattr(src, "adapter", None)
        if module.adapter is None:
            dm.load_state_dict({"normalizer": src.backbone.normalizer.state_dict()})  # canonical, as pretrained
            module.set_native_normalizer(src.backbone.normalizer)
        elif src_adapter is not None:  # from the warm-up: its adapter, and the canonical statistics it learned with
            load_weights(module.adapter, src_adapter.state_dict(), path, "the adapter (another kind or skeleton?)")
            module.set_native_normalizer(dm.normalizer, keep_canonical=True)
        else:  # from a pretraining: a fresh adapter
            module.set_native_normalizer(dm.normalizer, canonical_frames(dm, cfg.adapter))
        module.reset_ema()
        module.parent = parent_of(path)
        return module

    return train_stage(cfg, make)
