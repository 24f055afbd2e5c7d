"""``mofusion finetune experiment=finetune_text2motion init_from=PRETRAIN_CKPT``: text-to-motion fine-tuning,
run by the generic :func:`mofusion.run.trainer.train_stage`."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from mofusion.run.config import ConfigError, ExperimentConfig, to_dict
from mofusion.run.pretrain import load_weights
from mofusion.run.trainer import train_stage
from mofusion.stages.checkpoint import load_stage, parent_of, read_checkpoint
from mofusion.stages.finetune_text2motion import Text2MotionFinetuneModule
from mofusion.stages.pretrain import data_meta
from mofusion.nn.ema import EMA


def run_finetune_text2motion(cfg: ExperimentConfig) -> Path:
    """Fine-tune a pretraining checkpoint for text-to-motion; the text encoder is the one the backbone was
    pretrained with (its ``text`` hyperparameters), else ``text.*``."""
    if not cfg.run.init_from:
        raise ConfigError("text-to-motion fine-tuning starts from a pretraining checkpoint: init_from=PATH")
    read_checkpoint(cfg.run.init_from, expect="pretrain")  # the one-line error before any folder or data work

    def make(cfg: ExperimentConfig, dm) -> Text2MotionFinetuneModule:
        src = load_stage(cfg.run.init_from, expect="pretrain")
        text = src.hparams.get("text") or asdict(cfg.text)
        module = Text2MotionFinetuneModule(
            backbone={k: src.hparams[k] for k in ("model", "diffusion", "optim", "data_meta")}, text=text,
            task=asdict(cfg.text2motion), adapter=asdict(cfg.adapter), native_meta=data_meta(dm),
            optim=asdict(cfg.optim), seed=cfg.run.seed, total_steps=cfg.optim.total_steps or cfg.trainer.max_steps,
            run_config=to_dict(cfg))
        # the denoiser starts from the pretraining's EMA weights where it kept them; the average restarts there
        load_weights(module.backbone.denoiser, src.backbone.eval_denoiser().state_dict(), cfg.run.init_from, "the denoiser")
        module.backbone.set_normalizer(src.backbone.normalizer)
        if module.optim_cfg.ema_decay:
            module.backbone.ema = EMA(module.backbone.denoiser, module.optim_cfg.ema_decay)
        module.parent = parent_of(cfg.run.init_from)
        dm.load_state_dict({"normalizer": src.backbone.normalizer.state_dict()})  # data normalised as it was trained
        return module

    return train_stage(cfg, make)
