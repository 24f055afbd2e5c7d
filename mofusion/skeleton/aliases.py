"""Joint-name alias tables: canonical joint -> source joint name, per naming convention.

One table per convention, because the same name means different joints in
different rigs ("Spine" is the first spine joint on Bandai-Namco and LaFAN1 but
the second on CMU, whose first is "LowerBack"). The convention that matches the
most joints of a skeleton wins. Users add conventions with a YAML file of the
same shape (see :func:`load_aliases`). Names are matched after removing any
namespace prefix up to ':' (``mixamorig:LeftArm`` -> ``LeftArm``).
"""

from __future__ import annotations

import os

_LR = ("L", "R")


def _sided(table: dict[str, str], left: str, right: str) -> dict[str, str]:
    out = {}
    for k, v in table.items():
        if "{s}" in k:
            out[k.format(s="L")] = v.format(side=left)
            out[k.format(s="R")] = v.format(side=right)
        else:
            out[k] = v
    return out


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
    "kit": _sided(_KIT, "L", "R"),
    "smpl": _SMPL,
}


def strip_namespace(name: str) -> str:
    return name.rsplit(":", 1)[-1]


def load_aliases(path: str | os.PathLike) -> dict[str, dict[str, str]]:
    """Read extra conventions from YAML: ``{convention: {canonical_joint: source_name}}``."""
    from omegaconf import OmegaConf

    from mofusion.errors import RetargetError

    cfg = OmegaConf.to_container(OmegaConf.load(path))
    if not isinstance(cfg, dict) or not all(isinstance(v, dict) for v in cfg.values()):
        raise RetargetError(f"{path}: alias file must map convention -> {{canonical joint: source joint name}}")
    for conv, table in cfg.items():
        bad = [k for k in table if k not in _SMPL]
        if bad:
            raise RetargetError(f"{path}: convention {conv!r} names unknown canonical joints {bad}; valid: {sorted(_SMPL)}")
    return {str(k): {str(a): str(b) for a, b in v.items()} for k, v in cfg.items()}
