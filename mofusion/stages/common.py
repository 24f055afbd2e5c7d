"""Plain functions shared by the stages: seeded draws, the masked x0 loss, optimisers, EMA."""

from __future__ import annotations

import math
from contextlib import contextmanager, nullcontext
from dataclasses import replace
from typing import Sequence

import numpy as np
import torch
from torch import nn

from mofusion.configs import OptimConfig
from mofusion.diffusion import CosineSchedule
from mofusion.motion.features import Normalizer
from mofusion.data.batch import Conditions
from mofusion.diffusion.samplers import make_sampler
from mofusion.errors import ConfigError
from mofusion.nn import ConditionTokens
from mofusion.nn.adapter import SkeletonAdapter


@contextmanager
def model_call_progress(fn, total: int | None, desc: str, enable: bool):
    """``fn`` wrapped to advance a tqdm bar once per model call (a sampling step); ``total`` None when
    the count is not known in advance (RePaint's jumps). Yields ``fn`` itself when ``enable`` is false."""
    if not enable:
        yield fn
        return
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit="step", dynamic_ncols=True)

    def counted(*args, **kwargs):
        out = fn(*args, **kwargs)
        bar.update(1)
        return out

    try:
        yield counted
    finally:
        bar.close()


def step_generator(seed: int, step: int, rank: int, device: torch.device | str = "cpu", salt: int = 0) -> torch.Generator:
    """A generator seeded from (seed, step, rank, salt): resumed runs draw what uninterrupted ones did."""
    s = int(np.random.SeedSequence([int(seed), int(step), int(rank), int(salt)]).generate_state(1, np.uint64)[0] >> 1)
    g = torch.Generator(device=torch.device(device))
    g.manual_seed(s)
    return g


def diffusion_inputs(schedule: CosineSchedule, x0: torch.Tensor, g: torch.Generator, t: torch.Tensor | None = None):
    """(t (B,), noise (B, N, D), x_t): t uniform in 1..T unless given."""
    B = x0.shape[0]
    if t is None:
        t = torch.randint(1, schedule.T + 1, (B,), generator=g, device=x0.device)
    noise = torch.randn(x0.shape, generator=g, device=x0.device, dtype=x0.dtype)
    return t, noise, schedule.q_sample(x0, t, noise)


#: at most this many clean spans per selected sample (:func:`clean_span_mask`)
CLEAN_SPANS_MAX = 3


def clean_span_mask(mask: torch.Tensor, p: float, g: torch.Generator) -> torch.Tensor:
    """(B, N) bool, True on the frames that enter pretraining clean at step 0 (``DiffusionConfig.clean_spans``).

    ``mask`` (B, N): real frames, a prefix of each row. Each sample is picked with probability ``p``; a picked
    sample with n real frames keeps 1..:data:`CLEAN_SPANS_MAX` spans clean (count, lengths and starts uniform;
    each span 1..max(1, n // 3) frames long), so the rest in between and around them is what the model fills.
    The spans are no task's layout: one at the start is prediction, spans at both ends in-betweening, short
    ones keyframes, and the step per token is what the paper's denoiser is built for (fine-tuning's
    ``[0; t; 0]``; Diffusion Forcing, Chen et al. 2024, draws every token's step on its own). A sample left
    with no noised frame keeps none."""
    B, N = mask.shape
    dev = mask.device
    n = mask.sum(1).long()
    pick = torch.rand(B, generator=g, device=dev) < p
    K = CLEAN_SPANS_MAX
    count = torch.randint(1, K + 1, (B,), generator=g, device=dev)
    longest = (n // 3).clamp_min(1)
    length = 1 + (torch.rand(B, K, generator=g, device=dev) * longest[:, None]).long().clamp_max(longest[:, None] - 1)
    room = (n[:, None] - length + 1).clamp_min(1)
    start = (torch.rand(B, K, generator=g, device=dev) * room).long().clamp_max(room - 1)
    pos = torch.arange(N, device=dev)
    spans = (pos >= start[..., None]) & (pos < (start + length)[..., None])
    spans &= (torch.arange(K, device=dev)[None, :] < count[:, None])[..., None]
    known = spans.any(1) & mask & pick[:, None]
    return known & ~(known | ~mask).all(1, keepdim=True)


def masked_mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Per-sample mean squared error over real frames and features: (B,). ||f(x_t, t, c) - x0||^2."""
    err = (pred.float() - target.float()).pow(2).mean(-1)
    m = mask.to(err.dtype)
    return (err * m).sum(1) / m.sum(1).clamp_min(1.0)


def per_source(values: torch.Tensor, sources: list[str]) -> dict[str, torch.Tensor]:
    """Mean of (B,) values per source name."""
    out = {}
    for name in sorted(set(sources)):
        idx = torch.tensor([i for i, s in enumerate(sources) if s == name], device=values.device)
        out[name] = values.index_select(0, idx).mean()
    return out


def build_optimizer(module: nn.Module, cfg: OptimConfig, device_type: str) -> torch.optim.Optimizer:
    """AdamW; matrices decay, biases, norms and embeddings do not."""
    decay, no_decay = [], []
    for name, p in module.named_parameters():
        if not p.requires_grad:
            continue
        (decay if p.dim() >= 2 and "embedding" not in name else no_decay).append(p)
    groups = [{"params": decay, "weight_decay": cfg.weight_decay}, {"params": no_decay, "weight_decay": 0.0}]
    fused = cfg.fused
    if fused is None:
        fused = device_type in ("cpu", "cuda")
    return torch.optim.AdamW(groups, lr=cfg.lr, betas=tuple(cfg.betas), fused=bool(fused))


def warmup_cosine(step: int, warmup: int, total: int, lr: float, min_lr: float) -> float:
    """Multiplier of ``lr`` at ``step``: linear warm-up to 1, then cosine down to ``min_lr / lr`` at ``total``."""
    if step < warmup:
        return (step + 1) / max(1, warmup)
    progress = min(1.0, (step - warmup) / max(1, total - warmup))
    floor = min_lr / lr
    return floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * progress))


def clip_gradients(module, optimizer, gradient_clip_val=None, gradient_clip_algorithm=None) -> None:
    """A LightningModule's ``configure_gradient_clipping``: clip by global norm. Without a gradient scaler
    (fp32, bf16) the gradients are real, so clip them directly: Lightning's AMP plugin refuses to clip
    for a fused optimizer, which is 8x faster on CPU."""
    if not gradient_clip_val:
        return
    trainer = module._trainer
    scaler = getattr(trainer.precision_plugin, "scaler", None) if trainer is not None else None
    fsdp = trainer is not None and type(trainer.strategy).__name__.startswith("FSDP")
    if scaler is None and not fsdp:
        torch.nn.utils.clip_grad_norm_([p for p in module.parameters() if p.grad is not None], float(gradient_clip_val))
    else:
        module.clip_gradients(optimizer, gradient_clip_val, gradient_clip_algorithm)


def adamw_warmup_cosine(module: nn.Module, cfg: OptimConfig, total_steps: int, device_type: str,
                        trainer=None) -> dict:
    """``configure_optimizers``' answer for every stage: AdamW on ``module``'s trainable parameters and a
    stepped warm-up + cosine LR schedule. Under 16-mixed (a gradient scaler, which needs an unfused
    optimizer) the fused kernel is off unless ``cfg.fused`` says otherwise."""
    if trainer is not None and "16-mixed" in str(trainer.precision) and cfg.fused is None:
        cfg = replace(cfg, fused=False)
    opt = build_optimizer(module, cfg, device_type)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: warmup_cosine(s, cfg.warmup_steps, int(total_steps), cfg.lr, cfg.min_lr))
    return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}


# ----------------------------------------------------------------------------- adapter statistics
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


def set_native_normalizer(stage, norm: Normalizer, frames: torch.Tensor | None = None,
                          keep_canonical: bool = False) -> None:
    """A fine-tuning stage's native statistics (``stage.native_mean``/``native_std``) from the data's
    ``norm``. Its skeleton adapter (``stage.adapter``), when one from a warm-up, keeps the canonical
    statistics it was warmed up with (``keep_canonical``); a fresh one gets them per
    ``stage.adapter_cfg.canonical_stats``, from ``frames`` (native normalised training frames (F, D))."""
    stage.native_mean.copy_(norm.mean)
    stage.native_std.copy_(norm.std)
    if isinstance(stage.adapter, SkeletonAdapter):
        if keep_canonical:
            stage.adapter.src_mean.copy_(norm.mean)
            stage.adapter.src_std.copy_(norm.std)
        else:
            set_adapter_stats(stage.adapter, norm, stage.backbone.norm_mean, stage.backbone.norm_std,
                              stage.adapter_cfg.canonical_stats, frames)


def condition_tokens(encoders, cond, keep):
    """:class:`~mofusion.nn.ConditionTokens` for the kept samples that carry a condition one of ``encoders``
    (kind -> encoder) reads; None, and no encoder call, when there are none. ``keep``: (B,) bool for every
    kind, or kind -> (B,) bool (each condition dropped on its own). Encoders run only on those samples;
    the tokens of several kinds are concatenated."""
    keeps = keep if isinstance(keep, dict) else {kind: keep for kind in encoders}
    if cond is None or cond.empty or not len(encoders) or not any(bool(k.any()) for k in keeps.values()):
        return None
    B = next(iter(keeps.values())).shape[0]
    parts = []
    frame = None
    for kind, enc in encoders.items():
        if not bool(cond.has(kind).any()):
            continue
        kk = keeps[kind]
        use = (cond.has(kind).to(kk.device) & kk).nonzero().flatten().tolist()
        if not use:
            continue
        # frozen encoders (text) run without a graph; a trainable one (music's projection) keeps it
        frozen = not any(p.requires_grad for p in enc.parameters())
        with torch.no_grad() if frozen else nullcontext():
            tok, m = enc(cond.select(use))
        tokens = tok.new_zeros(B, tok.shape[1], tok.shape[2])
        mask = torch.zeros(B, tok.shape[1], dtype=torch.bool, device=tok.device)
        idx = torch.as_tensor(use, device=tok.device)
        tokens[idx], mask[idx] = tok, m.to(tok.device)
        parts.append((tokens, mask))
        if getattr(enc, "frame_aligned", False):  # token k is motion frame k (zero where dropped or absent)
            frame = tokens * mask[..., None].to(tokens.dtype)
    if not parts:
        return None
    tokens = torch.cat([p[0] for p in parts], 1)
    mask = torch.cat([p[1] for p in parts], 1)
    return ConditionTokens(tokens, mask, mask.any(1), frame)


def check_coarse_expert(module, expert) -> None:
    """A coarse expert for alternating control must sample what ``module`` samples: the same feature width,
    diffusion steps, frame rate and normalisation, on the backbone's own features (no adapter)."""
    why = []
    if getattr(expert, "adapter", None) is not None or getattr(module, "adapter", None) is not None:
        why.append("both must sample the backbone's features without a skeleton adapter")
    if expert.backbone.feature_dim != module.backbone.feature_dim:
        why.append(f"feature width {expert.backbone.feature_dim} against {module.backbone.feature_dim}")
    if expert.schedule.T != module.schedule.T:
        why.append(f"T = {expert.schedule.T} against {module.schedule.T}")
    if float(expert.meta["fps"]) != float(module.meta["fps"]):
        why.append(f"{expert.meta['fps']} fps against {module.meta['fps']}")
    elif not why and not (torch.allclose(expert.backbone.norm_mean.float().cpu(), module.backbone.norm_mean.float().cpu())
                          and torch.allclose(expert.backbone.norm_std.float().cpu(), module.backbone.norm_std.float().cpu())):
        why.append("other normalisation statistics (fine-tune the expert from this pretraining)")
    if why:
        raise ConfigError("the coarse expert does not match the model: " + "; ".join(why))


FULL_SPAN = (0.0, 1.0)


def parse_spans(text: str, name: str = "--contrast-span") -> list[tuple[float, float]]:
    """``"0-1,0.5-1"`` -> ``[(0, 1), (0.5, 1)]``; a ValueError names the bad entry."""
    out = []
    for item in (x.strip() for x in text.split(",")):
        if not item:
            continue
        lo, sep, hi = item.partition("-")
        try:
            span = (float(lo), float(hi))
        except ValueError:
            span = None
        if not sep or span is None or not 0.0 <= span[0] < span[1] <= 1.0:
            raise ValueError(f"{name} {item!r}: a span is LO-HI, fractions of T with 0 <= LO < HI <= 1 (e.g. 0.5-1)")
        out.append(span)
    return out or [FULL_SPAN]


def contrast_term(pair) -> tuple[list[str], float, tuple[float, float]]:
    """A contrast prompt of :meth:`CanonicalSampling.sample` as ``(sentences, lambda, (lo, hi))``: a pair
    ``(sentences, lambda)`` applies at every step, ``(0, 1)``; a ValueError names a bad span."""
    if len(pair) not in (2, 3):
        raise ValueError(f"a contrast is (sentences, lambda) or (sentences, lambda, (lo, hi)); got {len(pair)} items")
    sentences, lam = pair[0], float(pair[1])
    span = FULL_SPAN if len(pair) == 2 else tuple(float(v) for v in pair[2])
    if len(span) != 2 or not 0.0 <= span[0] < span[1] <= 1.0:
        raise ValueError(f"contrast span {pair[2]!r}: (lo, hi) fractions of T with 0 <= lo < hi <= 1")
    return list(sentences), lam, (span[0], span[1])


class CanonicalSampling:
    """Sampling for stages whose model works on the backbone's own features (pretraining, text
    fine-tuning): needs ``self.backbone``, ``self.encoders`` (kind -> frozen encoder) and ``self.device``."""

    @torch.no_grad()
    def sample(self, num: int, frames: int, steps: int | None = None, sampler: str = "respaced",
               generator: torch.Generator | None = None, progress: bool = False, text: list[str] | None = None,
               guidance: float = 1.0, music: tuple[torch.Tensor, torch.Tensor] | None = None,
               fine_text: list[str] | None = None, fine_music: tuple[torch.Tensor, torch.Tensor] | None = None,
               gamma: float | None = None, alternation_seed: int = 0, hooks_out: list | None = None,
               normalized: bool = False, text_parts: list[list[str]] | None = None,
               text_contrast: list[str] | None = None, contrast: float = 0.0,
               contrasts: Sequence[tuple] = (),
               coarse_expert: "CanonicalSampling | None" = None,
               fine_guidance: float | None = None, coarse_anchor: float = 0.0) -> torch.Tensor:
        """Samples, denormalised features (num, frames, D) of the stage's skeleton, with ``steps`` model calls
        (None: all T, ancestral); ``progress`` shows a bar of model calls.

        ``text`` (num sentences) conditions them, with classifier-free guidance of scale ``guidance``:
        ``x0_u + w (x0_c - x0_u)`` (as MDM and EDGE; w = 1 is plain conditional sampling, w = 0 ignores the
        text). Without ``text`` the samples are unconditional. ``music``: (features (num, frames, 35), mask
        (num, frames)) conditions them on music too (a music-trained checkpoint); guidance then mixes the
        unconditional prediction with the one conditioned on everything given.

        ``gamma``: alternating control (:class:`~mofusion.tasks.alternating.AlternatingControl`): ``text`` /
        ``music`` are the coarse signal, ``fine_text`` / ``fine_music`` the fine one, chosen per sample and
        step with probability ``(t / T) ** gamma`` (draws seeded by ``alternation_seed``; the hook is
        appended to ``hooks_out`` when given); guidance applies to whichever is drawn, with scale ``guidance`` at
        the coarse signal's steps and ``fine_guidance`` at the fine signal's (None: ``guidance`` too), so a
        prompt read at few steps can be followed harder there. ``coarse_anchor`` = lambda: at the fine signal's
        steps the coarse signal still pulls, its guidance direction added with weight lambda,
        ``x0_u + w_f (x0_f - x0_u) + lambda (x0_c - x0_u)`` (the conjunction of Composable Diffusion, Liu et al.
        2022, at those steps only; with a coarse expert, ``x0_c - x0_u`` is the expert's own). The coarse steps
        are unchanged, lambda = 0 is plain alternating control, and gamma = inf with lambda > 0 is the
        conjunction at every step. It costs the coarse signal's two model calls at the fine steps. ``normalized``: return
        the sampler's normalised canonical features instead (what :meth:`sample_long` chains).

        ``text_parts``: composed guidance (Liu et al. 2022, Composable Diffusion, the conjunction): P lists of
        num sentences, each a part of the prompt (e.g. its action alone, its style alone), mixed as
        ``x0_u + w sum_k (x0_k - x0_u)`` with one model call per part and one unconditional; it replaces
        ``text`` and does not combine with music or alternating control.

        ``text_contrast`` (num sentences) with ``contrast`` = lambda: guidance towards ``text`` and away from a
        contrast prompt n, ``x0_u + w (x0_c - x0_u) + lambda (x0_c - x0_n)`` (the negation of Composable
        Diffusion, Liu et al. 2022, added to plain guidance). With n a prompt's style alone ("a person moves
        in an elderly way") it stresses what the prompt says beyond its style: its action. lambda = 0 is
        plain guidance; one model call more a step. It takes no music or alternating control.
        ``contrasts``: several contrast prompts, ``(sentences, lambda)`` pairs, each adding its own
        ``lambda (x0_c - x0_n)`` term (``text_contrast`` / ``contrast`` is one more pair): with a prompt's
        style alone and its content alone, both of its parts are stressed. Pairs with lambda = 0 cost nothing.
        A triple ``(sentences, lambda, (lo, hi))`` applies its term only at steps ``lo T < t <= hi T`` (a
        guidance interval, as Kynkaanniemi et al. 2024 limit classifier-free guidance to some noise levels):
        ``(0.5, 1)`` the noisier half of the chain, where the motion's coarse form is set, ``(0, 0.5)`` the
        cleaner half; ``(0, 1)``, the default, every step. Outside its span a term costs no model call.

        ``coarse_expert`` (with ``gamma``): another model of the same features and schedule
        (:func:`check_coarse_expert`) reads the coarse signal, this one the fine signal; the same draws pick,
        per sample and step, whose guided x0 is used (:class:`~mofusion.tasks.alternating.ExpertAlternation`).
        """
        pairs = [*contrasts, *([(text_contrast, contrast)] if text_contrast is not None else [])]
        pairs = [contrast_term(p) for p in pairs]
        if fine_guidance is not None and gamma is None:
            raise ConfigError("fine_guidance scales the fine signal's steps of alternating control: give gamma too")
        coarse_anchor = float(coarse_anchor)
        if coarse_anchor != 0.0 and (gamma is None or not math.isfinite(coarse_anchor)):
            raise ConfigError(f"coarse_anchor={coarse_anchor:g} pulls the fine steps of alternating control towards "
                              "the coarse signal: give gamma too, and a finite weight")
        if coarse_expert is not None and (gamma is None or pairs or text_parts is not None):
            raise ConfigError("a coarse expert takes part in alternating control only (gamma), without contrast or parts")
        if pairs:
            if text is None or music is not None or gamma is not None or text_parts is not None:
                raise ConfigError("contrast guidance (text_contrast, contrasts) needs text, and takes no music, gamma or text_parts")
            for sentences, _, _ in pairs:
                if len(sentences) != num:
                    raise ValueError(f"{len(sentences)} contrast sentences for {num} samples")
        pairs = [p for p in pairs if p[1] != 0.0]
        if text_parts is not None:
            if text is not None or music is not None or gamma is not None:
                raise ConfigError("composed guidance (text_parts) replaces text, and takes no music or gamma")
            return self._sample_composed(num, frames, steps, sampler, generator, progress, text_parts, guidance,
                                         normalized)
        net = self.eval_denoiser()
        T = self.schedule.T
        s = self._sampler(steps, sampler)
        D = self.backbone.feature_dim
        mask = torch.ones(num, frames, dtype=torch.bool, device=self.device)
        calls = len(s.default_steps())
        hooks = None
        if pairs:
            cond = self._tokens(num, text, None)
            negs = [(self._tokens(num, sentences, None), lam, span) for sentences, lam, span in pairs]

            def model(x, t, c):
                u, f = net(x, t, mask, None), net(x, t, mask, cond)
                out = u + guidance * (f - u)
                for neg, lam, (lo, hi) in negs:
                    inside = (t > lo * T) & (t <= hi * T)  # (B,) or (B, N): the steps in the term's span
                    if not bool(inside.any()):
                        continue  # no model call for a term outside its span
                    on = inside.to(out.dtype).reshape(*inside.shape, *([1] * (out.dim() - inside.dim())))
                    out = out + (lam * on) * (f - net(x, t, mask, neg))
                return out
        elif gamma is None:
            cond_net = self._guided(net, num, text, guidance, music)
            model = lambda x, t, c: cond_net(x, t, mask)  # noqa: E731
        elif coarse_expert is not None:
            from mofusion.tasks.alternating import ExpertAlternation

            check_coarse_expert(self, coarse_expert)
            if (text is None and music is None) or (fine_text is None and fine_music is None):
                raise ConfigError("alternating control needs a coarse (--text / --music) and a fine signal "
                                  "(--text-fine, or --music with --text)")
            wf = guidance if fine_guidance is None else fine_guidance
            hooks = ExpertAlternation(gamma, T, alternation_seed)
            if hooks_out is not None:
                hooks_out.append(hooks)
            if coarse_anchor == 0.0:
                cnet = coarse_expert._guided(coarse_expert.eval_denoiser(), num, text, guidance, music)
                fnet = self._guided(net, num, fine_text, wf, fine_music)
                model = lambda x, t, c: hooks.combine(x, t, lambda a, b: cnet(a, b, mask), lambda a, b: fnet(a, b, mask))  # noqa: E731
            else:
                cdir = coarse_expert._directions(coarse_expert.eval_denoiser(), num, text, music)
                fdir = self._directions(net, num, fine_text, fine_music)
                wc = float(guidance)

                def model(x, t, c):  # the expert at every call: the fine steps read its direction too
                    cu, cc = cdir(x, t, mask)
                    use = hooks.draws[-1][1].to(x.device)
                    if bool(use.all()):  # no sample at a fine step: the fine model is not called
                        return cu + wc * (cc - cu)
                    fu, fc = fdir(x, t, mask)
                    return torch.where(use[:, None, None], cu + wc * (cc - cu),
                                       fu + wf * (fc - fu) + coarse_anchor * (cc - cu))
        else:
            from mofusion.tasks.alternating import AlternatingControl

            coarse, fine = self._tokens(num, text, music), self._tokens(num, fine_text, fine_music)
            if coarse is None or fine is None:
                raise ConfigError("alternating control needs a coarse (--text / --music) and a fine signal "
                                  "(--text-fine, or --music with --text)")
            hooks = AlternatingControl(coarse, fine, gamma, T, alternation_seed)
            if hooks_out is not None:
                hooks_out.append(hooks)
            if coarse_anchor != 0.0:
                wc, wf = float(guidance), float(guidance if fine_guidance is None else fine_guidance)

                def model(x, t, c):  # the coarse signal's direction at every call, the fine one's where drawn
                    u, xc = net(x, t, mask, None), net(x, t, mask, coarse)
                    use = hooks.draws[-1][1].to(x.device)
                    if bool(use.all()):  # no sample at a fine step: no fine call
                        return u + wc * (xc - u)
                    xf = net(x, t, mask, fine)
                    return torch.where(use[:, None, None], u + wc * (xc - u), u + wf * (xf - u) + coarse_anchor * (xc - u))
            elif fine_guidance is None or float(fine_guidance) == float(guidance):
                model = lambda x, t, c: self._mix(net, x, t, mask, c, guidance)  # noqa: E731
            else:
                wc, wf = float(guidance), float(fine_guidance)

                def model(x, t, c):  # each sample the scale of the signal it drew at this call
                    u = net(x, t, mask, None)
                    w = torch.where(hooks.draws[-1][1].to(x.device), wc, wf).to(u.dtype)[:, None, None]
                    return u + w * (net(x, t, mask, c) - u)
        with model_call_progress(model, calls, f"sample {num}x{frames}", progress) as fn:
            x = s.sample(fn, (num, frames, D), generator=generator, device=self.device, hooks=hooks)
        return x if normalized else self.features_out(x)

    @torch.no_grad()
    def sample_long(self, num: int, frames: int, window: int, overlap: int, steps: int | None = None,
                    sampler: str = "respaced", generator: torch.Generator | None = None, text: list[str] | None = None,
                    guidance: float = 1.0, music: tuple[torch.Tensor, torch.Tensor] | None = None,
                    independent: bool = False, progress: bool = False) -> torch.Tensor:
        """``frames`` longer than one ``window``: overlapping windows (:func:`mofusion.tasks.long.window_starts`),
        each after the first in-painted from the previous one's last frames (the known frames noised to the
        current step, since a pretrained model has not learnt clean per-token steps; delta in-painting, so the
        window's own frames carry the offset of the prediction to the known frames at the join and meet them
        without a step), each conditioned on its own stretch of ``music``. ``independent``: the naive baseline,
        every window sampled alone at the same places (each overwriting its predecessor's overlap). Returns
        denormalised features (num, frames, D)."""
        from mofusion.motion.features import FeatureSpec
        from mofusion.tasks.inpainting import FeatureLayout, KnownFrames, inpaint
        from mofusion.tasks.long import window_starts

        starts = window_starts(frames, window, overlap)
        D = self.backbone.feature_dim
        spec = FeatureSpec.from_dim(D)
        # root velocities stay as predicted: delta would hold the last known frame's velocity over the window
        layout = FeatureLayout(spec.rotations, self.backbone.norm_mean.float(), self.backbone.norm_std.float(),
                               keep=(spec.root_velocity,))
        out = torch.zeros(num, frames, D, device=self.device)
        net = self.eval_denoiser()
        for k, a in enumerate(starts):
            w = min(window, frames - a)
            mus = None if music is None else (music[0][:, a: a + w], music[1][:, a: a + w])
            if k == 0 or independent:
                x = self.sample(num, w, steps, sampler, generator, progress, text, guidance, mus, normalized=True)
            else:
                s = self._sampler(steps, sampler)
                known_to = starts[k - 1] + window  # the previous window's end
                values = torch.zeros(num, w, D, device=self.device)
                mask = torch.zeros(num, w, dtype=torch.bool, device=self.device)
                values[:, : known_to - a] = out[:, a: known_to]
                mask[:, : known_to - a] = True
                cond_net = self._guided(net, num, text, guidance, mus)
                fmask = torch.ones(num, w, dtype=torch.bool, device=self.device)
                x = inpaint(lambda x_, t_, c_: cond_net(x_, t_, fmask), s, KnownFrames(values, mask),
                            postprocessor="delta", layout=layout, step0=False, generator=generator)
            out[:, a: a + w] = x
        return self.features_out(out)

    def _sample_composed(self, num, frames, steps, sampler, generator, progress, parts, w, normalized):
        net = self.eval_denoiser()
        s = self._sampler(steps, sampler)
        mask = torch.ones(num, frames, dtype=torch.bool, device=self.device)
        toks = [self._tokens(num, list(p), None) for p in parts]
        if not toks:
            raise ValueError("text_parts needs at least one part")

        def model(x, t, c):
            u = net(x, t, mask, None)
            return u + w * sum(net(x, t, mask, tk) - u for tk in toks)

        calls = len(s.default_steps())
        with model_call_progress(model, calls, f"sample {num}x{frames}", progress) as fn:
            x = s.sample(fn, (num, frames, self.backbone.feature_dim), generator=generator, device=self.device)
        return x if normalized else self.features_out(x)

    def _sampler(self, steps: int | None, sampler: str):
        """The chain: ``steps`` model calls of ``sampler``, or the full ancestral chain for None or T or more."""
        return make_sampler(self.schedule, sampler, steps)

    def features_out(self, x: torch.Tensor) -> torch.Tensor:
        """The sampler's normalised canonical features -> the features of the stage's skeleton (the
        backbone's own here; a stage with a skeleton adapter maps them out through it)."""
        return self.backbone.denormalize(x)

    @staticmethod
    def _mix(net, x, t, m, cond, w: float):
        """One guided call: ``x0_u + w (x0_c - x0_u)`` (w = 1: conditional only; w = 0: unconditional only)."""
        if w == 1.0:
            return net(x, t, m, cond)
        u = net(x, t, m, None)
        return u if w == 0.0 else u + w * (net(x, t, m, cond) - u)

    def _tokens(self, num: int, text: list[str] | None, music) -> ConditionTokens | None:
        """Condition tokens of ``text`` and / or ``music`` for ``num`` samples; None when neither is given."""
        if text is None and music is None:
            return None
        if text is not None and "text" not in self.encoders:
            raise ConfigError("this checkpoint was trained without text (text.enabled=false): sample without --text")
        if music is not None and "music" not in self.encoders:
            raise ConfigError("this checkpoint was trained without music (music.enabled=false): sample without --music")
        if text is not None and len(text) != num:
            raise ValueError(f"{len(text)} sentences for {num} samples")
        feats, fmask = (None, None) if music is None else (music[0].to(self.device), music[1].to(self.device))
        conds = Conditions(text=None if text is None else list(text), music_features=feats, music_features_mask=fmask)
        with torch.no_grad():
            return condition_tokens(self.encoders, conds, torch.ones(num, dtype=torch.bool, device=self.device))

    def _directions(self, net, num: int, text: list[str] | None, music=None):
        """``(x_t, t, mask) -> (x0_u, x0_c)``: the unconditional prediction and the one conditional on ``text``
        and / or ``music`` (both unconditional when neither is given); guidance is built from the two."""
        cond = self._tokens(num, text, music)

        def fn(x, t, m):
            u = net(x, t, m, None)
            return u, (u if cond is None else net(x, t, m, cond))
        return fn

    def _guided(self, net, num: int, text: list[str] | None, w: float, music=None):
        """``(x_t, t, mask) -> x0``: unconditional, conditional on ``text`` and / or ``music``, or guided with
        scale ``w``."""
        cond = self._tokens(num, text, music)
        if cond is None:  # nothing given, or a music window with no real frame
            return lambda x, t, m: net(x, t, m, None)
        return lambda x, t, m: self._mix(net, x, t, m, cond, w)
