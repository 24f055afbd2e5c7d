"""Joint-name alias tables: canonical joint -> source joint name, per naming convention.

One table per convention, because the same name means different joints in
different rigs ("Spine" is the first spine joint on Bandai-Namco and LaFAN1 but
the second on CMU, whose first is "LowerBack"). The convention that matches the
most joints of a skeleton wins. Users add conventions with a YAML file of the
same shape (see :func:`load_aliases`). Names are matched after removing any
namespace prefix up to ':' (``mixamorig:LeftArm`` -> ``LeftArm``).

A table value may list several source names: the first one the rig has that no
earlier entry of the table took wins. That is how one Unreal table serves both
mannequins. UE4's has ``spine_01``-
``spine_03`` and ``neck_01``; UE5's has ``spine_01``-``spine_05`` and ``neck_01``,
``neck_02``. The canonical chest (``spine3``, which carries the collars) must be the
joint that carries the clavicles (``spine_05``, else ``spine_03``), ``spine1`` is
``spine_01``, and ``spine2`` the middle one (``spine_03`` on UE5, ``spine_02`` on
UE4): first, last and evenly between, the same spread the topology fallback uses
for a longer spine chain. ``neck`` is ``neck_01``; ``neck_02`` stays unmapped and
folds into the neck-to-head segment. Twist bones (CC's ``*Twist0N``, Unreal's
``*_twist_0N_*``), fingers, IK and face bones stay unmapped everywhere.
"""

from __future__ import annotations

import os
from mofusion.errors import RetargetError

_LR = ("L", "R")


def _sided(table: dict, left: str, right: str) -> dict[str, str | tuple[str, ...]]:
    out = {}
    for k, v in table.items():
        if "{s}" in k:
            out[k.format(s="L")] = v.format(side=left)
            out[k.format(s="R")] = v.format(side=right)
        else:
            out[k] = v
    return out


def candidates(value: str | tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """The source names a table value allows, in order of preference."""
    return (value,) if isinstance(value, str) else tuple(value)


_BANDAI = {
    "pelvis": "Hips", "spine1": "Spine", "spine3": "Chest", "neck": "Neck", "head": "Head",
    "{s}_hip": "UpperLeg_{side}", "{s}_knee": "LowerLeg_{side}", "{s}_ankle": "Foot_{side}", "{s}_foot": "Toes_{side}",
    "{s}_collar": "Shoulder_{side}", "{s}_shoulder": "UpperArm_{side}", "{s}_elbow": "LowerArm_{side}",
    "{s}_wrist": "Hand_{side}",
}  # fmt: skip
_CMU = {
    "pelvis": "Hips", "spine1": "LowerBack", "spine2": "Spine", "spine3": "Spine1", "neck": "Neck", "head": "Head",
    "{s}_hip": "{side}UpLeg", "{s}_knee": "{side}Leg", "{s}_ankle": "{side}Foot", "{s}_foot": "{side}ToeBase",
    "{s}_collar": "{side}Shoulder", "{s}_shoulder": "{side}Arm", "{s}_elbow": "{side}ForeArm", "{s}_wrist": "{side}Hand",
}  # fmt: skip
_LAFAN1 = {
    "pelvis": "Hips", "spine1": "Spine", "spine2": "Spine1", "spine3": "Spine2", "neck": "Neck", "head": "Head",
    "{s}_hip": "{side}UpLeg", "{s}_knee": "{side}Leg", "{s}_ankle": "{side}Foot", "{s}_foot": "{side}Toe",
    "{s}_collar": "{side}Shoulder", "{s}_shoulder": "{side}Arm", "{s}_elbow": "{side}ForeArm", "{s}_wrist": "{side}Hand",
}  # fmt: skip
_MIXAMO = dict(_LAFAN1, **{"{s}_foot": "{side}ToeBase"})
_CC = {  # Reallusion Character Creator (CC3/CC4): legs under CC_Base_Pelvis, spine under CC_Base_Waist
    "pelvis": "CC_Base_Hip", "spine1": "CC_Base_Waist", "spine2": "CC_Base_Spine01", "spine3": "CC_Base_Spine02",
    "neck": "CC_Base_NeckTwist01", "head": "CC_Base_Head",
    "{s}_hip": "CC_Base_{side}_Thigh", "{s}_knee": "CC_Base_{side}_Calf", "{s}_ankle": "CC_Base_{side}_Foot",
    "{s}_foot": "CC_Base_{side}_ToeBase", "{s}_collar": "CC_Base_{side}_Clavicle",
    "{s}_shoulder": "CC_Base_{side}_Upperarm", "{s}_elbow": "CC_Base_{side}_Forearm", "{s}_wrist": "CC_Base_{side}_Hand",
}  # fmt: skip
_UNREAL = {  # Unreal Engine mannequin, UE4 (spine_01-03) and UE5 (spine_01-05, neck_01-02)
    # spine3 first: it takes the chest (spine_05, else spine_03), then spine2 the first one left
    "pelvis": "pelvis", "spine1": "spine_01", "spine3": ("spine_05", "spine_03"), "spine2": ("spine_03", "spine_02"),
    "neck": "neck_01", "head": "head",
    "{s}_hip": "thigh_{side}", "{s}_knee": "calf_{side}", "{s}_ankle": "foot_{side}", "{s}_foot": "ball_{side}",
    "{s}_collar": "clavicle_{side}", "{s}_shoulder": "upperarm_{side}", "{s}_elbow": "lowerarm_{side}",
    "{s}_wrist": "hand_{side}",
}  # fmt: skip
_KIT = {
    "pelvis": "root", "spine1": "BP", "spine2": "BT", "spine3": "collar", "neck": "BLN", "head": "BUN",
    "{s}_hip": "{side}_H", "{s}_knee": "{side}_K", "{s}_ankle": "{side}_A", "{s}_foot": "{side}_Fx",
    "{s}_collar": "{side}_SC", "{s}_shoulder": "{side}_S", "{s}_elbow": "{side}_E", "{s}_wrist": "{side}_W",
}  # fmt: skip  (the folded MMM model of mofusion.formats.mmm)
_SMPL = {k: k for k in (
    "pelvis", "spine1", "spine2", "spine3", "neck", "head", "L_hip", "R_hip", "L_knee", "R_knee", "L_ankle", "R_ankle",
    "L_foot", "R_foot", "L_collar", "R_collar", "L_shoulder", "R_shoulder", "L_elbow", "R_elbow", "L_wrist", "R_wrist",
)}  # fmt: skip

DEFAULT_ALIASES: dict[str, dict[str, str]] = {
    "bandai": _sided(_BANDAI, "L", "R"),
    "cmu": _sided(_CMU, "Left", "Right"),
    "lafan1": _sided(_LAFAN1, "Left", "Right"),
    "mixamo": _sided(_MIXAMO, "Left", "Right"),
    "cc": _sided(_CC, "L", "R"),
    "unreal": _sided(_UNREAL, "l", "r"),
    "kit": _sided(_KIT, "L", "R"),
    "smpl": _SMPL,
}


def strip_namespace(name: str) -> str:
    return name.rsplit(":", 1)[-1]


def load_aliases(path: str | os.PathLike) -> dict[str, dict[str, str | tuple[str, ...]]]:
    """Read extra conventions from YAML: ``{convention: {canonical_joint: source_name or [names...]}}``."""
    from omegaconf import OmegaConf


    cfg = OmegaConf.to_container(OmegaConf.load(path))
    if not isinstance(cfg, dict) or not all(isinstance(v, dict) for v in cfg.values()):
        raise RetargetError(f"{path}: alias file must map convention -> {{canonical joint: source joint name}}")
    for conv, table in cfg.items():
        bad = [k for k in table if k not in _SMPL]
        if bad:
            raise RetargetError(f"{path}: convention {conv!r} names unknown canonical joints {bad}; valid: {sorted(_SMPL)}")
    out: dict[str, dict[str, str | tuple[str, ...]]] = {}
    for conv, table in cfg.items():
        out[str(conv)] = {}
        for a, b in table.items():
            if isinstance(b, list):
                if not b or not all(isinstance(x, (str, int)) for x in b):
                    raise RetargetError(f"{path}: convention {conv!r}, joint {a!r}: a list must hold joint names")
                out[str(conv)][str(a)] = tuple(str(x) for x in b)
            else:
                out[str(conv)][str(a)] = str(b)
    return out
