"""Adapter warm-up (stage 2): the pretrained backbone frozen, the skeleton adapter alone trained.

Diffusion runs in canonical space: the adapter maps the clean native x0 in
(``encode``), the frozen denoiser predicts the canonical x0 from its noised version,
and the adapter maps the prediction back (``decode``); the loss is the x0 L2 in the
native normalised feature space. Conditions are ignored (unconditional loss). Draws
are seeded from (seed, step, rank) as in pretraining.
"""

from __future__ import annotations

import lightning as L
import torch

from mofusion.data.batch import MotionBatch
from mofusion.motion.features import Normalizer
from mofusion.nn.adapter import MLPAdapter, SkeletonAdapter
from mofusion.skeleton.canonical import canonical_skeleton
from mofusion.skeleton.skeleton import Skeleton
from mofusion.stages.common import (
    OptimConfig,
    adamw_warmup_cosine,
    clip_gradients,
    diffusion_inputs,
    masked_mse,
    step_generator,
)
from mofusion.stages.pretrain import PretrainModule


def build_adapter(kind: str, source: Skeleton, offset_init: str = "identity", mapping_init: str = "identity", plan=None):
    if kind == "skeleton":
        return SkeletonAdapter(source, canonical_skeleton(), offset_init=offset_init, mapping_init=mapping_init,
                               plan=plan)
    if kind == "mlp":
        return MLPAdapter(source, canonical_skeleton())
    raise ValueError(f"adapter.kind must be 'skeleton' or 'mlp', got {kind!r}")


def canonical_frames(dm, adapter_cfg) -> torch.Tensor | None:
    """The native training frames a skeleton adapter fits its canonical statistics to
    (``adapter.canonical_stats=data``), else None: other adapters never read them."""
    if adapter_cfg.kind == "skeleton" and adapter_cfg.canonical_stats == "data":
        return dm.train_frames()
    return None


def set_adapter_stats(adapter: SkeletonAdapter, native: Normalizer, backbone_mean: torch.Tensor,
                      backbone_std: torch.Tensor, canonical_stats: str, frames: torch.Tensor | None) -> None:
    """The skeleton adapter's normalisers: native ones from ``native``; canonical ones the backbone's
    (``canonical_stats="backbone"``) or fitted to ``frames`` mapped in (``"data"``)."""
    adapter.src_mean.copy_(native.mean)
    adapter.src_std.copy_(native.std)
    if canonical_stats == "backbone":
        adapter.tgt_mean.copy_(backbone_mean)
        adapter.tgt_std.copy_(backbone_std)
    elif canonical_stats == "data":
        if frames is None:
            raise ValueError("adapter.canonical_stats=data needs the native training frames")
        adapter.fit_target_stats(frames)
    else:
        raise ValueError(f"adapter.canonical_stats must be 'data' or 'backbone', got {canonical_stats!r}")


class AdapterWarmupModule(L.LightningModule):
    """``backbone``: the pretraining module's hyperparameters (model, diffusion, optim, data_meta);
    ``adapter``: kind, offset_init, mapping_init; ``native_meta``: the native data's meta
    (:func:`mofusion.stages.pretrain.data_meta`)."""

    def __init__(self, backbone: dict, adapter: dict, native_meta: dict, optim: dict, seed: int = 0,
                 total_steps: int = 300):
        super().__init__()
        self.save_hyperparameters()
        self.backbone = PretrainModule(**{k: backbone[k] for k in ("model", "diffusion", "optim", "data_meta")})
        self.backbone.requires_grad_(False)
        self.native_meta = dict(native_meta)
        self.native_skeleton = Skeleton.from_dict(native_meta["skeleton"])
        plan = None
        if adapter.get("kind", "skeleton") == "skeleton" and (
                adapter.get("offset_init") == "retarget" or adapter.get("mapping_init") == "alias"):
            plan = self._plan()
        self.adapter = build_adapter(adapter.get("kind", "skeleton"), self.native_skeleton,
                                     adapter.get("offset_init", "identity"), adapter.get("mapping_init", "identity"), plan)
        self.optim_cfg = OptimConfig(**optim)
        self.seed = int(seed)

    def _plan(self):
        from mofusion.skeleton.retarget import RetargetPlan

        return RetargetPlan.fit(self.native_skeleton)

    def set_normalizers(self, native: Normalizer, frames: torch.Tensor | None = None) -> None:
        """Native statistics from the data. The canonical ones (``adapter.canonical_stats``) are the
        backbone's, or fitted to ``frames`` (native normalised training frames (F, D)) mapped in."""
        if isinstance(self.adapter, SkeletonAdapter):
            set_adapter_stats(self.adapter, native, self.backbone.norm_mean, self.backbone.norm_std,
                              self.hparams.adapter.get("canonical_stats", "backbone"), frames)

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

    def configure_gradient_clipping(self, optimizer, gradient_clip_val=None, gradient_clip_algorithm=None):
        clip_gradients(self, optimizer, gradient_clip_val, gradient_clip_algorithm)

    def configure_optimizers(self):
        return adamw_warmup_cosine(self.adapter, self.optim_cfg, int(self.hparams.total_steps), self.device.type)
