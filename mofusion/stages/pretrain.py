"""Pretraining: the x0-predicting DDPM on the mixed corpus (condition dropped with p = 0.5).

Loss (x0 parameterisation): ``|| f(x_t, t, c) - x0 ||^2`` over real frames, with
``x_t = sqrt(ab_t) x0 + sqrt(1 - ab_t) eps`` and t uniform in 1..T. With ``diffusion.clean_spans``
above 0, random spans of some samples stay clean at step 0 (:func:`clean_span_mask`). Every draw
(steps, noise, condition dropout) comes from a generator seeded by
(seed, step, rank), so a resumed run continues exactly.

The module is built from plain dicts (``model``, ``diffusion``, ``optim``,
``data_meta``), so ``save_hyperparameters`` and ``load_from_checkpoint`` need
nothing else; the normaliser statistics are buffers, hence in the state dict,
and a checkpoint is usable alone.
"""

from __future__ import annotations

import time
from dataclasses import asdict

import torch

from mofusion.data.batch import Conditions, MotionBatch
from mofusion.motion.features import CODEC_VERSION, FeatureSpec, Normalizer
from mofusion.nn import ConditionEncoder, ConditionTokens
from mofusion.skeleton.skeleton import Skeleton
from mofusion.configs import MusicConfig, OptimConfig, TextConfig
from mofusion.errors import ConfigError
from mofusion.nn.encoders import MusicEncoder, TextEncoder
from mofusion.nn.backbone import Backbone
from mofusion.stages.checkpoint import StageModule, register_stage
from mofusion.stages.common import (CanonicalSampling, adamw_warmup_cosine, clean_span_mask, condition_tokens,
                                    diffusion_inputs, masked_mse, per_source, step_generator)
from mofusion.tasks.inbetween import blank_unknowable


def data_meta(datamodule) -> dict:
    """What a checkpoint needs to know about its data: feature width, skeleton, fps, codec version."""
    skel: Skeleton = datamodule.skeleton
    return {
        "feature_dim": FeatureSpec(skel.num_joints).dim, "num_joints": skel.num_joints,
        "skeleton": skel.to_dict(), "skeleton_id": datamodule.skeleton_id, "fps": float(datamodule.cfg.fps),
        "codec_version": CODEC_VERSION, "sources": sorted(datamodule.cfg.sources),
    }


@register_stage("pretrain")
class PretrainModule(StageModule, CanonicalSampling):
    """Stage 1. ``model``: :class:`DenoiserConfig` fields; ``diffusion``: :class:`DiffusionConfig`;
    ``optim``: :class:`OptimConfig`; ``data_meta``: :func:`data_meta`; ``total_steps`` sets the LR anneal."""

    def __init__(self, model: dict, diffusion: dict, optim: dict, data_meta: dict, seed: int = 0,
                 total_steps: int = 1000, run_config: dict | None = None, text: dict | None = None,
                 music: dict | None = None):
        super().__init__()
        self.save_hyperparameters()
        self.optim_cfg = OptimConfig(**optim)
        self.text_cfg = TextConfig(**(text or {}))
        self.music_cfg = MusicConfig(**(music or {}))
        self.meta = dict(data_meta)
        encoder = TextEncoder(self.text_cfg.path, self.text_cfg.max_length) if self.text_cfg.enabled else None
        if encoder is not None:  # the cross-attention's width is the encoder's, never typed in
            model = {**model, "cond_dim": encoder.dim}
            self.hparams["model"] = model  # so the stages built from these hyperparameters agree
        self.backbone = Backbone.from_hparams(model, diffusion, int(self.meta["feature_dim"]), self.optim_cfg.ema_decay)
        self.diffusion_cfg = self.backbone.diffusion_cfg
        self.model_cfg = self.backbone.model_cfg
        self.seed = int(seed)
        #: condition encoders by kind ("text", "music"): frozen
        self.encoders = torch.nn.ModuleDict()
        if encoder is not None:
            self.add_encoder(encoder)
        if self.music_cfg.enabled:  # its width is the cross-attention's: the text encoder's, or model.cond_dim
            self.add_encoder(MusicEncoder(self.model_cfg.cond_dim))
        self._t_last = None

    # ------------------------------------------------------------------ data statistics
    def set_normalizer(self, norm: Normalizer) -> None:
        self.backbone.set_normalizer(norm)

    @property
    def normalizer(self) -> Normalizer:
        return self.backbone.normalizer

    @property
    def skeleton(self) -> Skeleton:
        return Skeleton.from_dict(self.meta["skeleton"])

    def data_description(self) -> dict:
        return {"num_joints": int(self.meta["num_joints"]), "skeleton": self.meta["skeleton"], "fps": self.meta["fps"]}

    def extra_metadata(self) -> dict:
        return {"text_encoder": self.encoders["text"].identity} if "text" in self.encoders else {}

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        super().on_load_checkpoint(checkpoint)
        saved = (checkpoint.get("mofusion") or {}).get("text_encoder")
        if "text" in self.encoders and saved is not None:
            now = self.encoders["text"].identity
            if saved["weights_sha256"] != now["weights_sha256"] or saved["hidden_size"] != now["hidden_size"]:
                raise ConfigError(f"the checkpoint was trained with text encoder {saved['name']} ({saved['path']}, "
                                  f"weights {saved['weights_sha256'][:12]}), but {now['path']} holds weights "
                                  f"{now['weights_sha256'][:12]}: give text.path of the encoder it was trained with")

    # ------------------------------------------------------------------ conditions
    def add_encoder(self, encoder: ConditionEncoder) -> None:
        """Attach an encoder for one condition kind; its width must be ``model.cond_dim``. A frozen
        encoder (text) stays frozen; the music encoder's projection trains with the denoiser."""
        if encoder.dim != self.model_cfg.cond_dim:
            raise ValueError(f"{encoder.kind} encoder gives {encoder.dim}-d tokens; model.cond_dim is "
                             f"{self.model_cfg.cond_dim}")
        if not isinstance(encoder, MusicEncoder):
            encoder.requires_grad_(False).eval()
        self.encoders[encoder.kind] = encoder

    @property
    def trained(self) -> torch.nn.Module:
        """What the optimiser steps: the denoiser, and the encoders' trainable parts where there are any."""
        if not any(p.requires_grad for p in self.encoders.parameters()):
            return self.denoiser
        return torch.nn.ModuleDict({"denoiser": self.denoiser, "encoders": self.encoders})

    def encode_conditions(self, cond: Conditions, keep) -> ConditionTokens | None:
        """Condition tokens for the kept samples that have a condition an encoder reads (:func:`condition_tokens`)."""
        return condition_tokens(self.encoders, cond, keep)

    def _rank(self) -> int:
        return int(self.global_rank) if self._trainer is not None else 0

    # ------------------------------------------------------------------ steps
    def training_step(self, batch: MotionBatch, batch_idx: int):
        x0 = batch.features
        g = step_generator(self.seed, self.global_step, self._rank(), x0.device)
        t, noise, x_t = diffusion_inputs(self.schedule, x0, g)
        keep = torch.rand(x0.shape[0], generator=g, device=x0.device) >= self.diffusion_cfg.cond_drop
        keeps = {kind: keep for kind in self.encoders}
        if "music" in self.encoders and len(self.encoders) > 1:  # each condition dropped on its own
            keeps["music"] = torch.rand(x0.shape[0], generator=g, device=x0.device) >= self.diffusion_cfg.cond_drop
        if self.diffusion_cfg.clean_spans > 0:
            t, x_t = self._clean_spans(x0, t, x_t, batch.mask, g)
        pred = self.denoiser(x_t, t, batch.mask, self.encode_conditions(batch.conditions, keeps))
        for kind, k in keeps.items():
            self.log("train/cond_kept" if kind == "text" or len(keeps) == 1 else f"train/cond_kept_{kind}",
                     k.float().mean(), batch_size=x0.shape[0])
        per = masked_mse(pred, x0, batch.mask)
        loss = per.mean()
        B = x0.shape[0]
        self.log("train/loss", loss, prog_bar=True, batch_size=B)
        for name, v in per_source(per.detach(), batch.source).items():
            self.log(f"train/loss_{name}", v, batch_size=B)
        self._tokens = int(batch.mask.sum())
        return loss

    def _clean_spans(self, x0, t, x_t, mask, g):
        """Per-token steps (B, N) and inputs with :func:`clean_span_mask`'s frames clean at step 0. As at
        zero-shot in-painting, a clean frame whose next frame is noised loses its root velocity (a forward
        difference into the unknown: :func:`blank_unknowable`)."""
        known = clean_span_mask(mask, self.diffusion_cfg.clean_spans, g)
        given = blank_unknowable(x0, known, FeatureSpec(int(self.meta["num_joints"])))
        self.log("train/clean_frames", (known.sum() / mask.sum().clamp_min(1)).float(), batch_size=x0.shape[0])
        return torch.where(known, torch.zeros_like(t)[:, None], t[:, None]), torch.where(known[..., None], given, x_t)

    def on_train_batch_start(self, batch, batch_idx):
        # dropout (if configured) draws from the global RNG: seed it per step too, so resume stays exact
        torch.manual_seed(int(step_generator(self.seed, self.global_step, self._rank(), salt=2).initial_seed()))

    def on_train_batch_end(self, outputs, batch, batch_idx):
        self.backbone.update_ema()
        now = time.perf_counter()
        if self._t_last is not None:
            self.log("train/tokens_per_s", self._tokens / max(now - self._t_last, 1e-9), prog_bar=False)
        self._t_last = now

    def on_before_optimizer_step(self, optimizer):
        sq = [p.grad.detach().float().pow(2).sum() for p in self.parameters() if p.grad is not None]
        if not sq:
            return
        total = torch.stack(sq).sum()
        strategy = self._trainer.strategy if self._trainer is not None else None
        if strategy is not None and type(strategy).__name__.startswith("FSDP"):
            total = strategy.reduce(total, reduce_op="sum")  # each rank holds a shard of the gradients
        self.log("train/grad_norm", total.sqrt())

    def validation_step(self, batch: MotionBatch, batch_idx: int):
        """A fixed set: batch i of the validation stream, with t spread evenly over 1..T and seeded noise."""
        x0 = batch.features
        B = x0.shape[0]
        g = step_generator(self.seed, batch_idx, 0, x0.device, salt=1)
        t = 1 + (torch.arange(B, device=x0.device) * self.schedule.T // B + batch_idx * 7) % self.schedule.T
        t, noise, x_t = diffusion_inputs(self.schedule, x0, g, t=t)
        pred = self.eval_denoiser()(x_t, t, batch.mask, None)
        per = masked_mse(pred, x0, batch.mask)
        self.log("val/loss", per.mean(), prog_bar=True, batch_size=B, sync_dist=True)
        # per source: sums and counts of every configured source, reduced once per epoch on every rank
        # (a rank's shard may miss a source: logging only the ones it saw would mismatch the all-reduce)
        names = self.meta.get("sources", [])
        for k, name in enumerate(names):
            sel = torch.tensor([s == name for s in batch.source], device=per.device)
            self._val_acc[k, 0] += per[sel].sum()
            self._val_acc[k, 1] += sel.sum()

    def on_validation_epoch_start(self):
        self._val_acc = torch.zeros(len(self.meta.get("sources", [])), 2, device=self.device)

    def on_validation_epoch_end(self):
        acc = self._val_acc
        if self._trainer is not None and self._trainer.world_size > 1:
            acc = self._trainer.strategy.reduce(acc, reduce_op="sum")
        for k, name in enumerate(self.meta.get("sources", [])):
            if acc[k, 1] > 0:
                self.log(f"val/loss_{name}", acc[k, 0] / acc[k, 1], sync_dist=False)

    # ------------------------------------------------------------------ optimisation
    def configure_optimizers(self):
        return adamw_warmup_cosine(self.trained, self.optim_cfg, int(self.hparams.total_steps), self.device.type,
                                   self._trainer)


def module_config(cfg) -> dict:
    """Plain-dict arguments of :class:`PretrainModule` from dataclass configs."""
    return {"model": asdict(cfg.model), "diffusion": asdict(cfg.diffusion), "optim": asdict(cfg.optim),
            "text": asdict(cfg.text), "music": asdict(cfg.music)}
