"""Adapter warm-up (stage 2): the pretrained backbone frozen, the skeleton adapter alone trained.

Diffusion runs in canonical space: the adapter maps the clean native x0 in
(``encode``), the frozen denoiser predicts the canonical x0 from its noised version,
and the adapter maps the prediction back (``decode``); the loss is the x0 L2 in the
native normalised feature space. Conditions are ignored (unconditional loss). Draws
are seeded from (seed, step, rank) as in pretraining.
"""

from __future__ import annotations

import torch

from mofusion.data.batch import MotionBatch
from mofusion.motion.features import Normalizer
from mofusion.configs import AdapterConfig, OptimConfig
from mofusion.nn.adapter import SkeletonAdapter, build_adapter
from mofusion.nn.backbone import Backbone
from mofusion.stages.checkpoint import StageModule, register_stage
from mofusion.skeleton.skeleton import Skeleton
from mofusion.stages.common import (
    adamw_warmup_cosine,
    diffusion_inputs,
    masked_mse,
    set_adapter_stats,
    step_generator,
)


@register_stage("adapter_warmup")
class AdapterWarmupModule(StageModule):
    """``backbone``: the pretraining module's hyperparameters (model, diffusion, optim, data_meta);
    ``adapter``: kind, offset_init, mapping_init; ``native_meta``: the native data's meta
    (:func:`mofusion.stages.pretrain.data_meta`). ``text`` and ``text_encoder``: the pretraining's text
    options and its encoder's identity, carried through (the warm-up itself is unconditional) so a text
    fine-tuning started here reads the same encoder."""

    def __init__(self, backbone: dict, adapter: dict, native_meta: dict, optim: dict, seed: int = 0,
                 total_steps: int = 300, run_config: dict | None = None, text: dict | None = None,
                 text_encoder: dict | None = None):
        super().__init__()
        self.save_hyperparameters()
        D = int(backbone["data_meta"]["feature_dim"])
        ema = OptimConfig(**backbone["optim"]).ema_decay
        # the pretraining's backbone (its EMA where it kept one), frozen
        self.backbone = Backbone.from_hparams(backbone["model"], backbone["diffusion"], D, ema).freeze()
        self.native_meta = dict(native_meta)
        self.native_skeleton = Skeleton.from_dict(native_meta["skeleton"])
        self.adapter_cfg = AdapterConfig(**adapter)
        self.adapter = build_adapter(self.adapter_cfg, self.native_skeleton)
        self.optim_cfg = OptimConfig(**optim)
        self.seed = int(seed)

    def extra_metadata(self) -> dict:
        te = self.hparams.get("text_encoder")
        return {"text_encoder": dict(te)} if te else {}

    def data_description(self) -> dict:
        return {"num_joints": self.native_skeleton.num_joints, "skeleton": self.native_meta["skeleton"],
                "fps": self.native_meta["fps"]}

    def set_normalizers(self, native: Normalizer, frames: torch.Tensor | None = None) -> None:
        """Native statistics from the data. The canonical ones (``adapter.canonical_stats``) are the
        backbone's, or fitted to ``frames`` (native normalised training frames (F, D)) mapped in."""
        if isinstance(self.adapter, SkeletonAdapter):
            set_adapter_stats(self.adapter, native, self.backbone.norm_mean, self.backbone.norm_std,
                              self.adapter_cfg.canonical_stats, frames)

    def trainable(self) -> dict[str, torch.nn.Parameter]:
        return {f"adapter.{k}": v for k, v in self.adapter.adapter_params().items()}

    def on_fit_start(self):
        train = {n for n, p in self.named_parameters() if p.requires_grad}
        bad = sorted(train - set(self.trainable()))
        if bad:
            raise RuntimeError(f"adapter warm-up: non-adapter parameters require gradients: {bad[:5]}")
        n = sum(p.numel() for p in self.trainable().values())
        self.print(f"adapter warm-up: {n} trainable adapter parameters, backbone frozen")
        for lg in self.loggers:
            lg.log_hyperparams({"adapter_trainable_params": n})

    def on_train_epoch_start(self):
        self.backbone.eval()  # frozen: no dropout, EMA kept as loaded

    def _loss(self, batch: MotionBatch, g) -> torch.Tensor:
        x0n = batch.features
        xc = self.adapter.encode(x0n)
        t, _, x_t = diffusion_inputs(self.backbone.schedule, xc, g)
        # the frozen backbone is the pretraining's EMA weights where it kept them
        pred = self.adapter.decode(self.backbone.eval_denoiser()(x_t, t, batch.mask, None))
        return masked_mse(pred, x0n, batch.mask)

    def training_step(self, batch: MotionBatch, batch_idx: int):
        g = step_generator(self.seed, self.global_step, int(self.global_rank), batch.features.device)
        loss = self._loss(batch, g).mean()
        self.log("train/loss", loss, prog_bar=True, batch_size=batch.batch_size)
        return loss

    def validation_step(self, batch: MotionBatch, batch_idx: int):
        g = step_generator(self.seed, batch_idx, 0, batch.features.device, salt=1)
        self.log("val/loss", self._loss(batch, g).mean(), prog_bar=True, batch_size=batch.batch_size, sync_dist=True)

    def configure_optimizers(self):
        return adamw_warmup_cosine(self.adapter, self.optim_cfg, int(self.hparams.total_steps), self.device.type,
                                   self._trainer)
