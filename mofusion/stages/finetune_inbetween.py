"""In-betweening fine-tuning (stage 3): the whole model, denoiser and skeleton adapter, on [x0; x_t; x0].

A training window (native normalised features, cropped per batch to ``context + n + target``
frames, n drawn per batch) is faced (:func:`mofusion.tasks.inbetween.face_frame`), its known
frames lose the velocities that would leak the gap, and the adapter maps it to canonical space.
The gap tokens are noised to a step t drawn per sample; the known tokens stay clean with step 0
(the paper's per-token steps ``[0; t; 0]``). The denoiser's x0 prediction is mapped back by the
adapter and the loss is taken in the native feature space:

* ``l1``: L1 on the normalised features of the whole window;
* ``fk``: L1 on global joint positions (metres) through FK on the native skeleton;
* ``foot``: foot-velocity consistency (Duan et al. 2021): predicted foot displacement (metres per
  frame) where the ground truth is in contact (:func:`mofusion.motion.features.foot_contacts`);
  plus the L1 between predicted and true foot velocities everywhere.

Without an adapter (``adapter.kind=none``, the manual-retargeting baseline) the data is already
canonical and the maps are identities. The hand-off (:func:`load_finetune_init`) takes the denoiser
(the EMA weights where the checkpoint kept them), the canonical normaliser and the adapter from an
adapter warm-up checkpoint, or the denoiser and normaliser from a pretraining one.
"""

from __future__ import annotations

import torch

from mofusion.data.batch import MotionBatch
from mofusion.diffusion.samplers import make_sampler
from mofusion.motion.features import FeatureSpec, Normalizer, foot_contacts
from mofusion.nn.adapter import SkeletonAdapter
from mofusion.skeleton.skeleton import Skeleton
from mofusion.configs import AdapterConfig, InbetweenConfig, OptimConfig
from mofusion.nn.adapter import build_adapter
from mofusion.nn.backbone import Backbone
from mofusion.nn.ema import EMA
from mofusion.errors import ConfigError
from mofusion.utils.hardware import bf16_is_fast
from mofusion.stages.checkpoint import StageModule, parent_of, register_stage
from mofusion.stages.common import (
    model_call_progress,
    adamw_warmup_cosine,
    set_native_normalizer,
    step_generator,
)
from mofusion.tasks.inbetween import (
    InbetweenLayout,
    blank_unknowable,
    face_frame,
    global_positions,
    known_mask,
    unface,
)
from mofusion.tasks.inpainting import FeatureLayout, KnownFrames, inpaint


@register_stage("finetune_inbetween")
class InbetweenFinetuneModule(StageModule):
    """``backbone``: the pretraining hyperparameters (model, diffusion, data_meta); ``adapter``: kind
    skeleton|mlp|none, offset_init, mapping_init; ``native_meta``: the fine-tuning data's meta;
    ``inbetween``: :class:`InbetweenConfig` fields; ``optim``: :class:`OptimConfig` fields."""

    def __init__(self, backbone: dict, adapter: dict, native_meta: dict, inbetween: dict, optim: dict, seed: int = 0,
                 total_steps: int = 1000, run_config: dict | None = None):
        super().__init__()
        self.save_hyperparameters()
        self.task = InbetweenConfig(**inbetween)
        self.layout = InbetweenLayout(self.task.context, self.task.min_gap, self.task.max_gap, self.task.target_frames)
        self.optim_cfg = OptimConfig(**optim)
        D = int(backbone["data_meta"]["feature_dim"])
        # the backbone's normaliser holds the canonical (pretraining) statistics
        self.backbone = Backbone.from_hparams(backbone["model"], backbone["diffusion"], D, self.optim_cfg.ema_decay)
        self.model_cfg = self.backbone.model_cfg
        self.canonical_spec = FeatureSpec(int(backbone["data_meta"]["num_joints"]))
        self.native_meta = dict(native_meta)
        self.skeleton = Skeleton.from_dict(native_meta["skeleton"])
        self.spec = FeatureSpec(self.skeleton.num_joints)
        self.register_buffer("native_mean", torch.zeros(self.spec.dim))
        self.register_buffer("native_std", torch.ones(self.spec.dim))
        self.adapter_cfg = acfg = AdapterConfig(**adapter)
        if acfg.kind == "none":
            if self.spec.dim != D:
                raise ValueError(f"adapter.kind=none needs the data on the backbone's skeleton (D={D}); the data has "
                                 f"D={self.spec.dim}: use data.skeleton=canonical, or an adapter")
            self.adapter = None
        else:
            self.adapter = build_adapter(acfg, self.skeleton)
        # the adapter's weights are averaged with the denoiser's, step for step
        self.adapter_ema = EMA(self.adapter, self.optim_cfg.ema_decay) if (
            self.optim_cfg.ema_decay and self.adapter is not None) else None
        self.seed = int(seed)
        self.feet = self._feet()

    # ------------------------------------------------------------------ parts
    @property
    def net(self) -> torch.nn.ModuleDict:
        """What fine-tuning trains: the denoiser and the adapter."""
        d = torch.nn.ModuleDict({"denoiser": self.denoiser})
        if self.adapter is not None:
            d["adapter"] = self.adapter
        return d

    def reset_ema(self) -> None:
        """Start the averages at the current weights (after the hand-off and the statistics)."""
        if self.optim_cfg.ema_decay:
            self.backbone.ema = EMA(self.denoiser, self.optim_cfg.ema_decay)
            if self.adapter is not None:
                self.adapter_ema = EMA(self.adapter, self.optim_cfg.ema_decay)

    def data_description(self) -> dict:
        return {"num_joints": self.skeleton.num_joints, "skeleton": self.native_meta["skeleton"],
                "fps": self.native_meta["fps"]}

    def _feet(self) -> list[int]:
        g = self.skeleton.groups
        return [j for side in ("left_leg", "right_leg") for j in g[side][-2:]]

    def set_native_normalizer(self, norm: Normalizer, frames: torch.Tensor | None = None,
                              keep_canonical: bool = False) -> None:
        """The data's statistics (:func:`mofusion.stages.common.set_native_normalizer`)."""
        set_native_normalizer(self, norm, frames, keep_canonical)

    def native_normalize(self, x: torch.Tensor) -> torch.Tensor:
        """Native features (..., D) -> Z-normalised, in ``x``'s dtype."""
        return (x - self.native_mean.to(x.dtype)) / self.native_std.to(x.dtype)

    def native_denormalize(self, x: torch.Tensor) -> torch.Tensor:
        """Z-normalised native features (..., D) -> features, in ``x``'s dtype."""
        return x * self.native_std.to(x.dtype) + self.native_mean.to(x.dtype)

    @property
    def native_normalizer(self) -> Normalizer:
        n = Normalizer(self.spec.dim)
        n.mean, n.std = self.native_mean.detach().cpu().float(), self.native_std.detach().cpu().float()
        return n

    def _parts(self, use_ema: bool):
        if use_ema and self.ema is not None:
            return self.ema.module, (self.adapter_ema.module if self.adapter_ema is not None else None)
        return self.denoiser, self.adapter

    @staticmethod
    def _enc(adapter, x):
        return x if adapter is None else adapter.encode(x)

    @staticmethod
    def _dec(adapter, x):
        return x if adapter is None else adapter.decode(x)

    # ------------------------------------------------------------------ data layout
    def _prepare(self, x: torch.Tensor, known: torch.Tensor):
        """Normalised native window (B, L, D) -> (faced normalised target, known values, facing)."""
        raw = self.native_denormalize(x.double())
        raw, facing = face_frame(raw, self.skeleton, self.layout.context - 1)
        xf = self.native_normalize(raw).to(x.dtype)
        return xf, blank_unknowable(xf, known, self.spec), facing

    def _loss(self, batch: MotionBatch, g: torch.Generator, use_ema: bool = False):
        c, k = self.layout.context, self.layout.target_frames
        n = int(torch.randint(self.layout.min_gap, self.layout.max_gap + 1, (1,), generator=g, device=g.device))
        L_ = c + n + k
        x = batch.features[:, :L_]
        if x.shape[1] < L_:
            raise ValueError(f"in-betweening windows need {L_} frames, the batch has {x.shape[1]}: set data.min_frames "
                             f"= data.max_frames >= {self.layout.max_frames}")
        B = x.shape[0]
        known = known_mask(B, c, n, k, x.device)
        target, given, _ = self._prepare(x, known)
        denoiser, adapter = self._parts(use_ema)
        xc = self._enc(adapter, given)
        t = torch.randint(1, self.schedule.T + 1, (B,), generator=g, device=x.device)
        t_tok = torch.where(known, torch.zeros_like(t)[:, None], t[:, None])
        noise = torch.randn(xc.shape, generator=g, device=x.device, dtype=xc.dtype)
        x_t = self.schedule.q_sample(xc, t_tok, noise)  # exact x0 at step 0: the known tokens stay clean
        pred = self._dec(adapter, denoiser(x_t, t_tok, None, None))
        with torch.autocast(device_type=x.device.type, enabled=False):
            pred, target = pred.float(), target.float()
            terms = {"l1": (pred - target).abs().mean()}
            raw_p, raw_t = self.native_denormalize(pred), self.native_denormalize(target)
            Pp, Pt = global_positions(raw_p, self.skeleton), global_positions(raw_t, self.skeleton)
            terms["fk"] = (Pp - Pt).abs().mean()
            fps = float(self.native_meta["fps"])
            contact = foot_contacts(Pt.detach(), fps, self.feet).float()  # (B, L, F)
            vp = Pp[:, 1:, self.feet] - Pp[:, :-1, self.feet]
            vt = Pt[:, 1:, self.feet] - Pt[:, :-1, self.feet]
            slide = (vp.norm(dim=-1) * contact[:, 1:]).sum() / contact[:, 1:].sum().clamp_min(1.0)
            terms["foot"] = slide + (vp - vt).abs().mean()
            w = self.task
            loss = w.l1 * terms["l1"] + w.fk * terms["fk"] + w.foot * terms["foot"]
        return loss, terms

    # ------------------------------------------------------------------ Lightning
    def training_step(self, batch: MotionBatch, batch_idx: int):
        g = step_generator(self.seed, self.global_step, int(self.global_rank), batch.features.device)
        loss, terms = self._loss(batch, g)
        B = batch.batch_size
        self.log("train/loss", loss, prog_bar=True, batch_size=B)
        for k, v in terms.items():
            self.log(f"train/{k}", v, batch_size=B)
        return loss

    def on_train_batch_end(self, outputs, batch, batch_idx):
        self.backbone.update_ema()
        if self.adapter_ema is not None:
            self.adapter_ema.update(self.adapter)

    def validation_step(self, batch: MotionBatch, batch_idx: int):
        g = step_generator(self.seed, batch_idx, 0, batch.features.device, salt=1)
        loss, terms = self._loss(batch, g, use_ema=True)
        B = batch.batch_size
        self.log("val/loss", loss, prog_bar=True, batch_size=B, sync_dist=True)
        for k, v in terms.items():
            self.log(f"val/{k}", v, batch_size=B, sync_dist=True)

    def configure_optimizers(self):
        return adamw_warmup_cosine(self.net, self.optim_cfg, int(self.hparams.total_steps), self.device.type,
                                   self._trainer)

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def fill(self, raw: torch.Tensor, known: torch.Tensor, postprocessor: str | None = None, steps: int | None = None,
             generator: torch.Generator | None = None, progress: bool = False) -> torch.Tensor:
        """Fill the unknown frames of denormalised native features (B, N, D) (values at unknown frames are
        ignored). ``known`` (B, N) bool; the first known frame run is the context, whose last frame sets
        the facing. Returns denormalised native features (B, N, D) with the known frames as given;
        ``progress`` shows a bar of model calls."""
        task = self.task
        post = postprocessor or task.postprocessor
        dev = self.native_mean.device
        raw = raw.to(dev).double()
        known = known.to(dev).bool()
        # the facing frame: the last frame of the first run of known frames
        first_gap = int((~known[0]).float().argmax()) if bool((~known[0]).any()) else known.shape[1]
        frame = max(first_gap - 1, 0)
        faced, facing = face_frame(raw, self.skeleton, frame)
        x = self.native_normalize(faced).float()
        given = blank_unknowable(x, known, self.spec)
        denoiser, adapter = self._parts(use_ema=True)
        xc = self._enc(adapter, given)
        sampler = make_sampler(self.schedule, task.sampler, steps or task.sample_steps)
        # the chain's features are normalised with the adapter's canonical statistics (fitted to the native
        # data, or the backbone's), which delta needs to slerp actual rotations; root velocities of the border
        # frames are blanked (unknowable), so delta must not pull towards them
        mean, std = ((adapter.tgt_mean, adapter.tgt_std) if isinstance(adapter, SkeletonAdapter)
                     else (self.norm_mean, self.norm_std))
        layout = FeatureLayout(self.canonical_spec.rotations, mean.float(), std.float(),
                               keep=(self.canonical_spec.root_velocity,))
        want = bf16_is_fast(dev.type)[0] if task.bf16_sampling is None else bool(task.bf16_sampling)
        use_bf16 = want and dev.type in ("cpu", "cuda")

        def model(x_t, t, c):
            with torch.autocast(device_type=dev.type, dtype=torch.bfloat16, enabled=use_bf16):
                pred = denoiser(x_t, t, None, None).float()
            # the chain stays where training put it: clean canonical data is always encode(native), but the
            # loss (taken after decode) leaves the canonical features decode ignores unsupervised, and fed back
            # through the posterior they drift out of distribution. Re-encoding the decoded prediction keeps
            # every x0 on the adapter's image (a projection for the skeleton adapter, decode(encode(x)) = x);
            # the native output is unchanged. Only adapters that declare ``projects`` are re-encoded: the MLP's
            # encode(decode(.)) is no projection. Measured effects: benchmarks/README.md, "Sampling in the
            # adapter's image".
            if adapter is None or not getattr(adapter, "projects", False):
                return pred
            return adapter.encode(adapter.decode(pred))

        calls = None if post == "repaint" else len(sampler.default_steps())
        with model_call_progress(model, calls, f"inbetween ({post})", progress) as fn:
            out_c = inpaint(fn, sampler, KnownFrames(xc, known), post,
                            layout=layout, repaint_jump=task.repaint_jump, repaint_repeats=task.repaint_repeats,
                            generator=generator)
        out = self.native_denormalize(self._dec(adapter, out_c).double())
        out = unface(out, self.skeleton, facing)
        return torch.where(known[..., None], raw, out)


def load_finetune_init(module: InbetweenFinetuneModule, src: StageModule, path: str) -> str:
    """The stage hand-off into fine-tuning, from ``src`` (the stage :func:`load_stage` rebuilt from ``path``).
    From an adapter warm-up: the denoiser (the warm-up's frozen backbone, its EMA weights where kept), the
    canonical normaliser and the adapter; from a pretraining stage (adapter.kind=none, or an adapter starting
    fresh): the denoiser and normaliser. Missing or unexpected keys are an error. Returns the source's stage."""
    stage = src.stage_name
    r = module.denoiser.load_state_dict(src.backbone.eval_denoiser().state_dict(), strict=False)
    if r.missing_keys or r.unexpected_keys:
        raise ConfigError(f"init_from={path}: the denoiser does not fit: missing {r.missing_keys[:8]}, unexpected "
                          f"{r.unexpected_keys[:8]}")
    module.backbone.norm_mean.copy_(src.backbone.norm_mean)
    module.backbone.norm_std.copy_(src.backbone.norm_std)
    src_adapter = getattr(src, "adapter", None)
    if module.adapter is not None:
        if src_adapter is not None:
            r = module.adapter.load_state_dict(src_adapter.state_dict(), strict=False)
            if r.missing_keys or r.unexpected_keys:
                raise ConfigError(f"init_from={path}: the adapter does not fit (another adapter kind or skeleton?): "
                                  f"missing {r.missing_keys[:8]}, unexpected {r.unexpected_keys[:8]}")
        elif stage != "pretrain":
            raise ConfigError(f"init_from={path}: a {stage} checkpoint without adapter weights")
    elif src_adapter is not None:
        raise ConfigError(f"init_from={path} holds an adapter, but adapter.kind=none: start from the pretraining "
                          "checkpoint for the manual-retargeting baseline")
    module.parent = parent_of(path)
    # the known-frame step (0) may never have trained: start it from step 1, the nearest
    module.denoiser.init_known_step_from_first()
    module.reset_ema()
    return stage
