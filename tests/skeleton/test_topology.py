"""Topology grouping and name mapping on production rig layouts: Unreal's mannequins (UE4, UE5 with
IK bones), Reallusion CC (legs under a pelvis child of the hip), and rigs that cannot be grouped."""

from __future__ import annotations

import numpy as np
import pytest

from mofusion.errors import RetargetError, SkeletonError
from mofusion.skeleton import Skeleton, canonical_skeleton
from mofusion.skeleton.retarget import RetargetPlan, map_joints
from tests.rigs import cc_spec


def build(joints: list[tuple[str, str | None, tuple[float, float, float]]], name: str) -> Skeleton:
    """A skeleton from (name, parent, world rest position in cm), Y up, +x the body's left."""
    names = [n for n, _, _ in joints]
    parents = [-1 if p is None else names.index(p) for _, p, _ in joints]
    pos = np.array([w for _, _, w in joints], dtype=float)
    off = np.array([pos[k] - (pos[p] if p >= 0 else 0) for k, p in enumerate(parents)])
    off[0] = 0
    return Skeleton(joint_names=names, parents=parents, offsets=off, unit=0.01, name=name)


def unreal(spines: int, ik: bool) -> Skeleton:
    j = [("root", None, (0, 0, 0))]
    j += [("pelvis", "root", (0, 95, 0))]
    prev = "pelvis"
    for i in range(1, spines + 1):
        j.append((f"spine_{i:02d}", prev, (0, 95 + 45 * i / spines, -1)))
        prev = f"spine_{i:02d}"
    chest = prev
    necks = 2 if spines == 5 else 1
    nprev = chest
    for i in range(1, necks + 1):
        j.append((f"neck_{i:02d}", nprev, (0, 142 + 5 * i, 0)))
        nprev = f"neck_{i:02d}"
    j.append(("head", nprev, (0, 155, 2)))
    for s, x in (("l", 1), ("r", -1)):
        j += [(f"clavicle_{s}", chest, (3 * x, 138, 2)), (f"upperarm_{s}", f"clavicle_{s}", (17 * x, 137, -2)),
              (f"upperarm_twist_01_{s}", f"upperarm_{s}", (30 * x, 137, -2)),
              (f"lowerarm_{s}", f"upperarm_{s}", (45 * x, 137, -2)),
              (f"lowerarm_twist_01_{s}", f"lowerarm_{s}", (58 * x, 137, -2)),
              (f"hand_{s}", f"lowerarm_{s}", (70 * x, 137, -2))]
        for f in ("index", "middle", "ring", "pinky", "thumb"):
            j += [(f"{f}_01_{s}", f"hand_{s}", (75 * x, 137, 0)), (f"{f}_02_{s}", f"{f}_01_{s}", (79 * x, 137, 0))]
        j += [(f"thigh_{s}", "pelvis", (9 * x, 92, 0)), (f"thigh_twist_01_{s}", f"thigh_{s}", (9 * x, 70, 0)),
              (f"calf_{s}", f"thigh_{s}", (9 * x, 50, 0)), (f"calf_twist_01_{s}", f"calf_{s}", (9 * x, 30, 0)),
              (f"foot_{s}", f"calf_{s}", (9 * x, 8, -3)), (f"ball_{s}", f"foot_{s}", (9 * x, 2, 12))]
    if ik:
        j += [("ik_foot_root", "root", (0, 0, 0)), ("ik_foot_l", "ik_foot_root", (9, 8, -3)),
              ("ik_foot_r", "ik_foot_root", (-9, 8, -3)), ("ik_hand_root", "root", (0, 0, 0)),
              ("ik_hand_gun", "ik_hand_root", (-70, 137, -2)), ("ik_hand_r", "ik_hand_gun", (-70, 137, -2)),
              ("ik_hand_l", "ik_hand_gun", (70, 137, -2))]
    return build(j, f"ue{4 if spines == 3 else 5}")


def named(skel: Skeleton) -> dict[str, list[str]]:
    return {g: [skel.joint_names[i] for i in idx] for g, idx in skel.groups.items()}


@pytest.mark.parametrize("spines,ik", [(3, False), (5, False), (5, True)])
def test_unreal_mannequins_group_and_map(spines, ik):
    skel = unreal(spines, ik)
    g = named(skel)
    assert g["left_leg"][:3] == ["thigh_l", "thigh_twist_01_l", "calf_l"] and "ball_l" in g["left_leg"]
    assert g["spine"] == [f"spine_{i:02d}" for i in range(1, spines + 1)]
    assert g["head"][-1] == "head" and g["left_arm"][0] == "clavicle_l"
    if ik:  # IK bones beside the pelvis join the root group; they are never legs
        assert {"root", "pelvis", "ik_foot_l", "ik_hand_gun"} <= set(g["root"])
    mapping, conv = map_joints(skel)
    got = {canonical_skeleton().joint_names[t]: skel.joint_names[s] for t, s in mapping.items()}
    assert conv == "unreal" and len(got) == 22
    assert got["spine1"] == "spine_01" and got["neck"] == "neck_01" and got["L_foot"] == "ball_l"
    assert (got["spine2"], got["spine3"]) == (("spine_03", "spine_05") if spines == 5 else ("spine_02", "spine_03"))
    assert not any("twist" in v or v.startswith("ik_") for v in got.values())
    if ik:  # the canonical pelvis must be the source root: the error says what to do
        with pytest.raises(RetargetError, match="'pelvis', which is not the root"):
            RetargetPlan.fit(skel, [])
    else:  # the static root collapses on reading; here it is removed by hand
        body = Skeleton(joint_names=skel.joint_names[1:], parents=[p - 1 for p in skel.parents[1:]],
                        offsets=skel.offsets[1:], unit=0.01, name="ue")
        plan = RetargetPlan.fit(body, [])
        assert plan.convention == "unreal"


def test_cc_legs_under_a_pelvis_child_of_the_hip():
    spec = cc_spec()
    names = [n for n, _, _, _ in spec]
    rng = np.random.default_rng(0)
    # CC's layout with anonymous names: only the tree can find the legs two joints below the root
    anon = {n: f"b{k:03d}" for k, n in enumerate(names)}
    pos = {n: rng.normal(size=3) for n in names}
    for n in names:  # a plausible body: left joints at +x, legs down, spine up
        x = 1.0 if "_L_" in n else -1.0 if "_R_" in n else 0.0
        y = -1.0 if any(t in n for t in ("Thigh", "Calf", "Foot", "Toe", "Pelvis")) else 1.0
        pos[n] = np.array([x * 10, y * 10 + names.index(n) * 0.01, 0.0])
    skel = build([(anon[n], None if p is None else anon[p], tuple(pos[n])) for n, p, _, _ in spec], "cc-anon")
    g = named(skel)
    back = {v: k for k, v in anon.items()}
    assert back[g["left_leg"][0]] == "CC_Base_L_Thigh" and back[g["right_leg"][0]] == "CC_Base_R_Thigh"
    assert {back[n] for n in g["root"]} == {"CC_Base_BoneRoot", "CC_Base_Hip", "CC_Base_Pelvis"}
    assert back[g["spine"][0]] == "CC_Base_Waist" and back[g["spine"][-1]] == "CC_Base_Spine02"
    assert back[g["left_arm"][0]] == "CC_Base_L_Clavicle"


def test_rigs_that_cannot_be_grouped_say_where_and_what():
    # a pelvis carrying one leg and a spine
    j = [("hips", None, (0, 90, 0)), ("spine", "hips", (0, 100, 0)), ("chest", "spine", (0, 120, 0)),
         ("arm_l", "chest", (10, 130, 0)), ("arm_r", "chest", (-10, 130, 0)),
         ("leg", "hips", (5, 50, 0)), ("shin", "leg", (5, 10, 0)), ("foot", "shin", (5, 0, 5))]
    with pytest.raises(SkeletonError, match=r"cannot find the legs; 'hips' carries 'spine' \(4 joints\), 'leg' \(3 joints\)"):
        build(j, "one-leg").groups
    # legs found, but the chest has no pair of arms
    j = [("hips", None, (0, 90, 0)), ("spine", "hips", (0, 100, 0)), ("chest", "spine", (0, 120, 0)),
         ("head", "chest", (0, 150, 0)), ("arm_l", "chest", (10, 130, 0)), ("hand_l", "arm_l", (20, 130, 0))]
    for s, x in (("l", 1), ("r", -1)):
        j += [(f"thigh_{s}", "hips", (9 * x, 88, 0)), (f"calf_{s}", f"thigh_{s}", (9 * x, 50, 0)),
              (f"foot_{s}", f"calf_{s}", (9 * x, 8, 0))]
    with pytest.raises(SkeletonError, match=r"no symmetric pair of arms under the chest 'chest', which carries 'head'"):
        build(j, "one-arm").groups
