"""Production-style rig fixtures driven by a real clip: a Mixamo rig (65 joints, ``mixamorig:`` names,
fingers) and a Reallusion CC rig (``CC_Base_*``, legs under a pelvis child of the hip, twist bones,
fingers, face), both with rest axes that are not the identity.

A fixture joint takes the world rotation of a *driver* joint of the source clip (CMU's 31-joint
skeleton, mapped by name) and sits, at rest, where a source joint sits, or between two. The joints
that hang off the pelvis and the chest (hips, first spine joint, neck, clavicles) point where
humanoid production rigs put them (near the canonical rest directions, about 8 degrees off): CMU's own hip joints sit 25
degrees forward of SMPL's, a proportion that no rigid pelvis can absorb. Every joint's
rest frame is then turned by a random rotation ``A_j``, as rigs exported with joint orients are:
offsets become ``A_parent^T o`` and local rotations ``A_parent^T G_parent^T G_j A_j``. World positions
do not change, so the clip's motion is the same, in a file whose zero pose is no pose at all.
"""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np
import torch

from mofusion.geometry import quat_to_matrix
from mofusion.skeleton import Motion, Skeleton, canonical_skeleton
from mofusion.formats.bvh_motion import load_bvh, save_bvh

# (name, parent, driver joint of the source clip, rest position: a source joint or (a, b, t) = lerp)
Spec = list[tuple[str, str | None, str, object]]


def _fingers(prefix: str, side: str, parent: str, hand: str, forearm: str, names: list[str], per: int,
             driver: str) -> Spec:
    out: Spec = []
    for k, f in enumerate(names):
        prev = parent
        for i in range(1, per + 1):
            nm = f"{prefix}{f}{i}"
            out.append((nm, prev, driver, ("finger", hand, forearm, k, i, side)))
            prev = nm
    return out


def mixamo_spec() -> Spec:
    s: Spec = [
        ("mixamorig:Hips", None, "Hips", "Hips"),
        ("mixamorig:Spine", "mixamorig:Hips", "LowerBack", ("smpl", "Hips", "spine1", 1.2)),
        ("mixamorig:Spine1", "mixamorig:Spine", "Spine", "Spine"),
        ("mixamorig:Spine2", "mixamorig:Spine1", "Spine1", "Spine1"),
        ("mixamorig:Neck", "mixamorig:Spine2", "Neck", ("smpl", "Spine1", "neck", 1.75)),
        ("mixamorig:Head", "mixamorig:Neck", "Head", "Head"),
        ("mixamorig:HeadTop_End", "mixamorig:Head", "Head", ("Neck1", "Head", 2.0)),
    ]
    for side, L in (("Left", "L"), ("Right", "R")):
        s += [
            (f"mixamorig:{side}Shoulder", "mixamorig:Spine2", f"{side}Shoulder", ("smpl", "Spine1", f"{L}_collar", 1.6)),
            (f"mixamorig:{side}Arm", f"mixamorig:{side}Shoulder", f"{side}Arm", f"{side}Arm"),
            (f"mixamorig:{side}ForeArm", f"mixamorig:{side}Arm", f"{side}ForeArm", f"{side}ForeArm"),
            (f"mixamorig:{side}Hand", f"mixamorig:{side}ForeArm", f"{side}Hand", f"{side}Hand"),
        ]
        s += _fingers(f"mixamorig:{side}Hand", L, f"mixamorig:{side}Hand", f"{side}Hand", f"{side}ForeArm",
                      ["Thumb", "Index", "Middle", "Ring", "Pinky"], 4, f"{side}Hand")
    for side in ("Left", "Right"):
        s += [
            (f"mixamorig:{side}UpLeg", "mixamorig:Hips", f"{side}UpLeg", ("smpl", "Hips", f"{side[0]}_hip", 2.4)),
            (f"mixamorig:{side}Leg", f"mixamorig:{side}UpLeg", f"{side}Leg", f"{side}Leg"),
            (f"mixamorig:{side}Foot", f"mixamorig:{side}Leg", f"{side}Foot", f"{side}Foot"),
            (f"mixamorig:{side}ToeBase", f"mixamorig:{side}Foot", f"{side}ToeBase", f"{side}ToeBase"),
            (f"mixamorig:{side}Toe_End", f"mixamorig:{side}ToeBase", f"{side}ToeBase", (f"{side}Foot", f"{side}ToeBase", 1.5)),
        ]
    return s


def cc_spec() -> Spec:
    s: Spec = [
        ("CC_Base_BoneRoot", None, "Hips", "Hips"),  # static: the reader collapses it into CC_Base_Hip
        ("CC_Base_Hip", "CC_Base_BoneRoot", "Hips", "Hips"),
        ("CC_Base_Pelvis", "CC_Base_Hip", "Hips", ("Hips", "LeftUpLeg", 0.0, -0.6)),
        ("CC_Base_Waist", "CC_Base_Hip", "LowerBack", ("smpl", "Hips", "spine1", 1.0)),
        ("CC_Base_Spine01", "CC_Base_Waist", "Spine", "Spine"),
        ("CC_Base_Spine02", "CC_Base_Spine01", "Spine1", "Spine1"),
        ("CC_Base_NeckTwist01", "CC_Base_Spine02", "Neck", ("smpl", "Spine1", "neck", 1.75)),
        ("CC_Base_NeckTwist02", "CC_Base_NeckTwist01", "Neck1", ("Neck1", "Head", 0.5)),
        ("CC_Base_Head", "CC_Base_NeckTwist02", "Head", "Head"),
        ("CC_Base_FacialBone", "CC_Base_Head", "Head", ("Neck1", "Head", 1.3)),
        ("CC_Base_JawRoot", "CC_Base_FacialBone", "Head", ("Neck1", "Head", 1.1)),
        ("CC_Base_Teeth01", "CC_Base_JawRoot", "Head", ("Neck1", "Head", 1.15)),
        ("CC_Base_Tongue01", "CC_Base_JawRoot", "Head", ("Neck1", "Head", 1.12)),
        ("CC_Base_L_Eye", "CC_Base_FacialBone", "Head", ("Neck1", "Head", 1.5)),
        ("CC_Base_R_Eye", "CC_Base_FacialBone", "Head", ("Neck1", "Head", 1.45)),
    ]
    for side, arm in (("L", "Left"), ("R", "Right")):
        s += [
            (f"CC_Base_{side}_RibsTwist", "CC_Base_Spine02", "Spine1", ("Spine", f"{arm}Arm", 0.4)),
            (f"CC_Base_{side}_Breast", f"CC_Base_{side}_RibsTwist", "Spine1", ("Spine", f"{arm}Arm", 0.5)),
            (f"CC_Base_{side}_Clavicle", "CC_Base_Spine02", f"{arm}Shoulder", ("smpl", "Spine1", f"{side}_collar", 1.6)),
            (f"CC_Base_{side}_Upperarm", f"CC_Base_{side}_Clavicle", f"{arm}Arm", f"{arm}Arm"),
            (f"CC_Base_{side}_UpperarmTwist01", f"CC_Base_{side}_Upperarm", f"{arm}Arm", (f"{arm}Arm", f"{arm}ForeArm", 0.3)),
            (f"CC_Base_{side}_UpperarmTwist02", f"CC_Base_{side}_UpperarmTwist01", f"{arm}Arm", (f"{arm}Arm", f"{arm}ForeArm", 0.6)),
            (f"CC_Base_{side}_Forearm", f"CC_Base_{side}_Upperarm", f"{arm}ForeArm", f"{arm}ForeArm"),
            (f"CC_Base_{side}_ElbowShareBone", f"CC_Base_{side}_Forearm", f"{arm}ForeArm", (f"{arm}Arm", f"{arm}ForeArm", 0.97)),
            (f"CC_Base_{side}_ForearmTwist01", f"CC_Base_{side}_Forearm", f"{arm}ForeArm", (f"{arm}ForeArm", f"{arm}Hand", 0.4)),
            (f"CC_Base_{side}_ForearmTwist02", f"CC_Base_{side}_ForearmTwist01", f"{arm}ForeArm", (f"{arm}ForeArm", f"{arm}Hand", 0.8)),
            (f"CC_Base_{side}_Hand", f"CC_Base_{side}_Forearm", f"{arm}Hand", f"{arm}Hand"),
        ]
        s += _fingers(f"CC_Base_{side}_", side, f"CC_Base_{side}_Hand", f"{arm}Hand", f"{arm}ForeArm",
                      ["Thumb", "Index", "Mid", "Ring", "Pinky"], 3, f"{arm}Hand")
    for side, leg in (("L", "Left"), ("R", "Right")):
        s += [
            (f"CC_Base_{side}_Thigh", "CC_Base_Pelvis", f"{leg}UpLeg", ("smpl", "Hips", f"{side}_hip", 2.4)),
            (f"CC_Base_{side}_ThighTwist01", f"CC_Base_{side}_Thigh", f"{leg}UpLeg", (f"{leg}UpLeg", f"{leg}Leg", 0.3)),
            (f"CC_Base_{side}_ThighTwist02", f"CC_Base_{side}_ThighTwist01", f"{leg}UpLeg", (f"{leg}UpLeg", f"{leg}Leg", 0.6)),
            (f"CC_Base_{side}_Calf", f"CC_Base_{side}_Thigh", f"{leg}Leg", f"{leg}Leg"),
            (f"CC_Base_{side}_KneeShareBone", f"CC_Base_{side}_Calf", f"{leg}Leg", (f"{leg}UpLeg", f"{leg}Leg", 0.97)),
            (f"CC_Base_{side}_CalfTwist01", f"CC_Base_{side}_Calf", f"{leg}Leg", (f"{leg}Leg", f"{leg}Foot", 0.3)),
            (f"CC_Base_{side}_CalfTwist02", f"CC_Base_{side}_CalfTwist01", f"{leg}Leg", (f"{leg}Leg", f"{leg}Foot", 0.6)),
            (f"CC_Base_{side}_Foot", f"CC_Base_{side}_Calf", f"{leg}Foot", f"{leg}Foot"),
            (f"CC_Base_{side}_ToeBase", f"CC_Base_{side}_Foot", f"{leg}ToeBase", f"{leg}ToeBase"),
            (f"CC_Base_{side}_BigToe1", f"CC_Base_{side}_ToeBase", f"{leg}ToeBase", (f"{leg}Foot", f"{leg}ToeBase", 1.3)),
            (f"CC_Base_{side}_PinkyToe1", f"CC_Base_{side}_ToeBase", f"{leg}ToeBase", (f"{leg}Foot", f"{leg}ToeBase", 1.2)),
        ]
    return s


#: the canonical joints each fixture must map, by name
MIXAMO_EXPECTED = {
    "pelvis": "mixamorig:Hips", "spine1": "mixamorig:Spine", "spine3": "mixamorig:Spine2", "head": "mixamorig:Head",
    "L_hip": "mixamorig:LeftUpLeg", "L_knee": "mixamorig:LeftLeg", "L_ankle": "mixamorig:LeftFoot",
    "L_foot": "mixamorig:LeftToeBase", "R_wrist": "mixamorig:RightHand", "L_collar": "mixamorig:LeftShoulder",
}  # fmt: skip
CC_EXPECTED = {
    "pelvis": "CC_Base_Hip", "spine1": "CC_Base_Waist", "spine3": "CC_Base_Spine02", "neck": "CC_Base_NeckTwist01",
    "head": "CC_Base_Head", "L_hip": "CC_Base_L_Thigh", "R_knee": "CC_Base_R_Calf", "L_ankle": "CC_Base_L_Foot",
    "L_foot": "CC_Base_L_ToeBase", "L_elbow": "CC_Base_L_Forearm", "R_wrist": "CC_Base_R_Hand",
}  # fmt: skip


def _rest_position(where, src_rest: dict[str, np.ndarray], spec_pos: dict[str, np.ndarray]) -> np.ndarray:
    if isinstance(where, str):
        return src_rest[where]
    if where[0] == "finger":
        _, hand, forearm, k, i, side = where
        d = src_rest[hand] - src_rest[forearm]
        d = d / np.linalg.norm(d)
        lateral = np.cross(d, [0.0, 1.0, 0.0])
        lateral /= max(np.linalg.norm(lateral), 1e-9)
        spread = (k - 2) * 0.25
        base = src_rest[hand] + 0.4 * d + lateral * spread + np.array([0.0, -0.1 if k == 0 else 0.0, 0.0])
        return base + d * 0.35 * (i - 1)
    if where[0] == "smpl":
        # the canonical joint's rest direction from a source joint, at a length in source units: the
        # joints that carry several bones (pelvis, chest) are placed as production rigs place them
        _, base, joint, length = where
        can = canonical_skeleton()
        d = can.offsets[can.index(joint)]
        d = d / np.linalg.norm(d) + np.random.default_rng(zlib.crc32(joint.encode())).normal(0.0, 0.12, 3)
        return src_rest[base] + d / np.linalg.norm(d) * length  # about 8 degrees off SMPL's
    a, b, t = where[:3]
    p = src_rest[a] + t * (src_rest[b] - src_rest[a])
    if len(where) == 4:  # a drop below a: CC's pelvis joint hangs under the hip joint
        p = src_rest[a] + np.array([0.0, where[3], 0.0])
    return p


def build_rig(spec: Spec, source: Motion, seed: int, name: str, cm_per_unit: float) -> Motion:
    """The fixture rig with ``source``'s motion, on rotated rest axes, in centimetres."""
    src = source.to(torch.float64)
    G, _ = src.fk()
    s_names = src.skeleton.joint_names
    src_rest = {n: p for n, p in zip(s_names, src.skeleton.rest_positions())}
    names = [n for n, _, _, _ in spec]
    index = {n: k for k, n in enumerate(names)}
    parents = [-1 if p is None else index[p] for _, p, _, _ in spec]
    rest = np.stack([_rest_position(w, src_rest, {}) for _, _, _, w in spec])
    world_off = np.stack([rest[k] - (rest[p] if p >= 0 else 0.0) for k, p in enumerate(parents)])
    world_off[0] = 0.0
    rng = np.random.default_rng(seed)
    q = torch.as_tensor(rng.normal(size=(len(spec), 4)))
    A = quat_to_matrix(q / q.norm(dim=-1, keepdim=True))  # (J, 3, 3) rest axes
    A[0] = torch.eye(3, dtype=A.dtype) if spec[0][0] == "CC_Base_BoneRoot" else A[0]
    Gw = torch.stack([G[:, s_names.index(d)] for _, _, d, _ in spec], 1)  # (N, J, 3, 3) world rotations
    if spec[0][0] == "CC_Base_BoneRoot":
        Gw[:, 0] = torch.eye(3, dtype=Gw.dtype)  # a static root, as exported
    Gr = Gw @ A
    local = Gr.clone()
    par = torch.tensor([max(p, 0) for p in parents])
    local[:, 1:] = Gr[:, par[1:]].transpose(-1, -2) @ Gr[:, 1:]
    offsets = torch.einsum("jki,jk->ji", A[par], torch.as_tensor(world_off))  # A_parent^T o
    offsets[0] = 0.0
    offsets = offsets.numpy() * cm_per_unit
    N = src.num_frames
    trans = torch.as_tensor(offsets).expand(N, -1, -1).clone()
    trans[:, 0] = src.translations[:, 0] * cm_per_unit
    if spec[0][0] == "CC_Base_BoneRoot":
        trans[:, 0] = 0.0
        offsets[1] = 0.0
        trans[:, 1] = src.translations[:, 0] * cm_per_unit
    translated = [True] + [False] * (len(spec) - 1)
    if spec[0][0] == "CC_Base_BoneRoot":
        translated[1] = True
    channels = [("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation") if t
                else ("Zrotation", "Xrotation", "Yrotation") for t in translated]
    # stored breadth first, so the writer's depth-first nesting differs from the memory order
    order = sorted(range(len(spec)), key=lambda k: (_depth(parents, k), k))
    skel = Skeleton(joint_names=names, parents=parents, offsets=offsets, translated=tuple(translated),
                    channels=tuple(channels), unit=0.01, name=name)
    skel, perm = skel.reordered([names[k] for k in order])
    return Motion(skel, local[:, perm], trans[:, perm], fps=src.fps, name=name)


def _depth(parents: list[int], k: int) -> int:
    d = 0
    while parents[k] >= 0:
        k, d = parents[k], d + 1
    return d


def write_rig(kind: str, source_bvh: Path, out: Path, frames: int = 120, seed: int = 0) -> tuple[Path, dict]:
    """Write the ``kind`` ("mixamo" or "cc") fixture driven by ``source_bvh``; return (path, expected mapping)."""
    src = load_bvh(source_bvh)
    src = src.slice(0, min(frames, src.num_frames))
    cm = src.skeleton.unit * 100.0
    spec, expected = (mixamo_spec(), MIXAMO_EXPECTED) if kind == "mixamo" else (cc_spec(), CC_EXPECTED)
    motion = build_rig(spec, src, seed, f"{kind}-fixture", cm)
    save_bvh(out, motion)
    return out, expected
