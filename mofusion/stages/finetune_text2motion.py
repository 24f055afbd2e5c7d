"""Text-to-motion fine-tuning (stage 3 of the text task): the pretrained backbone, cross-attending to
a frozen text encoder's token states, fine-tuned with an L1 loss on x0 and a tunable weight on the root
features (MoFusion's text loss).

Built from the shared pieces alone: the :class:`~mofusion.nn.backbone.Backbone`, the encoder of
:mod:`mofusion.nn.encoders`, the checkpoint contract and the one optimizer factory. The data is on the
canonical skeleton (``adapter.kind=none``); the skeleton adapter for native skeletons is left to the rest
of the text issue.
"""

from __future__ import annotations

import torch

from mofusion.configs import AdapterConfig, OptimConfig, Text2MotionConfig, TextConfig
from mofusion.data.batch import MotionBatch
from mofusion.errors import ConfigError
from mofusion.motion.features import FeatureSpec
from mofusion.nn.backbone import Backbone
from mofusion.nn.encoders import TextEncoder
from mofusion.stages.checkpoint import StageModule, register_stage
from mofusion.skeleton.skeleton import Skeleton
from mofusion.stages.common import (CanonicalSampling, adamw_warmup_cosine, condition_tokens, diffusion_inputs,
                                    step_generator)


@register_stage("finetune_text2motion")
class Text2MotionFinetuneModule(StageModule, CanonicalSampling):
    """``backbone``: the pretraining hyperparameters (model, diffusion, optim, data_meta); ``text``: the
    encoder (:class:`TextConfig`); ``task``: :class:`Text2MotionConfig`; ``native_meta``: the data's meta."""

    def __init__(self, backbone: dict, text: dict, task: dict, adapter: dict, native_meta: dict, optim: dict,
                 seed: int = 0, total_steps: int = 1000, run_config: dict | None = None):
        super().__init__()
        self.save_hyperparameters()
        if AdapterConfig(**adapter).kind != "none":
            raise ConfigError("finetune_text2motion trains on the canonical skeleton for now: adapter=none with "
                              "data.skeleton=canonical (the native-skeleton adapter comes with the text issue)")
        self.task = Text2MotionConfig(**task)
        self.optim_cfg = OptimConfig(**optim)
        self.native_meta = self.meta = dict(native_meta)
        D = int(backbone["data_meta"]["feature_dim"])
        if int(native_meta["feature_dim"]) != D:
            raise ConfigError(f"the data has D={native_meta['feature_dim']}, the backbone D={D}: use data.skeleton=canonical")
        tcfg = TextConfig(**{**text, "enabled": True})
        self.encoders = torch.nn.ModuleDict({"text": TextEncoder(tcfg.path, tcfg.max_length)})
        self.backbone = Backbone.from_hparams(backbone["model"], backbone["diffusion"], D, self.optim_cfg.ema_decay)
        if self.backbone.model_cfg.cond_dim != self.encoder.dim:
            raise ConfigError(f"the backbone's cross-attention reads {self.backbone.model_cfg.cond_dim}-d tokens, the "
                              f"text encoder {self.encoder.identity['path']} gives {self.encoder.dim}: pretrain with "
                              "text.path of this encoder")
        spec = FeatureSpec(int(native_meta["num_joints"]))
        w = torch.ones(D)
        w[spec.root_position] = self.task.root_weight
        w[spec.root_velocity] = self.task.root_weight
        self.register_buffer("feature_weight", w / w.mean())  # the weighted L1 keeps the plain one's scale
        self.seed = int(seed)

    @property
    def encoder(self) -> TextEncoder:
        return self.encoders["text"]

    @property
    def skeleton(self) -> Skeleton:
        return Skeleton.from_dict(self.native_meta["skeleton"])

    def data_description(self) -> dict:
        m = self.native_meta
        return {"num_joints": int(m["num_joints"]), "skeleton": m["skeleton"], "fps": m["fps"]}

    def extra_metadata(self) -> dict:
        return {"text_encoder": self.encoder.identity}

    def _loss(self, batch: MotionBatch, g: torch.Generator, keep: torch.Tensor, denoiser) -> torch.Tensor:
        x0 = batch.features
        t, _, x_t = diffusion_inputs(self.backbone.schedule, x0, g)
        pred = denoiser(x_t, t, batch.mask, condition_tokens(self.encoders, batch.conditions, keep))
        err = (pred - x0).abs() * self.feature_weight
        m = batch.mask[..., None].to(err.dtype)
        return (err * m).sum() / (m.sum() * err.shape[-1]).clamp_min(1.0)

    def training_step(self, batch: MotionBatch, batch_idx: int):
        g = step_generator(self.seed, self.global_step, int(self.global_rank), batch.features.device)
        keep = torch.rand(batch.batch_size, generator=g, device=batch.features.device) >= self.task.cond_drop
        loss = self._loss(batch, g, keep, self.backbone.denoiser)
        self.log("train/loss", loss, prog_bar=True, batch_size=batch.batch_size)
        self.log("train/cond_kept", keep.float().mean(), batch_size=batch.batch_size)
        return loss

    def on_train_batch_end(self, outputs, batch, batch_idx):
        self.backbone.update_ema()

    def validation_step(self, batch: MotionBatch, batch_idx: int):
        g = step_generator(self.seed, batch_idx, 0, batch.features.device, salt=1)
        keep = torch.ones(batch.batch_size, dtype=torch.bool, device=batch.features.device)
        loss = self._loss(batch, g, keep, self.backbone.eval_denoiser())
        self.log("val/loss", loss, prog_bar=True, batch_size=batch.batch_size, sync_dist=True)

    def configure_optimizers(self):
        return adamw_warmup_cosine(self.backbone.denoiser, self.optim_cfg, int(self.hparams.total_steps),
                                   self.device.type, self._trainer)
