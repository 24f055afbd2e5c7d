"""``mofusion edit``: zero-shot body-part editing of a BVH on its own skeleton.

**The one path for any skeleton** (Bandai-Namco, CMU, the canonical one): a pretraining checkpoint, with
no task fine-tuning, edits the clip on the canonical skeleton, reached by retargeting and left by
inverse retargeting (:mod:`mofusion.skeleton.retarget`, fitted on the clip itself, the clip as the
reference, so the round trip is exact). Steps:

1. read the BVH; retarget it to the canonical skeleton at the checkpoint's frame rate (12.5 fps for
   the text and joint pretrainings, 30 fps for ``pretrain_30fps``);
2. select the parts on the clip's skeleton (:func:`mofusion.tasks.edit.select_joints`); the canonical
   joints they map to are re-synthesised in the frames asked for (mapped to the model's rate), everything
   else in-painted as known (:func:`mofusion.tasks.edit.edit`), with text guidance when asked for;
3. decode, resample to the clip's rate, inverse-retarget onto the clip's skeleton;
4. write the input's BVH with only the selected joints' rotation channels (and, with ``trajectory``,
   the root's position channels) replaced in the selected frames: every other channel value is the
   input's as read, copied, not re-decomposed. Unselected joints move in world space only below an
   edited joint (their parent chain changed), as in any rig.

**Which checkpoint.** A pretraining checkpoint is the zero-shot path. A ``finetune_text2motion`` checkpoint
made on the canonical skeleton (``adapter=none``) edits the same way, with its stronger text conditioning
for ``--text``; neither was trained to edit (:func:`load_edit_module`).

Clips of any length: the model sees the edited frames with up to ``context_s`` seconds on each side; the
rest of the clip is copied.
"""

from __future__ import annotations

import copy
import time
from pathlib import Path

import numpy as np
import torch

from mofusion.errors import MoFusionError
from mofusion.tasks.edit import BLEND_S, meet_borders


#: the text guidance scale of ``mofusion edit``, chosen on Bandai-Namco's validation take 005
#: (benchmarks/README.md, editing)
EDIT_GUIDANCE = 8.0


#: the stages that can edit: a pretraining checkpoint (the zero-shot path), or a text-to-motion fine-tuning
#: on the canonical skeleton (no adapter), whose stronger text conditioning serves text-guided edits. Neither
#: was trained to edit: the edit is per-feature in-painting either way.
EDIT_STAGES = ("pretrain", "finetune_text2motion")


def load_edit_module(ckpt: str):
    """The stage module at ``ckpt`` that :func:`edit_motion` samples with: a pretraining checkpoint, or a
    ``finetune_text2motion`` one made without an adapter (its model works on the canonical skeleton, which
    editing reaches by retargeting). A text-to-motion fine-tuning with a skeleton adapter gets a one-line
    error: its model's features are another skeleton's."""
    from mofusion.stages.checkpoint import load_stage
    from mofusion.stages.conditional import ConditionalFinetuneModule

    module = load_stage(ckpt, expect=EDIT_STAGES,
                        hint="editing uses a pretraining checkpoint, or a text-to-motion fine-tuning on the canonical skeleton")
    if isinstance(module, ConditionalFinetuneModule) and module.adapter is not None:
        raise MoFusionError(f"{ckpt}: a text-to-motion fine-tuning with a skeleton adapter; editing retargets to the "
                            "canonical skeleton, so use one fine-tuned with adapter=none (data.skeleton=canonical)")
    return module


def parse_frames(spec: str, num_frames: int) -> range:
    """``A-B`` (inclusive, 0-based) or ``A`` -> range; an error names the spec and the clip's length."""
    try:
        a, _, b = spec.partition("-")
        lo, hi = int(a), int(b) if b else int(a)
    except ValueError:
        raise MoFusionError(f"--frames {spec!r}: give A-B (0-based, inclusive), e.g. 30-90") from None
    if not 0 <= lo <= hi < num_frames:
        raise MoFusionError(f"--frames {spec}: the clip has frames 0-{num_frames - 1}")
    return range(lo, hi + 1)


def edit_motion(module, src, sel: list[int], trajectory: bool, span: range, text: str | None = None,
                guidance: float = 2.5, steps: int | None = 50, postprocessor: str = "delta", seed: int = 0,
                context_s: float = 4.0, reference=None, blend_s: float = BLEND_S):
    """The edited clip on ``src``'s skeleton (a :class:`~mofusion.skeleton.motion.Motion`), every frame:
    steps 1-3 of the module docstring. ``reference`` (default ``src``) supplies what inverse retargeting
    takes from the clip (unmapped joints, segment corrections): a benchmark hiding a part passes a clip
    without the hidden truth. ``blend_s``: :func:`meet_borders`' velocity blend, seconds (0: position only)."""
    from mofusion.motion.features import decode, encode, resample
    from mofusion.skeleton.retarget import RetargetPlan, inverse_retarget, retarget
    from mofusion.tasks.edit import edit, edit_mask, feature_mask

    plan = RetargetPlan.fit(src.skeleton, [src])
    canon = retarget(src, plan)
    fps = float(module.meta["fps"])
    # the model's window: the edited span with context on both sides, on the model's frame grid
    a = max(0, int(np.floor((span.start / src.fps - context_s) * fps)))
    low = resample(canon, fps)
    b = min(int(np.ceil((span.stop - 1) / src.fps * fps + context_s * fps)), low.num_frames - 1)
    win = low.slice(a, b + 1)
    x = module.backbone.normalize(encode(win).float())
    # canonical joints the selection maps to (mapping: canonical -> source joint)
    cj = sorted(t for t, s_ in plan.mapping.items() if s_ in set(sel))
    if not cj and not trajectory:
        raise MoFusionError("none of the selected joints maps to the canonical skeleton")
    lo_f = int(np.floor(span.start / src.fps * fps)) - a
    hi_f = int(np.ceil((span.stop - 1) / src.fps * fps)) - a
    resynth = edit_mask(x.shape[0], range(max(lo_f, 0), hi_f + 1), feature_mask(module.skeleton, cj, trajectory))
    g = torch.Generator().manual_seed(int(seed))
    y = edit(module, x, resynth, steps=steps, postprocessor=postprocessor, text=text, guidance=guidance, generator=g)
    edited = decode(module.backbone.denormalize(y).double(), module.skeleton, fps)
    # back to the clip's rate over the window's span, then onto the clip's skeleton
    hi_res = resample(edited, src.fps)
    start = int(round(a / fps * src.fps))
    n = min(hi_res.num_frames, canon.num_frames - start)
    R = canon.rotations.clone()
    T = canon.translations.clone()
    R[start:start + n] = hi_res.rotations[:n].to(R.dtype)
    T[start:start + n, 0] = hi_res.translations[:n, 0].to(T.dtype)
    full = type(canon)(canon.skeleton, R, T, fps=canon.fps, name=canon.name)
    back = inverse_retarget(full, plan, reference=src if reference is None else reference)
    return meet_borders(back, src, sel, span, trajectory, blend_s=blend_s)


def edit_bvh(ckpt: str, bvh: str, joints: list[str], frames: str, out: str, text: str | None = None,
             guidance: float = EDIT_GUIDANCE, steps: int | None = 50, postprocessor: str = "delta", seed: int = 0,
             context_s: float = 4.0, blend_s: float = BLEND_S) -> str:
    """Edit ``bvh`` (see the module docstring); returns a summary line."""
    from mofusion.formats.bvh import read_bvh, write_bvh
    from mofusion.formats.bvh_motion import motion_from_bvh, motion_to_bvh
    from mofusion.tasks.edit import select_joints

    t0 = time.perf_counter()
    module = load_edit_module(ckpt)
    if text is not None and "text" not in module.encoders:
        raise MoFusionError(f"{ckpt}: trained without text (text.enabled=false); edit without --text")
    data = read_bvh(bvh)
    src = motion_from_bvh(data, name=Path(bvh).stem)
    span = parse_frames(frames, src.num_frames)
    sel, trajectory = select_joints(src.skeleton, joints)
    back = edit_motion(module, src, sel, trajectory, span, text, guidance, steps, postprocessor, seed, context_s,
                       blend_s=blend_s)
    new = motion_to_bvh(back)
    fps = float(module.meta["fps"])
    # copy the input, replace only the selected joints' rotation channels (and the root's positions)
    result = copy.deepcopy(data)
    names_in = list(data.names)
    fr = np.array(list(span))
    changed = 0
    # what is replaced, by joint name: rotations of the selected joints; with the trajectory, the
    # position channels of the file's root and of the skeleton's root (a collapsed root's child)
    replace = {src.skeleton.joint_names[j]: "rotation" for j in sel}
    if trajectory:
        for name in {names_in[0], src.skeleton.joint_names[0]}:
            replace[name] = "both" if name in replace else "position"
    for name, kind in replace.items():
        j_in, j_new = names_in.index(name), list(new.names).index(name)
        s_in, s_new = data.channel_start[j_in], new.channel_start[j_new]
        for k, ch in enumerate(data.channels[j_in]):
            if kind == "both" or ch.endswith(kind):
                kk = list(new.channels[j_new]).index(ch)
                result.motion[fr, s_in + k] = new.motion[fr, s_new + kk]
                changed += 1
    write_bvh(out, result)
    what = f", text {text!r} (guidance {guidance:g})" if text else ""
    return (f"wrote {out}: {len(sel)} joints{' + trajectory' if trajectory else ''} re-synthesised over frames "
            f"{span.start}-{span.stop - 1} ({changed} channels), the rest copied{what}; {postprocessor}, "
            f"{steps} steps at {fps:g} fps; {time.perf_counter() - t0:.1f} s")
