"""In-painting post-processors: sampler hooks that hold some frames known.

Every post-processor works in the sampler's space (normalised features (B, N, D)) with a
:class:`KnownFrames` payload: the known values and a (B, N) mask.

* ``vanilla``: the x0 prediction's known frames are replaced by the known values.
* ``repaint``: vanilla with RePaint's resampling step list
  (:func:`mofusion.diffusion.samplers.repaint.repaint_steps`, jump length and repeat count).
* ``delta``: the paper's delta in-painting (eq. delta): the prediction plus the interpolation of
  the known frames minus the interpolation of the prediction sampled at the known frames,
  ``x_hat = x_tilde + I(x_known) - I(x_tilde)``. ``I`` interpolates, frame by frame, between the
  nearest known frames before and after (frames before the first or after the last known frame
  hold it): lerp on denormalised non-rotation features, slerp on rotations, where the correction is
  multiplicative: ``R_hat = I(R_known) I(R_tilde)^-1 R_tilde``. At known frames ``x_hat`` is the
  known value, and the correction fades linearly across a gap, so the gap's borders stay
  continuous instead of jumping as vanilla replacement can. It is applied to the x0 prediction at
  every step.

``step0=True`` is the fine-tuned layout ``[x0; x_t; x0]``: known tokens enter the model clean, with
step 0, at every call. ``step0=False`` is classical in-painting for a model that never saw step 0:
the known tokens of the next x are the known values noised to the next step.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from mofusion.configs import InbetweenConfig
from mofusion.diffusion.samplers.base import Sampler, SamplerHooks, StepContext
from mofusion.diffusion.samplers.repaint import repaint_steps
from mofusion.geometry import matrix_slerp, matrix_to_6d, sixd_to_matrix


@dataclass
class KnownFrames:
    """Known values in the sampler's space: ``values`` (B, N, D) and ``mask`` (True = known), either per
    frame (B, N) or per feature (B, N, D) (body-part editing: some joints of some frames)."""

    values: torch.Tensor
    mask: torch.Tensor

    def __post_init__(self):
        if self.mask.shape not in (self.values.shape[:2], self.values.shape):
            raise ValueError(f"KnownFrames: values {tuple(self.values.shape)} and mask {tuple(self.mask.shape)} "
                             "disagree: the mask is (B, N) per frame or (B, N, D) per feature")
        self.mask = self.mask.bool()

    @property
    def per_feature(self) -> bool:
        return self.mask.dim() == 3

    @property
    def features(self) -> torch.Tensor:
        """(B, N, D) bool: the known features (a per-frame mask broadcast)."""
        return self.mask if self.per_feature else self.mask[..., None].expand_as(self.values)

    @property
    def frames(self) -> torch.Tensor:
        """(B, N) bool: frames whose every feature is known (those may enter the model at step 0)."""
        return self.mask.all(-1) if self.per_feature else self.mask


@dataclass
class FeatureLayout:
    """What delta in-painting needs about the sampler's features: the rotation slice (6D per joint)
    and the normaliser, so that interpolation happens on denormalised values."""

    rotations: slice
    mean: torch.Tensor
    std: torch.Tensor
    #: feature slices delta in-painting leaves as predicted (e.g. velocities whose known values are unknowable)
    keep: tuple = ()


def bracket(mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """For each frame, the nearest known frame at or before it, at or after it, and the weight.

    mask (B, N) bool -> (prev (B, N) long, next (B, N) long, w (B, N) float) with
    ``I(v)_i = (1 - w_i) v_prev + w_i v_next``. Frames before the first known frame use it on both
    sides (w = 0), as do frames after the last. Rows with no known frame give prev = next = 0.
    """
    B, N = mask.shape
    idx = torch.arange(N, device=mask.device).expand(B, N)
    prev = torch.where(mask, idx, torch.full_like(idx, -1)).cummax(1).values
    nxt = torch.where(mask, idx, torch.full_like(idx, N)).flip(1).cummin(1).values.flip(1)
    prev_missing, next_missing = prev < 0, nxt >= N
    prev = torch.where(prev_missing, nxt, prev)
    nxt = torch.where(next_missing, prev, nxt)
    prev, nxt = prev.clamp(0, N - 1), nxt.clamp(0, N - 1)
    span = (nxt - prev).clamp_min(1)
    w = torch.where(nxt > prev, (idx - prev).float() / span.float(), torch.zeros(B, N, device=mask.device))
    return prev, nxt, w


def _gather(x: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    return torch.gather(x, 1, index.view(*index.shape, *([1] * (x.dim() - 2))).expand(*index.shape, *x.shape[2:]))


def interpolate_known(x: torch.Tensor, mask: torch.Tensor, layout: FeatureLayout) -> tuple[torch.Tensor, torch.Tensor]:
    """``I(x)``: (denormalised non-rotation features (B, N, D), rotation matrices (B, N, J, 3, 3)),
    interpolated from x's values at the known frames (lerp and slerp)."""
    prev, nxt, w = bracket(mask)
    raw = x * layout.std + layout.mean
    a, b = _gather(raw, prev), _gather(raw, nxt)
    lin = a + (b - a) * w[..., None]
    B, N = mask.shape
    rot = layout.rotations
    Ra = sixd_to_matrix(a[..., rot].reshape(B, N, -1, 6).double())
    Rb = sixd_to_matrix(b[..., rot].reshape(B, N, -1, 6).double())
    R = matrix_slerp(Ra, Rb, w[..., None].double())
    return lin, R


def delta_correct(pred: torch.Tensor, known: KnownFrames, layout: FeatureLayout, known_interp=None) -> torch.Tensor:
    """Delta in-painting of one x0 prediction (B, N, D), normalised in and out (see the module docstring).
    ``known_interp``: :func:`interpolate_known` of the known values, which a sampler's every step shares."""
    lin_k, R_k = known_interp if known_interp is not None else interpolate_known(known.values, known.mask, layout)
    lin_p, R_p = interpolate_known(pred, known.mask, layout)
    raw = pred * layout.std + layout.mean
    out = raw + (lin_k - lin_p)
    B, N = known.mask.shape
    rot = layout.rotations
    R_pred = sixd_to_matrix(raw[..., rot].reshape(B, N, -1, 6).double())
    R_hat = R_k @ R_p.transpose(-1, -2) @ R_pred
    out[..., rot] = matrix_to_6d(R_hat).reshape(B, N, -1).to(out.dtype)
    has = known.mask.any(1)[:, None, None]
    out = (out - layout.mean) / layout.std
    out = torch.where(known.mask[..., None], known.values, out)  # exact at known frames (float round-off)
    for sl in layout.keep:
        out[..., sl] = pred[..., sl]
    return torch.where(has, out, pred)


class VanillaInpainting(SamplerHooks):
    """Known frames replace the x0 prediction's; with ``step0`` they enter the model clean at step 0."""

    def __init__(self, known: KnownFrames, step0: bool = True, schedule=None, generator: torch.Generator | None = None):
        self.known, self.step0 = known, step0
        if not step0 and schedule is None:
            raise ValueError("in-painting with step0=False noises the known frames: pass the schedule")
        self.schedule, self.generator = schedule, generator

    def correct(self, x0: torch.Tensor) -> torch.Tensor:
        return torch.where(self.known.features, self.known.values.to(x0), x0)

    def before_model(self, ctx: StepContext, x_t, t, cond):
        if self.step0:  # only wholly known frames can enter clean: a token has one step
            t = torch.where(self.known.frames, torch.zeros_like(t), t)
        return t, cond

    def after_model(self, ctx: StepContext, x_t, x0, transition):
        x0 = self.correct(x0)
        nxt = transition(x0)
        m = self.known.features
        if (self.step0 and not self.known.per_feature) or ctx.s == 0:
            return x0, torch.where(m, self.known.values.to(nxt), nxt)
        if self.step0:  # wholly known frames clean, partly known ones noised to the next step
            m_clean = self.known.frames[..., None].expand_as(m)
            nxt = torch.where(m_clean, self.known.values.to(nxt), nxt)
            m = m & ~m_clean
        s = torch.full(self.known.values.shape[:2], ctx.s, dtype=torch.long, device=nxt.device)
        noise = torch.randn(nxt.shape, generator=self.generator, device=self.generator.device if self.generator
                            else nxt.device, dtype=nxt.dtype).to(nxt.device)
        return x0, torch.where(m, self.schedule.q_sample(self.known.values.to(nxt), s, noise), nxt)

    def start(self, noise: torch.Tensor) -> torch.Tensor:
        """x_T: noise, with the known tokens clean when they enter at step 0."""
        if not self.step0:
            return noise
        return torch.where(self.known.frames[..., None], self.known.values.to(noise), noise)


class DeltaInpainting(VanillaInpainting):
    """Delta in-painting (eq. delta) on every x0 prediction; needs the features' :class:`FeatureLayout`."""

    def __init__(self, known: KnownFrames, layout: FeatureLayout, **kw):
        super().__init__(known, **kw)
        self.layout = FeatureLayout(layout.rotations, layout.mean.to(known.values), layout.std.to(known.values),
                                    layout.keep)
        # per feature (body-part editing): the features known at every frame are copied; the others must share
        # one pattern of known frames, across which delta interpolates their offsets (the edited range's borders)
        self.whole, self.frame_known = None, known
        if known.per_feature:
            whole = known.mask.all(1, keepdim=True)  # (B, 1, D): features known at every frame
            partial = ~whole.expand_as(known.mask)
            pattern = torch.where(partial, known.mask, True).all(-1)  # (B, N): frames where every feature is known
            if bool((known.mask != (whole | pattern[..., None])).any()):
                raise ValueError("delta in-painting with a per-feature mask needs the edited features to share one "
                                 "range of frames (as body-part editing's masks do); use vanilla or repaint")
            self.whole, self.frame_known = whole, KnownFrames(known.values, pattern)
        # the known frames' interpolation is the same at every step: computed once per chain
        self.known_interp = interpolate_known(self.known.values, self.frame_known.mask, self.layout)

    def correct(self, x0: torch.Tensor) -> torch.Tensor:
        out = delta_correct(x0, self.frame_known, self.layout, self.known_interp).to(x0.dtype)
        if self.whole is not None:
            out = torch.where(self.whole, self.known.values.to(out), out)
        return out


POSTPROCESSORS = ("vanilla", "repaint", "delta")


@torch.no_grad()
def inpaint(model, sampler: Sampler, known: KnownFrames, postprocessor: str = "delta", layout: FeatureLayout | None = None,
            cond=None, step0: bool = True, repaint_jump: int = InbetweenConfig.repaint_jump,
            repaint_repeats: int = InbetweenConfig.repaint_repeats, generator: torch.Generator | None = None,
            strength: float = 1.0, init: torch.Tensor | None = None) -> torch.Tensor:
    """Fill the unknown frames: x (B, N, D) in the sampler's space, known frames equal to ``known.values``.

    ``model(x_t, t (B, N), cond) -> x0``; ``sampler`` fixes the chain (e.g. respaced, 50 steps);
    ``postprocessor``: vanilla, repaint (the sampler's chain with RePaint's jumps) or delta.
    RePaint's jump and repeats default to :class:`~mofusion.configs.InbetweenConfig`'s.

    ``strength`` < 1 starts the chain part-way down from a guess instead of pure noise (SDEdit, Meng et al.
    2022; diffusers' img2img ``strength``): ``init`` (B, N, D), in the sampler's space, is noised to
    ``t0 = round(strength T)`` and only the chain's steps at or below ``t0`` run, so the model calls fall
    with the strength (10 steps at strength 0.5 make 5 calls). ``strength=1`` is the plain chain.
    """
    if postprocessor not in POSTPROCESSORS:
        raise ValueError(f"unknown in-painting post-processor {postprocessor!r}; valid: {list(POSTPROCESSORS)}")
    if not 0.0 < strength <= 1.0:
        raise ValueError(f"in-painting strength must lie in (0, 1], got {strength}")
    if strength < 1.0 and (init is None or tuple(init.shape) != tuple(known.values.shape)):
        raise ValueError(f"in-painting with strength {strength} < 1 starts from a guess: pass init shaped like the "
                         f"known values {tuple(known.values.shape)}")
    kw = dict(step0=step0, schedule=sampler.schedule, generator=generator)
    if postprocessor == "delta":
        if layout is None:
            raise ValueError("delta in-painting needs the feature layout (rotation slice and normaliser)")
        hooks: VanillaInpainting = DeltaInpainting(known, layout, **kw)
    else:
        hooks = VanillaInpainting(known, **kw)
    steps = sampler.default_steps()
    t0 = sampler.schedule.T
    if strength < 1.0:
        t0 = max(1, round(strength * sampler.schedule.T))
        steps = [s for s in steps if s <= t0] or [t0]
        t0 = steps[0]  # the guess is noised to the first step the chain runs
    if postprocessor == "repaint":
        steps = repaint_steps(steps, repaint_jump, repaint_repeats)
    shape = tuple(known.values.shape)
    dev = known.values.device
    gdev = generator.device if generator is not None else dev
    noise = torch.randn(shape, generator=generator, device=gdev, dtype=known.values.dtype).to(dev)
    if strength < 1.0:
        t_init = torch.full(shape[:2], t0, dtype=torch.long, device=dev)
        noise = sampler.schedule.q_sample(init.to(noise), t_init, noise)
    x_T = hooks.start(noise)
    return sampler.sample(model, shape, steps=steps, cond=cond, hooks=hooks, generator=generator, x_T=x_T,
                          device=dev, dtype=known.values.dtype)
