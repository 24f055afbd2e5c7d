"""Retargeting to the canonical skeleton, measured on real clips (figures printed with -s)."""

import numpy as np
import pytest
import torch

from mofusion.errors import RetargetError, SkeletonError
from mofusion.skeleton import Skeleton, canonical_skeleton
from mofusion.formats.bvh_motion import load_bvh
from mofusion.skeleton.retarget import RetargetPlan, inverse_retarget, map_joints, measure_retarget, retarget
from tests.conftest import bandai_files, cmu_files


def _groups_by_skeleton(motions):
    out = {}
    for m in motions:
        key = (m.skeleton.joint_names, m.skeleton.offsets.round(6).tobytes())
        out.setdefault(key, []).append(m)
    return list(out.values())


def _measure(motions):
    reports = []
    for group in _groups_by_skeleton(motions):
        plan = RetargetPlan.fit(group[0].skeleton, [m for m in group if m.num_frames > 1])
        reports += [(m, plan, measure_retarget(m, plan)) for m in group]
    return reports


def _summarise(label, reports):
    means = [r.mean_angle for _, _, r in reports]
    worst = max(reports, key=lambda x: x[2].per_bone_angle[x[2].worst_bone])
    print(
        f"\n{label}: {len(reports)} clips, bones scored: {reports[0][2].bones}\n"
        f"  mean bone-direction error {np.mean(means):.2f} deg; worst bone {worst[2].worst_bone} "
        f"{worst[2].per_bone_angle[worst[2].worst_bone]:.1f} deg\n"
        f"  floor error max {max(r.floor_error for _, _, r in reports) * 100:.2f} cm\n"
        f"  round trip max {max(r.roundtrip_error for _, _, r in reports) * 1000:.4f} mm with reference, "
        f"{max(r.roundtrip_error_no_reference for _, _, r in reports) * 1000:.2f} mm without"
    )


def test_bandai_retarget_measured():
    motions = [load_bvh(p) for p in bandai_files()[::29][:21]]
    assert len(motions) >= 20
    reports = _measure(motions)
    _summarise("bandai", reports)
    for m, plan, r in reports:
        assert plan.convention == "bandai" and plan.unit_name == "cm"
        # single-segment bones keep their world direction exactly
        for bone, ang in r.per_bone_angle.items():
            if not bone.startswith(("pelvis->", "spine3->")):
                assert ang < 0.05, (m.name, bone, ang)
        # Bandai's hip joints sit level with its pelvis joint (142 deg apart) where SMPL's splay
        # down (74 deg): one rigid pelvis cannot point both, a 34-deg floor per hip bone.
        assert r.per_bone_angle["pelvis->L_hip"] > 30
        assert r.mean_angle < 6.0
        assert r.floor_error < 0.05
        assert r.roundtrip_error < 1e-3
        assert r.roundtrip_error_no_reference < 1e-3  # no unmapped Bandai joints


def test_cmu_retarget_measured():
    motions = [load_bvh(p) for p in cmu_files()]
    reports = _measure(motions)
    _summarise("cmu", reports)
    for m, plan, r in reports:
        assert plan.convention == "cmu" and plan.unit_name == "cmu"
        # zero-length CMU bones (Hips->LowerBack, Spine1->Neck, Spine1->LeftShoulder) are not scored
        assert "pelvis->spine1" not in r.bones and "spine3->neck" not in r.bones
        assert r.mean_angle < 3.0
        assert r.floor_error < 0.05, m.name
        assert r.roundtrip_error < 1e-3


def test_retarget_batched_joint_layout_and_fps():
    m = load_bvh(bandai_files()[10])
    plan = RetargetPlan.fit(m.skeleton, [m])
    c = retarget(m, plan)
    assert c.skeleton is canonical_skeleton()
    assert c.rotations.shape == (m.num_frames, 22, 3, 3) and c.fps == m.fps
    # spine2 has no Bandai joint: identity local rotation
    assert torch.allclose(c.rotations[:, 6], torch.eye(3, dtype=torch.float64).expand(m.num_frames, 3, 3))
    half = retarget(m.slice(0, 10), plan)
    assert torch.allclose(half.rotations, c.rotations[:10]) and torch.allclose(half.translations, c.translations[:10])


def test_topology_fallback_for_unknown_names(lafan1_skeleton):
    from dataclasses import replace

    anon = replace(lafan1_skeleton, joint_names=tuple(f"bone{i:02d}" for i in range(22)))
    mapping, conv = map_joints(anon)
    assert conv == "topology"
    can = canonical_skeleton()
    named = {can.joint_names[t]: anon.joint_names[s] for t, s in mapping.items()}
    assert named["L_knee"] == "bone02" and named["R_wrist"] == "bone21" and named["head"] == "bone13"
    named_lafan, conv2 = map_joints(lafan1_skeleton)
    assert conv2 == "lafan1" and len(named_lafan) == 22
    plan = RetargetPlan.fit(anon)
    assert plan.scale > 0


def test_tpose_source_gets_identity_like_alignment(lafan1_skeleton):
    plan = RetargetPlan.fit(lafan1_skeleton)
    R = torch.eye(3, dtype=torch.float64).expand(1, 22, 3, 3).clone()
    from mofusion.skeleton import Motion

    rest = Motion(lafan1_skeleton, R, lafan1_skeleton.translations(1), fps=30.0)
    c = retarget(rest, plan)
    back = inverse_retarget(c, plan)
    assert torch.allclose(back.positions(), rest.positions(), atol=1e-6)


def test_bad_skeleton_errors():
    tiny = Skeleton(["a", "b", "c"], [-1, 0, 1], np.ones((3, 3)))
    with pytest.raises((RetargetError, SkeletonError), match="pelvis|children"):
        RetargetPlan.fit(tiny)
