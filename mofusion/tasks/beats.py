"""Beat refinement: a sampled dance retimed so that its pauses fall on the music's beats.

The Beat Alignment Score reads a dance's kinematic beats, the local minima of its mean joint speed
smoothed by a Gaussian (:func:`mofusion.metrics.dance.kinematic_beats`). The learned music conditioning
puts them near the beats only in part (benchmarks/README.md, stops 26-34). This post-process moves them
there the way an animator retimes keys: a monotonic time warp of each sample, output frame n showing the
sample at time tau_n (frames; Catmull-Rom between the sample's frames), tau_0 = 0 and tau_{N-1} = N - 1,
so the clip's length and its first and last frames are the sample's, and every other frame is the sample
interpolated at some time; only the playback rate tau_{n+1} - tau_n varies. Slowing down at a beat and
speeding up between beats makes a pause there.

The warp's log-rates are found by Adam on a hinge on the smoothed speed's slope (:func:`slope_signs`): between
each two consecutive music beats it must rise over the first half of the interval and fall over the second,
by a margin that is a share of the dance's mean speed; before the first beat it must fall into it and after
the last rise out of it. Where every slope meets its sign, the smoothed speed has a minimum at each beat
(within a frame) and no other, up to one free slope at each interval's peak. Two penalties keep the
retiming mild: the squared log-rate and the squared change of the log-rate from frame to frame, each summed
over the frames like the hinge over the slopes, so the balance does not depend on the clip's length. The
fit blends FK positions and the output blends the features, so a sample whose objective ends no lower is
returned as sampled.

A first version moved the poses instead (Adam on the 6D rotations and the root with a prior on the FK
positions, like :func:`mofusion.tasks.ik.refine`): its BAS was as high, but it raised the speed between
beats with jitter, and FID_k grew a hundredfold (benchmarks/README.md, stop 35). A warp adds no pose.

The speed is measured as the metric measures it: FK positions linearly resampled to 30 fps
(:func:`resample_taps`, the benchmark's :func:`mofusion.evaluation.resample.upsample`), central
differences (``np.gradient``), a Gaussian of 5 frames at 30 fps (``scipy.ndimage.gaussian_filter1d``, mode
``reflect``, truncated at 4 sigma). **The objective is the metric's own definition of a kinematic beat**, so
a refined dance's BAS measures the refinement as much as the model: the benchmark reports refined rows
beside the model's own, and the unconditioned model refined too. The beats are the song's own (librosa's,
:func:`mofusion.formats.music.beat_times`), never a synthetic song's true ones. A sample with fewer than two
beats is left as sampled.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch

from mofusion.geometry import sixd_to_matrix
from mofusion.motion.features import FeatureSpec, decode, encode
from mofusion.skeleton.kinematics import forward_kinematics
from mofusion.skeleton.skeleton import Skeleton


@dataclass(frozen=True)
class BeatRefineConfig:
    """``iters`` Adam steps of learning rate ``lr`` on the warp's log-rates; ``rate_weight`` times their
    squares and ``smooth_weight`` times the squares of their change between frames, summed over the frames;
    ``margin``: the slope each half-interval must reach, as a share of the dance's mean speed per 0.1 s; the
    speed is measured at ``fps`` (the metric's 30) and smoothed by a Gaussian of ``smooth_s`` seconds (the
    metric's 5 frames at 30 fps). ``rate_weight``, ``smooth_weight``, ``margin`` and ``iters`` were chosen on
    validation songs (``benchmarks/beat_refine.py``; benchmarks/README.md, stops 35 and 38: at 400 steps the
    fit had not converged, 1,000 and 2,000 score the same); ``lr`` was set while the method was developed on
    the shared songs, and not swept."""

    iters: int = 1000
    lr: float = 0.05
    rate_weight: float = 0.001
    smooth_weight: float = 0.001
    margin: float = 0.01
    fps: float = 30.0
    smooth_s: float = 5 / 30.0

    def __post_init__(self):
        if (self.iters < 0 or not self.lr > 0 or self.rate_weight < 0 or self.smooth_weight < 0 or self.margin < 0
                or not self.fps > 0 or self.smooth_s < 0):
            raise ValueError(f"{self}: iters, rate_weight, smooth_weight, margin and smooth_s >= 0; lr and fps > 0")


@dataclass
class BeatRefinement:
    """The retimed features (B, N, D) (every slice re-encoded from the retimed motion); ``time`` (B, N): the
    sample's time (frames) each output frame shows (:attr:`rate` its steps, 1 where as sampled); each
    sample's mean FK joint displacement from the sample (B,) metres; the hinge objective before and after
    (B,)."""

    features: torch.Tensor
    time: torch.Tensor
    displacement: torch.Tensor
    hinge_before: torch.Tensor
    hinge_after: torch.Tensor

    @property
    def rate(self) -> torch.Tensor:
        """(B, N - 1) the playback rate between output frames: the step of :attr:`time`."""
        return torch.diff(self.time, dim=1)


def resample_taps(frames: int, fps_in: float, fps_out: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The two taps of linear resampling along time, frames while inside the input's span (the benchmark's
    :func:`mofusion.evaluation.resample.upsample`): output frame m is ``(1 - a_m) x[i0_m] + a_m x[i1_m]``."""
    M = int(np.floor((frames - 1) / fps_in * fps_out + 1e-9)) + 1
    t = np.arange(M) * fps_in / fps_out
    i0 = np.clip(np.floor(t).astype(int), 0, frames - 1)
    i1 = np.clip(i0 + 1, 0, frames - 1)
    return torch.from_numpy(i0), torch.from_numpy(i1), torch.from_numpy(t - i0)


def resample(x: torch.Tensor, taps: tuple[torch.Tensor, torch.Tensor, torch.Tensor]) -> torch.Tensor:
    """(B, N, ...) -> (B, M, ...) through :func:`resample_taps` (two gathers: a whole song stays cheap)."""
    i0, i1, a = taps
    a = a.to(x.device, x.dtype).reshape(1, -1, *([1] * (x.dim() - 2)))
    return x[:, i0.to(x.device)] * (1 - a) + x[:, i1.to(x.device)] * a


def gaussian_smooth(v: torch.Tensor, sigma: float) -> torch.Tensor:
    """(B, M) smoothed along M by a Gaussian of ``sigma`` frames, as ``scipy.ndimage.gaussian_filter1d``
    (mode ``reflect``: the edge sample repeated, ``d c b a | a b c d``; truncated at 4 sigma)."""
    if sigma <= 0:
        return v
    r = int(4.0 * sigma + 0.5)
    x = torch.arange(-r, r + 1, dtype=v.dtype, device=v.device)
    k = torch.exp(-0.5 * (x / sigma) ** 2)
    k = k / k.sum()
    M = v.shape[1]
    idx = torch.arange(-r, M + r, device=v.device)
    # reflect about the edges: -1 -> 0, -2 -> 1, M -> M - 1, ... (periodic in 2M, as scipy's for r > M)
    idx = torch.remainder(idx, 2 * M)
    idx = torch.where(idx >= M, 2 * M - 1 - idx, idx)
    return torch.nn.functional.conv1d(v[:, idx][:, None], k.flip(0)[None, None])[:, 0]


def mean_joint_speed(P: torch.Tensor) -> torch.Tensor:
    """(B, M, J, 3) positions -> (B, M) mean joint speed per frame (units per frame), central differences
    inside and one-sided at the ends (``np.gradient``), to 1e-9."""
    if P.shape[1] < 2:
        return P.new_zeros(P.shape[:2])
    inner = (P[:, 2:] - P[:, :-2]) / 2
    g = torch.cat([P[:, 1:2] - P[:, :1], inner, P[:, -1:] - P[:, -2:-1]], 1)
    # sqrt(|v|^2 + 1e-18) for |v|: a still joint's gradient is then ~0, not the direction of a rounding error
    # (which differs between a batch and its samples alone); the value moves by at most 1e-9 a frame
    return ((g ** 2).sum(-1) + 1e-18).sqrt().mean(-1)


def slope_signs(beats: np.ndarray, frames: int, fps: float) -> torch.Tensor:
    """(frames - 1,) float: +1 where the speed between frames n and n + 1 should rise (the first half of an
    interval between consecutive ``beats`` (s)), -1 where it should fall (the second half), 0 where the
    slope sits within half a frame of an interval's middle (at most one slope an interval, at its peak).
    The first beat's interval is also mirrored before it and the last one's after it, their halves at the
    beat only, so the speed falls into the first beat and rises out of the last; fewer than two beats give
    no sign."""
    s = np.zeros(max(frames - 1, 0))
    f = np.sort(np.asarray(beats, dtype=np.float64)) * fps
    if len(f) < 2:
        return torch.from_numpy(s)
    f = np.concatenate([[2 * f[0] - f[1]], f, [2 * f[-1] - f[-2]]])
    c = np.arange(len(s)) + 0.5  # the slope between frames n and n + 1 sits at n + 0.5
    k = np.searchsorted(f, c, side="right") - 1  # its interval: f[k] <= c < f[k + 1]
    inside = (k >= 0) & (k <= len(f) - 2)
    k = np.clip(k, 0, len(f) - 2)
    mid = 0.5 * (f[k] + f[k + 1])
    # the mirrored intervals (the first and the last) sign only their half at the real beat: no pause at a
    # beat that is not there
    s[inside & (c <= mid - 0.5) & (k != 0)] = 1.0
    s[inside & (c >= mid + 0.5) & (k != len(f) - 2)] = -1.0
    return torch.from_numpy(s)


def _positions(rot6: torch.Tensor, root: torch.Tensor, offsets: torch.Tensor, parents: Sequence[int]) -> torch.Tensor:
    B, N, J = rot6.shape[:3]
    trans = offsets.expand(B, N, J, 3).clone()
    trans[:, :, 0] = root
    return forward_kinematics(sixd_to_matrix(rot6), trans, parents)[1]


def _hinge(P: torch.Tensor, taps, S: torch.Tensor, cfg: BeatRefineConfig, detach_scale: bool = True) -> torch.Tensor:
    """(B,) the slope hinge of positions P (B, N, J, 3) at the analysis rate, summed over the slopes, in units
    of the mean speed. ``detach_scale=False`` lets the gradient see the mean speed too, so that the hinge does
    not change when the whole dance goes faster or slower (a warp barely changes it; a denoiser could)."""
    speed = gaussian_smooth(mean_joint_speed(resample(P, taps)), cfg.smooth_s * cfg.fps)
    scale = speed.mean(1, keepdim=True).clamp_min(1e-6)
    if detach_scale:
        scale = scale.detach()
    margin = cfg.margin * scale / (0.1 * cfg.fps)  # a share of the mean speed over 0.1 s
    slope = speed[:, 1:] - speed[:, :-1]
    return (torch.relu(margin - S * slope) * (S != 0)).sum(1) / scale[:, 0]


def beat_hinge(features: torch.Tensor, skeleton: Skeleton, fps: float, beats: torch.Tensor,
               mask: torch.Tensor | None = None, cfg: BeatRefineConfig = BeatRefineConfig(),
               root_relative: bool = False) -> torch.Tensor:
    """The refinement's slope hinge as a differentiable training term: (B,) per window, the mean over its
    signed slopes (in units of its mean speed, so a window's length and a dance's pace do not weigh it). The
    mean speed is in the gradient too: the term is the same for a dance and the same dance played faster, so
    it cannot be lowered by dancing faster, only by pausing on the beats.

    ``features`` (B, N, D) denormalised features on ``skeleton`` at ``fps`` (gradients flow to them);
    ``beats`` (B, N) bool, the music's beat column on the same frames (the training windows' own librosa
    column, frame-aligned); ``mask`` (B, N) bool, valid frames from the first (None: all): a window is
    measured on its valid frames alone, so padding changes nothing. A window with fewer than two beats
    scores 0. The speed is measured as the metric and :func:`beat_refine` measure it (30 fps FK positions, a
    Gaussian of ``cfg.smooth_s``); the margin is ``cfg.margin``. ``root_relative``: the joints' speed about the
    root's position, so that moving the whole body across the floor does not lower the term (a fine-tuning on
    world speed learnt to travel 2-5 times as far; benchmarks/README.md, stop 40)."""
    spec = FeatureSpec.for_skeleton(skeleton)
    B, N, D = features.shape
    if D != spec.dim:
        raise ValueError(f"features have D={D}, skeleton {skeleton.name!r} needs D={spec.dim}")
    if beats.shape != (B, N):
        raise ValueError(f"beats have shape {tuple(beats.shape)}; expected ({B}, {N})")
    lengths = torch.full((B,), N) if mask is None else mask.detach().bool().sum(1).cpu()
    on = beats.detach().bool().cpu()
    x = features.float()
    J = spec.num_joints
    offsets = torch.as_tensor(skeleton.offsets * skeleton.unit, dtype=x.dtype, device=x.device)
    index, values = [], []
    with torch.autocast(x.device.type, enabled=False):  # fp32 FK under bf16 training: the slopes are small
        for L in sorted(set(lengths.tolist())):  # one group per valid length (a training batch: one)
            rows = torch.nonzero(lengths == L).flatten()
            if L < 2:
                continue
            xs = x[rows.to(x.device), :L]
            P = _positions(xs[..., spec.rotations].reshape(len(rows), L, J, 6), xs[..., spec.root_position],
                           offsets, skeleton.parents)
            if root_relative:
                P = P - P[:, :, :1]
            taps = resample_taps(L, fps, cfg.fps)
            S = torch.stack([slope_signs(np.flatnonzero(on[b, :L].numpy()) / float(fps), len(taps[0]), cfg.fps)
                             for b in rows.tolist()]).to(x.device, x.dtype)
            index.append(rows.to(x.device))
            # the scale in the gradient: with it detached, a fine-tuning learnt to dance twice as fast
            # (benchmarks/README.md, stop 40)
            values.append(_hinge(P, taps, S, cfg, detach_scale=False) / (S != 0).sum(1).clamp_min(1).to(x.dtype))
    if not index:
        return x.new_zeros(B)
    return x.new_zeros(B).index_put((torch.cat(index),), torch.cat(values))


def warp_time(log_rate: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(B, N - 1) free log-rates -> (tau (B, N) frames from 0 to N - 1, rate (B, N - 1) summing to N - 1): the
    rates are a softmax scaled to the clip, so zeros give tau_n = n (the sample as it is)."""
    n = log_rate.shape[1]
    rate = torch.softmax(log_rate, 1) * n
    # the last frame is n exactly, with no gradient: a cumulative sum rounds to either side of it, and the
    # clamp to the clip would pass or stop its gradient by that rounding
    if n == 0:  # a one-frame clip: its only frame
        return log_rate.new_zeros(log_rate.shape[0], 1), rate
    ends = (torch.zeros_like(rate[:, :1]), torch.cumsum(rate, 1)[:, :-1], torch.full_like(rate[:, :1], float(n)))
    return torch.cat(ends, 1), rate


def warp(x: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
    """(B, N, ...) frames at times ``tau`` (B, M) in frames (clamped to the clip), by Catmull-Rom interpolation
    of the four nearest (the end frames repeated past the ends): exact on the frames, and with a derivative
    in ``tau`` continuous across them, so the warp's gradient at the identity, where every ``tau`` sits on a
    frame, does not depend on which side rounding puts it (a linear blend's does)."""
    N = x.shape[1]
    tau = tau.clamp(0, N - 1)
    i1 = tau.detach().floor().clamp(0, max(N - 2, 0)).long()
    a = (tau - i1).reshape(*tau.shape, *([1] * (x.dim() - 2))).to(x.dtype)

    def at(i):
        i = i.clamp(0, N - 1)
        return torch.gather(x, 1, i.reshape(*i.shape, *([1] * (x.dim() - 2))).expand(-1, -1, *x.shape[2:]))

    p0, p1, p2, p3 = at(i1 - 1), at(i1), at(i1 + 1), at(i1 + 2)
    return 0.5 * (2 * p1 + (p2 - p0) * a + (2 * p0 - 5 * p1 + 4 * p2 - p3) * a ** 2
                  + (3 * p1 - p0 - 3 * p2 + p3) * a ** 3)


def _objective_inputs(features: torch.Tensor, skeleton: Skeleton, fps: float, beats: Sequence[np.ndarray],
                      cfg: BeatRefineConfig):
    """fp64 CPU features, their FK positions, the resampling taps and the slope signs of each sample's beats."""
    spec = FeatureSpec.for_skeleton(skeleton)
    B, N, D = features.shape
    if D != spec.dim:
        raise ValueError(f"features have D={D}, skeleton {skeleton.name!r} needs D={spec.dim}")
    if len(beats) != B:
        raise ValueError(f"{len(beats)} beat lists for {B} samples")
    x = features.detach().to(torch.float64).cpu()
    J = spec.num_joints
    offsets = torch.as_tensor(skeleton.offsets * skeleton.unit, dtype=torch.float64)
    P = _positions(x[..., spec.rotations].reshape(B, N, J, 6), x[..., spec.root_position], offsets,
                   skeleton.parents)
    taps = resample_taps(N, fps, cfg.fps)
    S = torch.stack([slope_signs(b, len(taps[0]), cfg.fps) for b in beats])
    return x, P, taps, S


def beat_objective(features: torch.Tensor, skeleton: Skeleton, fps: float, beats: Sequence[np.ndarray],
                   cfg: BeatRefineConfig = BeatRefineConfig()) -> torch.Tensor:
    """(B,) float64: the refinement's objective of each sample as it is (:func:`beat_refine`'s
    ``hinge_before``), against ``beats[b]`` (s, from the window's first frame): the slope hinge summed over
    the signed slopes, in units of the sample's mean speed; 0 where fewer than two beats. Denormalised
    features (B, N, D) on ``skeleton`` at ``fps``; samples are independent."""
    _, P, taps, S = _objective_inputs(features, skeleton, fps, beats, cfg)
    with torch.no_grad():
        return _hinge(P, taps, S, cfg)


def positions_objective(positions: torch.Tensor, fps: float, beats: Sequence[np.ndarray],
                        cfg: BeatRefineConfig = BeatRefineConfig()) -> torch.Tensor:
    """:func:`beat_objective` of joint positions (B, M, J, 3) metres at ``fps`` (the benchmark's 30 fps
    dances: at the analysis rate the resampling is the identity, and linear upsampling is what
    :func:`beat_objective` applies to the model's frames, so both give the same value to rounding)."""
    P = torch.as_tensor(positions, dtype=torch.float64)
    if len(beats) != P.shape[0]:
        raise ValueError(f"{len(beats)} beat lists for {P.shape[0]} dances")
    taps = resample_taps(P.shape[1], fps, cfg.fps)
    S = torch.stack([slope_signs(b, len(taps[0]), cfg.fps) for b in beats])
    with torch.no_grad():
        return _hinge(P, taps, S, cfg)


@dataclass
class BeatSelection:
    """Best-of-K on the beats: ``index`` (B,) the chosen candidate of each dance, ``objective`` (B, K) each
    candidate's :func:`beat_objective`."""

    index: torch.Tensor
    objective: torch.Tensor

    def take(self, candidates: torch.Tensor) -> torch.Tensor:
        """(B, K, ...) -> (B, ...): each dance's chosen candidate."""
        return candidates[torch.arange(candidates.shape[0], device=candidates.device), self.index.to(candidates.device)]


def select_on_beats(candidates: torch.Tensor, skeleton: Skeleton, fps: float, beats: Sequence[np.ndarray],
                    cfg: BeatRefineConfig = BeatRefineConfig()) -> BeatSelection:
    """Of K sampled candidates (B, K, N, D) (denormalised features on ``skeleton`` at ``fps``) of each of B
    dances, the one whose pauses lie best on ``beats[b]`` (s): the lowest :func:`beat_objective` (ties: the
    first). Unlike :func:`beat_refine` nothing is moved: every chosen dance is one of the model's own
    samples, so it is as natural as the model's samples are; the choice reads the song's beats (librosa's),
    never a synthetic song's true ones. The objective is the metric's own definition of a kinematic beat, so
    a chosen dance's BAS measures the choice as much as the model: the benchmark scores the unconditioned
    model's best of K too. Dances with fewer than two beats keep their first candidate."""
    B, K, N, D = candidates.shape
    if len(beats) != B:
        raise ValueError(f"{len(beats)} beat lists for {B} dances")
    obj = beat_objective(candidates.reshape(B * K, N, D), skeleton, fps, [b for b in beats for _ in range(K)], cfg)
    obj = obj.reshape(B, K)
    return BeatSelection(obj.argmin(1), obj)  # argmin returns the first of equal minima (torch's docs)


def beat_refine(features: torch.Tensor, skeleton: Skeleton, fps: float, beats: Sequence[np.ndarray],
                cfg: BeatRefineConfig = BeatRefineConfig()) -> BeatRefinement:
    """Retime denormalised features (B, N, D) on ``skeleton`` at ``fps``, sample b towards ``beats[b]`` (s,
    from the window's first frame). Samples are independent (batched equals one at a time)."""
    spec = FeatureSpec.for_skeleton(skeleton)
    x, P0, taps, S = _objective_inputs(features, skeleton, fps, beats, cfg)
    B, N, _ = x.shape
    J = spec.num_joints
    offsets = torch.as_tensor(skeleton.offsets * skeleton.unit, dtype=torch.float64)
    with torch.no_grad():
        before = _hinge(P0, taps, S, cfg)
    u = torch.zeros(B, max(N - 1, 0), dtype=torch.float64)
    active = (S != 0).any(1) & (cfg.iters > 0 and N > 2)  # the samples that are retimed
    if bool(active.any()):
        u.requires_grad_(True)
        opt = torch.optim.Adam([u], lr=cfg.lr)
        with torch.enable_grad():
            for _ in range(cfg.iters):
                tau, rate = warp_time(u)
                lr_ = rate.log()
                # every term a sum of local terms, so each log-rate meets the same balance whatever the clip's
                # length; and a sum over samples: each sample's gradient is its own (Adam is elementwise)
                loss = (_hinge(warp(P0, tau), taps, S, cfg) + cfg.rate_weight * (lr_ ** 2).sum(1)
                        + cfg.smooth_weight * ((lr_[:, 1:] - lr_[:, :-1]) ** 2).sum(1)).sum()
                opt.zero_grad()
                loss.backward()
                opt.step()
        u = u.detach()

    def apply(u, active):
        tau, _ = warp_time(torch.where(active[:, None], u, torch.zeros_like(u)))
        y = warp(x, tau)  # the features between frames, the 6D rotations re-orthonormalised by decode
        out = torch.stack([encode(decode(y[b], skeleton, fps)).to(torch.float64) if active[b] else x[b]
                           for b in range(B)])
        P = _positions(out[..., spec.rotations].reshape(B, N, J, 6), out[..., spec.root_position], offsets,
                       skeleton.parents)
        return out, tau, P

    with torch.no_grad():
        out, tau, P = apply(u, active)
        after = _hinge(P, taps, S, cfg)
        # the fit blends FK positions, the output the features: a sample that ends no better is kept as sampled
        worse = active & (after > before)
        if bool(worse.any()):
            out, tau, P = apply(u, active & ~worse)
            after = torch.where(worse, before, after)
        disp = (P - P0).norm(dim=-1).mean((1, 2))
    return BeatRefinement(out.to(features.dtype).to(features.device), tau, disp, before, after)
