"""The shared body of the condition-to-motion fine-tunings (text-to-motion, music-to-dance): the pretrained
backbone, cross-attending to one condition's encoder, fine-tuned with an L1 loss on x0 and a tunable
weight on the root features (MoFusion's fine-tuning loss), the condition dropped with ``task.cond_drop``
so classifier-free guidance keeps an unconditional model.

A stage subclass builds its encoder and calls :meth:`ConditionalFinetuneModule.build`; nothing else
differs. Built from the shared pieces alone: the :class:`~mofusion.nn.backbone.Backbone`, an encoder of
:mod:`mofusion.nn.encoders`, the checkpoint contract and the one optimizer factory.

* ``adapter.kind=none``: the data is on the canonical skeleton, normalised with the backbone's statistics.
* ``adapter.kind=skeleton|mlp`` (a native skeleton, e.g. Bandai-Namco's or KIT's MMM): the data keeps its
  own skeleton and statistics; the adapter maps the clean native x0 in (``encode``), diffusion runs in
  canonical space, and the prediction is mapped back (``decode``) for the loss, in the native normalised
  feature space, as in the adapter warm-up and in-betweening fine-tuning. The adapter and the denoiser
  train together, each with its EMA; it starts from an adapter warm-up checkpoint (the paper's stage 2)
  or fresh from a pretraining one.
"""

from __future__ import annotations

import torch

from mofusion.configs import AdapterConfig, OptimConfig, Text2MotionConfig
from mofusion.data.batch import MotionBatch
from mofusion.errors import ConfigError
from mofusion.motion.features import FeatureSpec, Normalizer
from mofusion.nn import ConditionEncoder
from mofusion.nn.adapter import build_adapter
from mofusion.nn.backbone import Backbone
from mofusion.nn.ema import EMA
from mofusion.skeleton.skeleton import Skeleton
from mofusion.stages.checkpoint import StageModule
from mofusion.stages.common import (CanonicalSampling, adamw_warmup_cosine, condition_tokens, diffusion_inputs,
                                    set_native_normalizer, step_generator)


class ConditionalFinetuneModule(StageModule, CanonicalSampling):
    """Fine-tuning of a backbone for one condition kind (``condition_kind``, the encoder's ``kind``)."""

    condition_kind: str = ""

    def build(self, backbone: dict, encoder: ConditionEncoder, task: Text2MotionConfig, adapter: dict,
              native_meta: dict, optim: dict, seed: int) -> None:
        """``backbone``: the pretraining hyperparameters (model, diffusion, optim, data_meta); ``encoder``:
        the condition's encoder (frozen, or with a trainable part that trains with the denoiser);
        ``task``: the loss options; ``native_meta``: the data's meta."""
        self.adapter_cfg = acfg = AdapterConfig(**adapter)
        self.task = task
        self.optim_cfg = OptimConfig(**optim)
        self.native_meta = self.meta = dict(native_meta)
        D = int(backbone["data_meta"]["feature_dim"])
        self.spec = spec = FeatureSpec(int(native_meta["num_joints"]))
        if acfg.kind == "none":
            if spec.dim != D:
                raise ConfigError(f"the data has D={spec.dim}, the backbone D={D}: use data.skeleton=canonical, or "
                                  "adapter=skeleton for the data's own skeleton")
            self.adapter = None
        else:
            self.adapter = build_adapter(acfg, self.skeleton)
        self.register_buffer("native_mean", torch.zeros(spec.dim))
        self.register_buffer("native_std", torch.ones(spec.dim))
        self.encoders = torch.nn.ModuleDict({encoder.kind: encoder})
        self.backbone = Backbone.from_hparams(backbone["model"], backbone["diffusion"], D, self.optim_cfg.ema_decay)
        if self.backbone.model_cfg.cond_dim != encoder.dim:
            raise ConfigError(f"the backbone's cross-attention reads {self.backbone.model_cfg.cond_dim}-d tokens, the "
                              f"{encoder.kind} encoder gives {encoder.dim}: fine-tune the backbone it was pretrained with")
        self.adapter_ema = EMA(self.adapter, self.optim_cfg.ema_decay) if (
            self.optim_cfg.ema_decay and self.adapter is not None) else None
        w = torch.ones(spec.dim)
        w[spec.root_position] = self.task.root_weight
        w[spec.root_velocity] = self.task.root_weight
        self.register_buffer("feature_weight", w / w.mean())  # the weighted L1 keeps the plain one's scale
        self.seed = int(seed)

    # ------------------------------------------------------------------ the native side
    def set_native_normalizer(self, norm: Normalizer, frames: torch.Tensor | None = None,
                              keep_canonical: bool = False) -> None:
        """The data's statistics (:func:`mofusion.stages.common.set_native_normalizer`)."""
        set_native_normalizer(self, norm, frames, keep_canonical)

    def reset_ema(self) -> None:
        """Start the averages at the current weights (after the hand-off and the statistics)."""
        if self.optim_cfg.ema_decay:
            self.backbone.ema = EMA(self.backbone.denoiser, self.optim_cfg.ema_decay)
            if self.adapter is not None:
                self.adapter_ema = EMA(self.adapter, self.optim_cfg.ema_decay)

    def eval_adapter(self):
        return self.adapter_ema.module if self.adapter_ema is not None else self.adapter

    def features_out(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised canonical samples -> features of the data's skeleton (through the adapter's EMA)."""
        if self.adapter is None:
            return self.backbone.denormalize(x)
        n = self.eval_adapter().decode(x)
        return n * self.native_std.to(n.dtype) + self.native_mean.to(n.dtype)

    @property
    def net(self) -> torch.nn.ModuleDict:
        """What fine-tuning trains: the denoiser, the adapter, and the encoder's trainable part if any."""
        d = torch.nn.ModuleDict({"denoiser": self.backbone.denoiser})
        if self.adapter is not None:
            d["adapter"] = self.adapter
        if any(p.requires_grad for p in self.encoders.parameters()):
            d["encoders"] = self.encoders
        return d

    @property
    def encoder(self) -> ConditionEncoder:
        return self.encoders[self.condition_kind]

    @property
    def skeleton(self) -> Skeleton:
        return Skeleton.from_dict(self.native_meta["skeleton"])

    def data_description(self) -> dict:
        m = self.native_meta
        return {"num_joints": int(m["num_joints"]), "skeleton": m["skeleton"], "fps": m["fps"]}

    def _loss(self, batch: MotionBatch, g: torch.Generator, keep: torch.Tensor, denoiser,
              adapter) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The weighted L1 on x0 and the stage's :meth:`auxiliary_losses` (unweighted) of the same prediction."""
        x0 = batch.features  # normalised: canonical (no adapter) or native
        xc = x0 if adapter is None else adapter.encode(x0)
        t, _, x_t = diffusion_inputs(self.backbone.schedule, xc, g)
        pred = denoiser(x_t, t, batch.mask, condition_tokens(self.encoders, batch.conditions, keep))
        pred = pred if adapter is None else adapter.decode(pred)
        err = (pred - x0).abs() * self.feature_weight
        m = batch.mask[..., None].to(err.dtype)
        return (err * m).sum() / (m.sum() * err.shape[-1]).clamp_min(1.0), self.auxiliary_losses(batch, pred, t, keep)

    def auxiliary_losses(self, batch: MotionBatch, pred: torch.Tensor, t: torch.Tensor,
                         keep: torch.Tensor) -> dict[str, torch.Tensor]:
        """A stage's extra loss terms on the x0 prediction ``pred`` (B, N, D, normalised like ``batch.features``)
        at steps ``t`` (B,), with the condition kept where ``keep`` (B,): name -> scalar, each added to the loss
        times :meth:`auxiliary_weight` and logged as ``train/<name>`` and ``val/<name>`` (``val/loss`` stays the
        L1 alone, comparable across recipes). None here."""
        return {}

    def auxiliary_weight(self, name: str) -> float:
        raise KeyError(name)

    def denormalize_prediction(self, pred: torch.Tensor) -> torch.Tensor:
        """An x0 prediction in the loss's space (canonical normalised, or the data's with an adapter) -> the
        data's features, differentiably."""
        if self.adapter is None:
            return self.backbone.denormalize(pred)
        return pred * self.native_std.to(pred.dtype) + self.native_mean.to(pred.dtype)

    def augment(self, batch: MotionBatch, g: torch.Generator) -> MotionBatch:
        """A training batch's conditions as the loss sees them (a stage may augment them; here unchanged)."""
        return batch

    def training_step(self, batch: MotionBatch, batch_idx: int):
        g = step_generator(self.seed, self.global_step, int(self.global_rank), batch.features.device)
        keep = torch.rand(batch.batch_size, generator=g, device=batch.features.device) >= self.task.cond_drop
        batch = self.augment(batch, g)
        loss, aux = self._loss(batch, g, keep, self.backbone.denoiser, self.adapter)
        for name, value in aux.items():
            self.log(f"train/{name}", value, batch_size=batch.batch_size)
            loss = loss + self.auxiliary_weight(name) * value
        self.log("train/loss", loss, prog_bar=True, batch_size=batch.batch_size)
        self.log("train/cond_kept", keep.float().mean(), batch_size=batch.batch_size)
        return loss

    def on_train_batch_end(self, outputs, batch, batch_idx):
        self.backbone.update_ema()
        if self.adapter_ema is not None:
            self.adapter_ema.update(self.adapter)

    def validation_step(self, batch: MotionBatch, batch_idx: int):
        g = step_generator(self.seed, batch_idx, 0, batch.features.device, salt=1)
        keep = torch.ones(batch.batch_size, dtype=torch.bool, device=batch.features.device)
        loss, aux = self._loss(batch, g, keep, self.backbone.eval_denoiser(), self.eval_adapter())
        self.log("val/loss", loss, prog_bar=True, batch_size=batch.batch_size, sync_dist=True)
        for name, value in aux.items():
            self.log(f"val/{name}", value, batch_size=batch.batch_size, sync_dist=True)

    def configure_optimizers(self):
        return adamw_warmup_cosine(self.net, self.optim_cfg, int(self.hparams.total_steps),
                                   self.device.type, self._trainer)
