"""Body-part editing: re-synthesise some joints over some frames, keeping every other feature known.

The task drives the sampler through a per-feature mask (:class:`~mofusion.tasks.inpainting.KnownFrames`
with a (B, N, D) mask) and in-painting hooks; nothing in the sampler knows about body parts.

**Selections** are topology-group names of the skeleton (:func:`mofusion.skeleton.skeleton.topology_groups`:
``root``, ``left_leg``, ``right_leg``, ``spine``, ``left_arm``, ``right_arm``, ``head``), the unions
``upper_body`` (spine, arms, head) and ``lower_body`` (root, legs), ``trajectory`` (the root position
and root velocity block), or joint names. A joint's 6D rotation and its rotation-invariant position are
masked together; so are the positions of its descendants, which move with it (editing the spine moves
the arms in space, though their rotations stay known).

**In-painting** is zero-shot, for a pretrained model that never saw clean per-token steps: RePaint-style
(the known features noised to the current step and replaced at every step, ``step0=False``), with
``vanilla`` (a single pass), ``repaint`` (RePaint's resampling jumps, Lugmayr et al. 2022) or ``delta``
(the default: the paper's delta in-painting on the edited features, whose offsets to the clip at the
edited range's borders are interpolated across it; measured in benchmarks/README.md, "Zero-shot results").
"""

from __future__ import annotations

from typing import Sequence

import torch

from mofusion.errors import ConfigError
from mofusion.motion.features import FeatureSpec
from mofusion.skeleton.skeleton import GROUP_NAMES, Skeleton, topology_groups

#: selections that are unions of topology groups
UNIONS = {"upper_body": ("spine", "left_arm", "right_arm", "head"), "lower_body": ("root", "left_leg", "right_leg")}
TRAJECTORY = "trajectory"


def select_joints(skeleton: Skeleton, names: Sequence[str]) -> tuple[list[int], bool]:
    """Group or joint names -> (joint indices in tree order, whether the trajectory is selected). An
    unknown name is an error listing the valid ones for this skeleton."""
    groups = topology_groups(skeleton)
    joints: set[int] = set()
    trajectory = False
    for n in names:
        if n == TRAJECTORY:
            trajectory = True
        elif n in groups:
            joints.update(groups[n])
        elif n in UNIONS:
            for g in UNIONS[n]:
                joints.update(groups[g])
        elif n in skeleton.joint_names:
            joints.add(skeleton.joint_names.index(n))
        else:
            valid = [g for g in GROUP_NAMES if groups.get(g)] + list(UNIONS) + [TRAJECTORY]
            raise ConfigError(f"--joints {n!r}: not a part or joint of skeleton {skeleton.name!r}; parts: "
                              f"{', '.join(valid)}; joints: {', '.join(skeleton.joint_names)}")
    if not joints and not trajectory:
        raise ConfigError("--joints selects nothing: name a part or a joint")
    return sorted(joints), trajectory


def feature_mask(skeleton: Skeleton, joints: Sequence[int], trajectory: bool = False) -> torch.Tensor:
    """(D,) bool of the features the selection re-synthesises (True): each selected joint's rotation,
    its position and its descendants' positions, and the trajectory block when selected."""
    spec = FeatureSpec(skeleton.num_joints)
    m = torch.zeros(spec.dim, dtype=torch.bool)
    r0, p0 = spec.rotations.start, spec.positions.start
    moved: set[int] = set()
    for j in joints:
        m[r0 + 6 * j: r0 + 6 * j + 6] = True
        moved.update(skeleton.subtree(j))
    for j in moved:
        m[p0 + 3 * j: p0 + 3 * j + 3] = True
    if trajectory:
        m[spec.root_position] = True
        m[spec.root_velocity] = True
    return m


def edit_mask(frames: int, edit_frames: range, features: torch.Tensor) -> torch.Tensor:
    """(N, D) bool: True where the features are re-synthesised (the selected features in ``edit_frames``)."""
    out = torch.zeros(frames, features.numel(), dtype=torch.bool)
    idx = [f for f in edit_frames if 0 <= f < frames]
    if not idx:
        raise ConfigError(f"--frames {edit_frames.start}-{edit_frames.stop - 1}: no frame inside the clip's {frames}")
    out[idx] = features
    return out


@torch.no_grad()
def edit(module, x: torch.Tensor, resynth: torch.Tensor, steps: int | None = 50, postprocessor: str = "delta",
         text: str | None = None, guidance: float = 1.0, generator: torch.Generator | None = None) -> torch.Tensor:
    """Re-synthesise the features ``resynth`` (N, D) bool of one clip ``x`` (N, D), normalised canonical
    features, with a pretrained :class:`~mofusion.stages.common.CanonicalSampling` module; every other
    feature is returned exactly as given. ``text``: classifier-free guidance on a prompt (scale
    ``guidance``) when the module has a text encoder."""
    from mofusion.tasks.inpainting import KnownFrames, inpaint

    from mofusion.motion.features import FeatureSpec
    from mofusion.tasks.inpainting import FeatureLayout

    if postprocessor not in ("vanilla", "repaint", "delta"):
        raise ConfigError(f"editing in-paints with vanilla, repaint or delta, not {postprocessor!r}")
    N = x.shape[0]
    net = module.eval_denoiser()
    cond_net = module._guided(net, 1, None if text is None else [text], guidance)
    fmask = torch.ones(1, N, dtype=torch.bool, device=x.device)
    known = KnownFrames(x[None], ~resynth[None].to(x.device))
    # delta: the edited channels' offsets to the clip at the range's borders are interpolated across it, so
    # the edit meets the kept frames without a seam (root velocities stay as predicted)
    spec = FeatureSpec(int(module.meta["num_joints"]))
    bb = module.backbone
    layout = FeatureLayout(spec.rotations, bb.norm_mean.float(), bb.norm_std.float(), keep=(spec.root_velocity,))
    out = inpaint(lambda x_, t_, c_: cond_net(x_, t_, fmask), module._sampler(steps, "respaced"), known,
                  postprocessor=postprocessor, layout=layout, step0=False, generator=generator)[0]
    return torch.where(resynth.to(out.device), out, x)  # known features exactly as given


#: meet_borders' velocity blend (seconds), chosen for editing on Bandai-Namco's validation take 005 and
#: used by zero-shot in-betweening too (benchmarks/README.md, stops 25 and 27)
BLEND_S = 0.25


def meet_borders(edited, src, sel: list[int], span: range, trajectory: bool = False, blend_s: float = BLEND_S):
    """The edit made to meet the clip at the span's borders, at the clip's own rate. The model works at its
    own rate (12.5 fps) and its resampled output misses the clip's frames in between; delta in-painting (the
    paper's) at the clip's rate.

    1. **Position:** for each selected joint, the rotation offsets ``R_src R_edit^T`` at the frame before and
       the frame after the span are slerped across it and applied (the root's position offsets lerped, with
       ``trajectory``), so the written channels continue the kept frames without a step.
    2. **Velocity** (``blend_s`` > 0): near each border the edit is blended with the kept frames continued
       at constant velocity: the per-frame rotation step ``V`` of the two kept frames beside the border,
       ``E_k = V^k R_src[border]`` at k frames into the span (``T_src[border] + k u`` for the root, with
       ``trajectory``). Frame k takes ``exp((1 - h) log(E_k R_edit^T)) R_edit`` with the smoothstep
       ``h = 3 s^2 - 2 s^3``, ``s = (k - 1) / K`` over ``K = blend_s`` seconds (at most half the span): the
       first frame is ``E_1`` (the kept step, exactly), and the edit takes over with zero slope. The edges'
       steps and their change of step are then the kept motion's, not the model's own frame-to-frame jitter,
       which a blend correcting the first step only leaves at the edge. ``BLEND_S`` (0.25 s) was chosen on the
       validation take (benchmarks/README.md, stop 25, editing).

    A span touching the clip's first or last frame takes the one border it has; a border with a single kept
    frame beside it meets position only."""
    from mofusion.geometry import axis_angle_to_matrix, matrix_slerp, matrix_to_axis_angle

    N = src.num_frames
    lo, hi = span.start - 1, span.stop  # the kept frames around the span
    if lo < 0 and hi >= N:
        return edited
    R = edited.rotations.clone().double()
    T = edited.translations.clone().double()
    Rs, Ts = src.rotations.double(), src.translations.double()
    f = torch.arange(span.start, span.stop, dtype=torch.float64)
    w = (f - lo) / (hi - lo) if (lo >= 0 and hi < N) else torch.zeros_like(f)
    a = lo if lo >= 0 else hi
    b = hi if hi < N else lo
    if sel:  # every selected joint at once: offsets (J, 3, 3) at each border, slerped over the span's frames
        off_a = Rs[a, sel] @ R[a, sel].transpose(-1, -2)
        off_b = Rs[b, sel] @ R[b, sel].transpose(-1, -2)
        L, J = len(f), len(sel)
        off = matrix_slerp(off_a.expand(L, J, 3, 3), off_b.expand(L, J, 3, 3), w[:, None, None].expand(L, J, 1))
        R[span.start:span.stop, sel] = off @ R[span.start:span.stop, sel]
    if trajectory:
        d_a, d_b = Ts[a, 0] - T[a, 0], Ts[b, 0] - T[b, 0]
        T[span.start:span.stop, 0] += d_a + (d_b - d_a) * w[:, None]
    K = min(int(round(blend_s * src.fps)), len(span) // (2 if (lo >= 0 and hi < N) else 1))
    if K >= 1:
        k = torch.arange(1, K + 1, dtype=torch.float64)
        s = (k - 1) / K
        keep = 1 - s * s * (3 - 2 * s)  # (K,) the extrapolation's weight: 1 at the border, 0 with zero slope
        js = torch.as_tensor(sel, dtype=torch.long)
        ends = []  # (frames (K,), the kept frame at the border, its step's log (J, 3) along k, root step (3,))
        if lo >= 1:
            ends.append((lo + k.long(), lo, matrix_to_axis_angle(Rs[lo, sel] @ Rs[lo - 1, sel].transpose(-1, -2)),
                         Ts[lo, 0] - Ts[lo - 1, 0]))
        if hi + 1 < N:
            ends.append((hi - k.long(), hi, -matrix_to_axis_angle(Rs[hi + 1, sel] @ Rs[hi, sel].transpose(-1, -2)),
                         Ts[hi, 0] - Ts[hi + 1, 0]))
        for frames, kf, w_log, u in ends:
            if sel:
                ext = axis_angle_to_matrix(k[:, None, None] * w_log) @ Rs[kf, sel]  # (K, J, 3, 3)
                cur = R[frames[:, None], js]
                d = matrix_to_axis_angle(ext @ cur.transpose(-1, -2))
                R[frames[:, None], js] = axis_angle_to_matrix(keep[:, None, None] * d) @ cur
            if trajectory:
                ext_t = Ts[kf, 0] + k[:, None] * u
                T[frames, 0] += keep[:, None] * (ext_t - T[frames, 0])
    return type(edited)(edited.skeleton, R.to(edited.rotations.dtype), T.to(edited.translations.dtype),
                        fps=edited.fps, name=edited.name)
