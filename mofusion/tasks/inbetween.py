"""In-betweening on features: the [x0^(a); x_t^(b); x0^(c)] layout, and what keeps train and test alike.

A window is ``context`` known frames, a gap of ``n`` frames to fill, and ``target`` known keyframes
(the protocol: 10 frames, n in 5..45, one keyframe). Two rules apply to training and inference alike:

* **Facing.** Each window is moved so that the last context frame's root is at the origin of the
  floor and faces +X (heading from hips and shoulders, :meth:`Skeleton.forward`), using known frames
  only; the result is moved back afterwards. Only the root position and the root's global rotation
  change: the other slices are heading-invariant.
* **Unknowable features.** A frame's root velocity is a forward difference to the next frame, so a
  known frame whose next frame is unknown (the last context frame, the last keyframe) would carry a
  piece of the gap. Those velocities are set to the normaliser's mean (0 normalised) in the known
  values the model is given.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from mofusion.geometry import matrix_to_6d, sixd_to_matrix
from mofusion.motion.features import FeatureSpec, yaw_matrix
from mofusion.skeleton.kinematics import forward_kinematics
from mofusion.skeleton.skeleton import Skeleton


@dataclass
class InbetweenLayout:
    """``context`` known frames, a gap of ``min_gap``..``max_gap`` frames (drawn per batch in training),
    ``target_frames`` known keyframes after it."""

    context: int = 10
    min_gap: int = 5
    max_gap: int = 45
    target_frames: int = 1

    def __post_init__(self):
        if not (1 <= self.context and 1 <= self.min_gap <= self.max_gap and self.target_frames >= 1):
            raise ValueError(f"bad in-betweening layout {self}")

    @property
    def max_frames(self) -> int:
        return self.context + self.max_gap + self.target_frames


def known_mask(batch: int, context: int, gap: int, target: int, device=None) -> torch.Tensor:
    """(B, context + gap + target) bool: True on the context and the keyframes."""
    m = torch.ones(batch, context + gap + target, dtype=torch.bool, device=device)
    m[:, context: context + gap] = False
    return m


def parse_keep(spec: str, num_frames: int) -> torch.Tensor:
    """``"0-9,40"`` -> (num_frames,) bool mask of kept frames (inclusive ranges, 0-based)."""
    keep = torch.zeros(num_frames, dtype=torch.bool)
    for part in [p.strip() for p in spec.split(",") if p.strip()]:
        try:
            if "-" in part:
                a, b = (int(v) for v in part.split("-", 1))
            else:
                a = b = int(part)
        except ValueError:
            raise ValueError(f"--keep {spec!r}: {part!r} is not a frame or a range a-b") from None
        if a > b:
            raise ValueError(f"--keep {spec!r}: {part!r} is a reversed range (write {b}-{a})")
        if not (0 <= a <= b < num_frames):
            raise ValueError(f"--keep {spec!r}: {part!r} is outside frames 0-{num_frames - 1}")
        keep[a: b + 1] = True
    if not bool(keep.any()):
        raise ValueError(f"--keep {spec!r} keeps no frame")
    return keep


def blank_unknowable(x: torch.Tensor, known: torch.Tensor, spec: FeatureSpec) -> torch.Tensor:
    """Normalised features (B, N, D): zero the root velocity of known frames whose next frame is unknown
    (or past the end), which would otherwise carry part of the gap."""
    nxt = torch.cat([known[:, 1:], torch.zeros_like(known[:, :1])], 1)
    blank = known & ~nxt
    out = x.clone()
    v = out[..., spec.root_velocity]
    out[..., spec.root_velocity] = torch.where(blank[..., None], torch.zeros_like(v), v)
    return out


def global_positions(raw: torch.Tensor, skeleton: Skeleton) -> torch.Tensor:
    """Denormalised features (..., N, D) -> global joint positions (..., N, J, 3) in metres, by FK with
    the skeleton's offsets (metres) and the root position slice."""
    spec = FeatureSpec(skeleton.num_joints)
    lead = raw.shape[:-1]
    R = sixd_to_matrix(raw[..., spec.rotations].reshape(*lead, skeleton.num_joints, 6))
    off = torch.as_tensor(skeleton.offsets * skeleton.unit, dtype=raw.dtype, device=raw.device)
    trans = off.expand(*lead, skeleton.num_joints, 3).clone()
    trans[..., 0, :] = raw[..., spec.root_position]
    return forward_kinematics(R, trans, skeleton.parents)[1]


@dataclass
class Facing:
    """The move applied by :func:`face_frame`: yaw angle (B,) and floor offset (B, 3), to undo it."""

    yaw: torch.Tensor
    offset: torch.Tensor


def _apply(raw: torch.Tensor, spec: FeatureSpec, R: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
    out = raw.clone()
    root = raw[..., spec.root_position] - shift[:, None]
    out[..., spec.root_position] = torch.einsum("bij,bnj->bni", R, root)
    rot0 = sixd_to_matrix(raw[..., spec.rotations][..., :6])
    out[..., spec.rotations.start: spec.rotations.start + 6] = matrix_to_6d(R[:, None] @ rot0)
    return out


def face_frame(raw: torch.Tensor, skeleton: Skeleton, frame: int) -> tuple[torch.Tensor, Facing]:
    """Denormalised features (B, N, D): put ``frame``'s root at the floor origin, facing +X."""
    spec = FeatureSpec(skeleton.num_joints)
    P = global_positions(raw[:, frame: frame + 1].double(), skeleton)[:, 0]  # (B, J, 3)
    fwd = skeleton.forward(P)
    yaw = torch.atan2(-fwd[:, 2], fwd[:, 0])  # heading of fwd from +X, counterclockwise about +Y
    shift = raw[:, frame, spec.root_position].double().clone()
    shift[:, 1] = 0.0
    R = yaw_matrix(-yaw)
    out = _apply(raw.double(), spec, R, shift).to(raw.dtype)
    return out, Facing(yaw, shift)


def unface(raw: torch.Tensor, skeleton: Skeleton, facing: Facing) -> torch.Tensor:
    """Undo :func:`face_frame` on denormalised features (B, N, D)."""
    spec = FeatureSpec(skeleton.num_joints)
    R = yaw_matrix(facing.yaw)
    out = _apply(raw.double(), spec, R, torch.zeros_like(facing.offset))
    out[..., spec.root_position] += facing.offset[:, None]
    return out.to(raw.dtype)


@dataclass
class ZeroShotTask:
    """What :func:`mofusion.run.inbetween.fill_bvh` and the benchmark read of a task: the post-processor,
    the sampling steps and the chain's strength (1: from noise; below 1: from the known frames'
    interpolation noised part-way, see :class:`ZeroShotInbetween`)."""

    # delta, not vanilla: vanilla's rotations jump where the noised known frames meet the gap (L2P at n=30
    # twice delta's on validation, benchmarks/README.md)
    postprocessor: str = "delta"
    sample_steps: int = 50
    # chosen on the validation take 005 over 1, 0.6, 0.4, 0.2, 0.1 and 0.05 (benchmarks/README.md, zero-shot
    # in-betweening): the lowest strength scored best at every gap length; the model refines the slerp
    strength: float = 0.05
    #: samples drawn per window and averaged (:func:`mean_motion`): 1 is a sample; more estimate the posterior
    #: mean, the L2-optimal fill, at the cost of detail and of ``samples`` times the model calls
    samples: int = 1
    #: seconds over which the fill meets the kept motion continued at its own velocity at each gap's borders
    #: (:func:`meet_gap_borders`; 0 off): the edit's blend (``mofusion.tasks.edit.BLEND_S``), checked for
    #: in-betweening against 0.5 and 1 s on the validation take (benchmarks/README.md, stop 27)
    blend_s: float = 0.25


class ZeroShotInbetween:
    """In-betweening with a pretraining checkpoint that was never fine-tuned (the paper's zero-shot claim).

    A model of the paper's pretraining never saw clean tokens at step 0, so the known frames are in-painted
    the classical way: at every step of the respaced sampler (``steps`` model calls; ``steps >= T`` is the full ancestral
    chain) the x0 prediction's known frames are replaced and the next x's known frames are the known
    values noised to the next step (vanilla, ``step0=False``); ``delta`` corrects each x0 prediction by the
    paper's delta in-painting instead (the gap follows the interpolation of the known frames' offsets),
    which keeps the trajectory at the gap's borders. A model pretrained with ``diffusion.clean_spans`` > 0 has
    seen clean tokens at step 0, and gets its known frames that way at every step, as the fine-tuned stage
    does (``step0``). Inside a gap the pretrained model's absolute root
    positions drift by metres although its poses and root velocities are sound, so the gap's root (x, z)
    is re-integrated from its predicted velocities (:func:`integrated_gap_roots`). The same facing and blanking as the
    fine-tuned stage: the context's last frame faces +X at the origin; root velocities of known frames
    bordering the gap are unknowable and blanked. Exposes ``fill`` like
    :class:`~mofusion.stages.finetune_inbetween.InbetweenFinetuneModule`, on the pretraining's skeleton.

    ``strength`` < 1 starts the chain from the interpolation of the known frames (root and rotations lerped
    and slerped, the other features re-derived from them by FK) noised to ``round(strength T)``, and runs
    only the chain's steps below it (SDEdit, Meng et al. 2022): the model refines the interpolation, which
    is already close in a short gap, instead of drawing a whole new motion (:func:`interpolation_guess`).
    ``samples`` > 1 averages that many fills (:func:`mean_motion`). Every fill ends by meeting the kept motion
    continued at its own velocity over ``blend_s`` seconds at each gap's borders (:func:`meet_gap_borders`).
    The defaults (:class:`ZeroShotTask`: delta, strength 0.05, one sample, a 0.25 s blend) were chosen on
    validation."""

    def __init__(self, module, steps: int = 50, strength: float | None = None, samples: int = 1,
                 blend_s: float | None = None):
        strength = ZeroShotTask.strength if strength is None else strength
        if not 0.0 < float(strength) <= 1.0:
            raise ValueError(f"zero-shot in-betweening strength must lie in (0, 1], got {strength}")
        if int(samples) < 1:
            raise ValueError(f"zero-shot in-betweening averages at least 1 sample, got samples={samples}")
        self.module = module
        self.skeleton = module.skeleton
        self.spec = FeatureSpec(self.skeleton.num_joints)
        self.native_meta = {"fps": float(module.meta["fps"])}
        blend_s = ZeroShotTask.blend_s if blend_s is None else float(blend_s)
        if blend_s < 0:
            raise ValueError(f"zero-shot in-betweening's border blend lasts 0 s (off) or more, got {blend_s}")
        self.task = ZeroShotTask(sample_steps=int(steps), strength=float(strength), samples=int(samples),
                                 blend_s=blend_s)
        self.adapter = None
        #: whether the known frames enter clean at step 0: only a model pretrained with clean spans knows it
        self.step0 = float(module.diffusion_cfg.clean_spans) > 0

    @torch.no_grad()
    def fill(self, raw: torch.Tensor, known: torch.Tensor, postprocessor: str | None = None, steps: int | None = None,
             generator: torch.Generator | None = None, progress: bool = False) -> torch.Tensor:
        """Denormalised canonical features (B, N, D) with ``known`` (B, N) frames -> the same, gap filled: one
        sample, or the :func:`mean_motion` of ``task.samples`` drawn one after another from ``generator``
        (``progress`` is accepted for the interface; the zero-shot chain shows no bar)."""
        from mofusion.tasks.inpainting import FeatureLayout, KnownFrames, inpaint

        post = postprocessor or self.task.postprocessor
        if post not in ("vanilla", "delta"):
            raise ValueError(f"zero-shot in-betweening in-paints with vanilla or delta, not {post!r}")
        m = self.module
        fps = self.native_meta["fps"]
        dev = m.backbone.norm_mean.device
        raw, known = raw.to(dev).double(), known.to(dev).bool()
        first_gap = int((~known[0]).float().argmax()) if bool((~known[0]).any()) else known.shape[1]
        faced, facing = face_frame(raw, self.skeleton, max(first_gap - 1, 0))
        x = blank_unknowable(m.backbone.normalize(faced).float(), known, self.spec)
        net = m.eval_denoiser()
        fm = torch.ones(known.shape, dtype=torch.bool, device=dev)
        sampler = m._sampler(steps or self.task.sample_steps, "respaced")
        layout = FeatureLayout(self.spec.rotations, m.backbone.norm_mean.float(), m.backbone.norm_std.float(),
                               keep=(self.spec.root_velocity,))
        strength = self.task.strength
        # the window's preparation is the same for every draw: only the chains differ
        init = None
        if strength < 1.0:
            init = m.backbone.normalize(interpolation_guess(faced, known, self.skeleton, fps)).float()
        draws = []
        for _ in range(self.task.samples):
            out = inpaint(lambda x_t, t, c: net(x_t, t, fm, None), sampler, KnownFrames(x, known), post,
                          layout=layout, step0=self.step0, generator=generator, strength=strength, init=init)
            out = unface(m.backbone.denormalize(out).double(), self.skeleton, facing)
            draws.append(integrated_gap_roots(torch.where(known[..., None], raw, out), known, self.skeleton, fps))
        out = draws[0] if len(draws) == 1 else mean_motion(torch.stack(draws), known, self.skeleton, fps)
        return meet_gap_borders(out, known, self.skeleton, fps, self.task.blend_s)


def gap_spans(known: torch.Tensor) -> list[range]:
    """(N,) bool -> the runs of unknown frames, each a range of frame indices."""
    spans, f, N = [], 0, int(known.shape[0])
    k = known.tolist()
    while f < N:
        if k[f]:
            f += 1
            continue
        e = f
        while e < N and not k[e]:
            e += 1
        spans.append(range(f, e))
        f = e
    return spans


def meet_gap_borders(x: torch.Tensor, known: torch.Tensor, skeleton: Skeleton, fps: float, blend_s: float) -> torch.Tensor:
    """Denormalised features (B, N, D), filled, -> the same with each gap meeting the kept frames around it
    (:func:`mofusion.tasks.edit.meet_borders` on every joint and the trajectory): each gap's rotation and root
    offsets to the kept frames at its borders spread across it, and over ``blend_s`` seconds (at most half the
    gap) the fill blended with the kept motion continued at its own per-frame step, so the first frame into a
    gap moves as the kept frames did. ``blend_s`` = 0 leaves ``x`` as it is. Known frames keep their values."""
    if blend_s <= 0:
        return x
    from mofusion.motion.features import decode, encode
    from mofusion.tasks.edit import meet_borders

    joints = list(range(skeleton.num_joints))
    out = []
    for b in range(x.shape[0]):
        motion = decode(x[b].detach().cpu().double(), skeleton, fps)
        for span in gap_spans(known[b].cpu()):
            motion = meet_borders(motion, motion, joints, span, trajectory=True, blend_s=blend_s)
        out.append(encode(motion).to(x))
    return torch.where(known[..., None], x, torch.stack(out).to(x.device))


def mean_motion(draws: torch.Tensor, known: torch.Tensor, skeleton: Skeleton, fps: float) -> torch.Tensor:
    """Denormalised features of K fills (K, B, N, D) -> their mean motion (B, N, D): the root positions
    averaged, each joint's rotation the chordal L2 mean (the mean matrix projected onto SO(3) by SVD; Hartley
    et al. 2013, "Rotation averaging"), the joint positions and root velocities re-derived from that pose,
    and the known frames as the first draw holds them. Over many draws it estimates the posterior mean, which
    minimises the expected squared error (L2P, L2Q) but is smoother than any one sample."""
    from mofusion.motion.features import decode, encode

    spec = FeatureSpec(skeleton.num_joints)
    K, B, N, D = draws.shape
    M = sixd_to_matrix(draws[..., spec.rotations].reshape(K, B, N, skeleton.num_joints, 6).double()).mean(0)
    U, _, Vh = torch.linalg.svd(M)
    U[..., -1] *= torch.det(U @ Vh)[..., None]  # the nearest rotation, not a reflection
    mean = draws.double().mean(0)
    mean[..., spec.rotations] = matrix_to_6d(U @ Vh).reshape(B, N, -1)
    root = mean[..., spec.root_position].clone()
    out = torch.stack([encode(decode(m, skeleton, fps)).to(mean) for m in mean.cpu()]).to(mean.device)
    out[..., spec.root_position] = root
    return torch.where(known[..., None], draws[0].double(), out).to(draws.dtype)


def interpolation_guess(raw: torch.Tensor, known: torch.Tensor, skeleton: Skeleton, fps: float) -> torch.Tensor:
    """Denormalised features (B, N, D) -> the known frames' interpolation as features (B, N, D): each unknown
    frame's root position lerped and its rotations slerped between the nearest known frames before and after
    (held past the last), then decoded and encoded again, so its joint positions and root velocities are
    those of the interpolated pose (the lerped features would not agree with it). Known frames keep their
    values."""
    from mofusion.motion.features import decode, encode
    from mofusion.tasks.inpainting import FeatureLayout, interpolate_known

    spec = FeatureSpec(skeleton.num_joints)
    B, N, D = raw.shape
    zero, one = torch.zeros(D, dtype=raw.dtype, device=raw.device), torch.ones(D, dtype=raw.dtype, device=raw.device)
    lin, R = interpolate_known(raw, known, FeatureLayout(spec.rotations, zero, one))
    guess = lin.clone()
    guess[..., spec.rotations] = matrix_to_6d(R).reshape(B, N, -1).to(raw.dtype)
    out = torch.stack([encode(decode(g, skeleton, fps)).to(raw) for g in guess.cpu()]).to(raw.device)
    return torch.where(known[..., None], raw, out)


def integrated_gap_roots(x: torch.Tensor, known: torch.Tensor, skeleton: Skeleton, fps: float) -> torch.Tensor:
    """Denormalised features (B, N, D) whose unknown frames' root (x, z) is re-integrated from their root
    velocity features, from the last known frame before each gap (its heading from its joints), the drift
    to the first known frame after it spread linearly over the gap (a gap at the end is not closed)."""
    from mofusion.motion.features import decode, heading_angle, integrate_root

    spec = FeatureSpec(skeleton.num_joints)
    out = x.clone()
    B, N = known.shape
    for bi in range(B):
        for span in gap_spans(known[bi]):
            a, e = span.start - 1, span.stop  # the last known frame, the first after the gap
            if a < 0:  # a gap at the start has no kept frame to integrate from
                continue
            end = min(e, N - 1)
            seg = out[bi, a:end + 1].double()
            P = decode(seg[:1], skeleton, fps).positions()
            yaw0 = heading_angle(skeleton.forward(P))[0]
            tr = integrate_root(seg, spec, fps, yaw0)
            if e < N:  # close the loop on the next known frame
                miss = seg[-1, spec.root_position] - tr[-1]
                w = torch.linspace(0, 1, tr.shape[0], dtype=tr.dtype)[:, None]
                tr = tr + w * miss
            out[bi, a + 1:e, 0] = tr[1:e - a, 0].to(out.dtype)
            out[bi, a + 1:e, 2] = tr[1:e - a, 2].to(out.dtype)
    return out
