"""``mofusion ik``: joint positions -> a clip on a given skeleton, with the diffusion prior
(:mod:`mofusion.tasks.ik`) or without it (the baselines).

On any skeleton: the prior works on the canonical skeleton at the checkpoint's frame rate. Targets of a
native skeleton enter it through the skeleton's retargeting plan (fitted on its rest pose: mapped joints
take their target scaled into canonical proportions), the in-painted canonical clip is inverse-retargeted
onto the native skeleton and resampled to the targets' rate, and the refinement then fits the native
skeleton's own forward kinematics to the targets themselves.

Target files: ``.json`` ``{"fps": 30, "unit": "m", "joints": {"<joint name>": [[x, y, z], ...], ...}}``
(``unit``: metres per file unit, or a name: m, cm, mm, inch), or ``.npy`` (N, J, 3) world positions of
every joint of the skeleton in metres (with ``--fps``).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import torch

from mofusion.errors import MoFusionError
from mofusion.skeleton.skeleton import Skeleton
from mofusion.tasks.ik import IKTargets, ik_features, initial_pose, refine

UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254}


def load_targets(path: str | Path, skeleton: Skeleton, fps: float | None = None) -> IKTargets:
    """Targets from a file (see the module docstring); errors name the file and the key."""
    path = Path(path)
    if not path.is_file():
        raise MoFusionError(f"--targets {path}: no such file")
    if path.suffix == ".npy":
        P = np.load(path)
        if P.ndim != 3 or P.shape[1:] != (skeleton.num_joints, 3):
            raise MoFusionError(f"{path}: shape {P.shape}; expected (N, {skeleton.num_joints}, 3) for the skeleton")
        if not fps:
            raise MoFusionError(f"{path}: a .npy holds no frame rate: give --fps")
        return IKTargets(torch.from_numpy(P).double(), list(range(skeleton.num_joints)), float(fps))
    try:
        d = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise MoFusionError(f"{path}: not JSON (line {e.lineno}: {e.msg})") from None
    if "joints" not in d or not isinstance(d["joints"], dict) or not d["joints"]:
        raise MoFusionError(f"{path}: needs a 'joints' object of joint name -> [[x, y, z], ...]")
    unit = d.get("unit", "m")
    scale = UNITS.get(unit) if isinstance(unit, str) else float(unit)
    if scale is None:
        raise MoFusionError(f"{path}: 'unit' {unit!r}; valid: {sorted(UNITS)} or metres per unit")
    rate = d.get("fps", fps)
    if not rate:
        raise MoFusionError(f"{path}: no 'fps' key (or give --fps)")
    joints, arrays = [], []
    for name, v in d["joints"].items():
        if name not in skeleton.joint_names:
            raise MoFusionError(f"{path}: joint {name!r} is not in the skeleton; joints: {', '.join(skeleton.joint_names)}")
        a = np.asarray(v, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != 3:
            raise MoFusionError(f"{path}: joints.{name} has shape {a.shape}; expected (N, 3)")
        joints.append(skeleton.joint_names.index(name))
        arrays.append(a * scale)
    n = {len(a) for a in arrays}
    if len(n) != 1:
        raise MoFusionError(f"{path}: the joints have different frame counts {sorted(n)}")
    return IKTargets(torch.from_numpy(np.stack(arrays, 1)), joints, float(rate))


def _resample_targets(t: IKTargets, fps: float) -> IKTargets:
    N = t.positions.shape[0]
    M = int(np.floor((N - 1) / t.fps * fps + 1e-9)) + 1
    s = torch.arange(M, dtype=torch.float64) * t.fps / fps
    i0 = s.floor().long().clamp(max=N - 1)
    i1 = (i0 + 1).clamp(max=N - 1)
    a = (s - i0)[:, None, None]
    return IKTargets(t.positions[i0] * (1 - a) + t.positions[i1] * a, t.joints, fps)


def prior_start(module, skeleton: Skeleton, t: IKTargets, steps: int = 50, seed: int = 0,
                plan=None) -> tuple[torch.Tensor, torch.Tensor]:
    """The prior's solution on ``skeleton``: (local rotations (N, J, 3, 3), root (N, 3) metres) at the
    targets' rate, in-painted on the canonical skeleton (see the module docstring). ``plan``: the rig's
    retargeting plan (default: fitted on its rest pose alone; one fitted on clips of the rig also knows its
    bones' twists)."""
    from mofusion.motion.features import decode, resample
    from mofusion.skeleton.motion import Motion
    from mofusion.skeleton.retarget import RetargetPlan, inverse_retarget
    from mofusion.tasks.edit import edit

    canon = module.skeleton
    native = tuple(skeleton.joint_names) != tuple(canon.joint_names)
    if native:
        plan = plan or RetargetPlan.fit(skeleton)
        src_to_t = {s: c for c, s in plan.mapping.items()}
        cj, cp = [], []
        for k, j in enumerate(t.joints):
            if j in src_to_t:
                p = t.positions[:, k] / skeleton.unit * plan.scale
                cj.append(src_to_t[j])
                cp.append(p + torch.tensor([0.0, plan.height_shift, 0.0], dtype=p.dtype))
        ct = IKTargets(torch.stack(cp, 1), cj, t.fps)
    else:
        ct = t
    fps = float(module.meta["fps"])
    low = _resample_targets(ct, fps)
    x, known = ik_features(low, canon)
    xn = module.backbone.normalize(x.float())
    y = edit(module, xn, ~known, steps=steps, postprocessor="repaint", generator=torch.Generator().manual_seed(seed))
    m = decode(module.backbone.denormalize(y).double(), canon, fps)
    m = resample(m, t.fps)
    N = t.positions.shape[0]
    if m.num_frames < N:  # the last frame: held
        m = Motion(m.skeleton, torch.cat([m.rotations, m.rotations[-1:].expand(N - m.num_frames, -1, -1, -1)]),
                   torch.cat([m.translations, m.translations[-1:].expand(N - m.num_frames, -1, -1)]), fps=t.fps)
    m = m.slice(0, N)
    if native:
        back = inverse_retarget(m, plan)
        return back.rotations.double(), back.translations[:, 0].double() * skeleton.unit
    return m.rotations.double(), m.translations[:, 0].double()


def solve(module, skeleton: Skeleton, t: IKTargets, method: str = "prior", steps: int = 50, iters: int = 300,
          seed: int = 0, plan=None) -> tuple[torch.Tensor, torch.Tensor]:
    """IK by ``method``: ``prior`` (in-painting, then refinement), ``rest`` or ``random`` (refinement alone)."""
    if method == "prior":
        if module is None:
            raise MoFusionError("IK with the prior needs a pretraining checkpoint (--ckpt)")
        R0, root0 = prior_start(module, skeleton, t, steps, seed, plan)
    else:
        R0, root0 = initial_pose(skeleton, t.positions.shape[0], method, t, seed)
    return refine(skeleton, t, R0, root0, iters=iters)


def ik_command(ckpt: str | None, targets: str, skeleton_bvh: str, out: str, method: str = "prior", steps: int = 50,
               iters: int = 300, fps: float | None = None, seed: int = 0) -> str:
    """``mofusion ik``: write the solved clip on ``skeleton_bvh``'s skeleton; returns a summary line."""
    from mofusion.formats.bvh_motion import load_bvh, save_bvh
    from mofusion.skeleton.kinematics import forward_kinematics
    from mofusion.skeleton.motion import Motion
    from mofusion.stages.checkpoint import load_stage

    t0 = time.perf_counter()
    ref = load_bvh(skeleton_bvh)
    skel = ref.skeleton
    t = load_targets(targets, skel, fps)
    module = None
    if method == "prior":
        if not ckpt:
            raise MoFusionError("--method prior needs --ckpt (a pretraining checkpoint)")
        module = load_stage(ckpt, expect="pretrain", hint="IK uses a pretraining checkpoint as its prior")
    R, root = solve(module, skel, t, method, steps, iters, seed)
    N = R.shape[0]
    tr = skel.translations(N, dtype=torch.float64)
    tr[:, 0] = root / skel.unit
    save_bvh(out, Motion(skel, R, tr, fps=t.fps, name=Path(out).stem))
    _, P = forward_kinematics(R, tr * skel.unit, skel.parents)
    err = (P[:, t.joints] - t.positions).norm(dim=-1)
    return (f"wrote {out}: {N} frames at {t.fps:g} fps on {skel.name!r}, {len(t.joints)} target joints, method "
            f"{method}; target error mean {100 * float(err.mean()):.2f} cm, max {100 * float(err.max()):.2f} cm; "
            f"{time.perf_counter() - t0:.1f} s")
