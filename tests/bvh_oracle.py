"""An independent reader for what our commands write: world joint positions by joint name, through
``bvhio`` (not our parser, so a reader and a writer wrong in the same way cannot pass)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def world_by_name(path: str | Path, frames=None) -> dict[str, np.ndarray]:
    """{joint name: (F, 3) world positions in file units} for ``frames`` (default: every frame)."""
    import bvhio

    h = bvhio.readAsHierarchy(str(path))
    layout = h.layout()
    n = len(layout[0][0].Keyframes)
    frames = range(n) if frames is None else list(frames)
    P = np.zeros((len(frames), len(layout), 3))
    for i, f in enumerate(frames):
        h.loadPose(f)
        for k, (j, _, _) in enumerate(layout):
            p = j.PositionWorld
            P[i, k] = (p.x, p.y, p.z)
    return {j.Name: P[:, k] for k, (j, _, _) in enumerate(layout)}


def names_in_file(path: str | Path) -> list[str]:
    import bvhio

    return [j.Name for j, _, _ in bvhio.readAsHierarchy(str(path)).layout()]


def angle_deg(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Angle between (..., 3) vectors, degrees."""
    c = (u * v).sum(-1) / np.maximum(np.linalg.norm(u, axis=-1) * np.linalg.norm(v, axis=-1), 1e-12)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def bone_errors(source: dict[str, np.ndarray], target: dict[str, np.ndarray],
                bones: list[tuple[tuple[str, str], tuple[str, str]]]) -> dict[str, float]:
    """Mean over frames of the angle between each source bone ``(a, b)`` and its target bone, by name."""
    out = {}
    for (sa, sb), (ta, tb) in bones:
        out[f"{ta}->{tb}"] = float(angle_deg(source[sb] - source[sa], target[tb] - target[ta]).mean())
    return out


def plan_bones(plan) -> list[tuple[tuple[str, str], tuple[str, str]]]:
    """The scored bones of a retargeting plan as ((source a, source b), (canonical a, canonical b)) names."""
    from mofusion.skeleton.retarget import scored_bones

    s, t = plan.source.joint_names, plan.target.joint_names
    return [((s[plan.mapping[a]], s[plan.mapping[b]]), (t[a], t[b])) for a, b in scored_bones(plan)]


def foot_floor(source: dict[str, np.ndarray], target: dict[str, np.ndarray], feet: list[tuple[str, str]],
               fps: float, scale: float, speed: float = 0.5, band: float = 0.05) -> dict[str, float]:
    """Floor figures of a retargeted clip against its source, metres.

    ``feet`` pairs (source foot joint, target foot joint) by name; source positions are scaled by
    ``scale`` (metres per source unit). Contact frames come from the source: a foot joint within
    ``band`` of the source's lowest foot point whose horizontal speed is under ``speed`` m/s. Returns the
    lowest foot point of each clip (``low_source``, ``low_target``) and the median height of the same
    foot joints on those contact frames (``contact_source``, ``contact_target``; NaN without contacts).
    """
    S = np.stack([source[a] for a, _ in feet], 1) * scale  # (F, K, 3)
    T = np.stack([target[b] for _, b in feet], 1)
    low = float(S[..., 1].min())
    v = np.linalg.norm(np.gradient(S[..., [0, 2]], axis=0), axis=-1) * fps
    contact = (v < speed) & (S[..., 1] - low < band)
    med = (lambda X: float(np.median(X[..., 1][contact])) if contact.any() else float("nan"))
    return {"low_source": low, "low_target": float(T[..., 1].min()), "contact_source": med(S),
            "contact_target": med(T), "contact_frames": int(contact.any(-1).sum())}


# Debian's Blender 3.4 importer opens files with mode 'rU', which Python 3.11 removed; the script
# patches its module-level ``open`` so the real importer runs unchanged otherwise.
_BLENDER_SCRIPT = r"""
import builtins, json, sys
import bpy
import io_anim_bvh.import_bvh as ib
ib.open = lambda f, mode="r", *a, **k: builtins.open(f, mode.replace("U", ""), *a, **k)
paths, frames, out = json.loads(sys.argv[sys.argv.index("--") + 1:][0])
res = {}
for path in paths:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_anim.bvh(filepath=path, global_scale=1.0, use_fps_scale=False, update_scene_duration=True,
                            rotate_mode="NATIVE", axis_forward="-Z", axis_up="Y")
    arm = [o for o in bpy.data.objects if o.type == "ARMATURE"][0]
    scene = bpy.context.scene
    per = {}
    for f in frames:
        scene.frame_set(scene.frame_start + f)
        for pb in arm.pose.bones:
            per.setdefault(pb.name, []).append(list(arm.matrix_world @ pb.head))
    res[path] = per
json.dump(res, open(out, "w"))
print("BLENDER-OK", len(res))
"""


def blender_world(paths: list[Path], frames: list[int], tmp: Path) -> dict[str, dict[str, np.ndarray]]:
    """{path: {joint name: (len(frames), 3) world positions}} as Blender's own BVH importer sees them,
    turned back from Blender's Z-up axes to the file's Y-up ones. Needs ``blender`` on the PATH."""
    import json
    import subprocess

    out = tmp / "blender_positions.json"
    arg = json.dumps([[str(p) for p in paths], list(frames), str(out)])
    r = subprocess.run(["blender", "-b", "--factory-startup", "--python-expr", _BLENDER_SCRIPT, "--", arg],
                       capture_output=True, text=True, timeout=600)
    if "BLENDER-OK" not in r.stdout:
        raise AssertionError("Blender did not import the files:\n" + r.stdout[-3000:] + r.stderr[-3000:])
    raw = json.loads(out.read_text())
    # Blender's importer maps file (x, y, z) with Y up and -Z forward to its (x, -z, y)
    back = lambda a: np.stack([a[:, 0], a[:, 2], -a[:, 1]], 1)  # noqa: E731
    return {p: {n: back(np.asarray(v)) for n, v in d.items()} for p, d in raw.items()}
