"""Skeleton structure: topology groups, the redundant root, heading, units."""

import numpy as np
import torch

from mofusion.formats.bvh import format_bvh, parse_bvh, read_bvh
from mofusion.skeleton import canonical_skeleton
from mofusion.formats.bvh_motion import load_bvh, motion_from_bvh, motion_to_bvh
from tests.conftest import bandai_files, cmu_files, shared_path


def named_groups(skel):
    return {g: {skel.joint_names[i] for i in idx} for g, idx in skel.groups.items()}


def test_groups_bandai():
    g = named_groups(load_bvh(bandai_files()[0]).skeleton)
    assert g == {
        "root": {"Hips"}, "spine": {"Spine", "Chest"}, "head": {"Neck", "Head"},
        "left_leg": {"UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L"},
        "right_leg": {"UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R"},
        "left_arm": {"Shoulder_L", "UpperArm_L", "LowerArm_L", "Hand_L"},
        "right_arm": {"Shoulder_R", "UpperArm_R", "LowerArm_R", "Hand_R"},
    }  # fmt: skip


def test_groups_cmu31():
    path = shared_path("cmu-xia", "cmu31_rest_tpose.bvh")
    skel = load_bvh(path).skeleton
    assert skel.num_joints == 31
    g = named_groups(skel)
    assert g == {
        "root": {"Hips"}, "spine": {"LowerBack", "Spine", "Spine1"}, "head": {"Neck", "Neck1", "Head"},
        "left_leg": {"LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase"},
        "right_leg": {"RHipJoint", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase"},
        "left_arm": {"LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "LeftFingerBase", "LeftHandIndex1", "LThumb"},
        "right_arm": {"RightShoulder", "RightArm", "RightForeArm", "RightHand", "RightFingerBase", "RightHandIndex1",
                      "RThumb"},
    }  # fmt: skip


def test_groups_canonical():
    g = named_groups(canonical_skeleton())
    assert g == {
        "root": {"pelvis"}, "spine": {"spine1", "spine2", "spine3"}, "head": {"neck", "head"},
        "left_leg": {"L_hip", "L_knee", "L_ankle", "L_foot"}, "right_leg": {"R_hip", "R_knee", "R_ankle", "R_foot"},
        "left_arm": {"L_collar", "L_shoulder", "L_elbow", "L_wrist"},
        "right_arm": {"R_collar", "R_shoulder", "R_elbow", "R_wrist"},
    }  # fmt: skip


def test_groups_lafan1(lafan1_skeleton):
    g = named_groups(lafan1_skeleton)
    assert g == {
        "root": {"Hips"}, "spine": {"Spine", "Spine1", "Spine2"}, "head": {"Neck", "Head"},
        "left_leg": {"LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToe"},
        "right_leg": {"RightUpLeg", "RightLeg", "RightFoot", "RightToe"},
        "left_arm": {"LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand"},
        "right_arm": {"RightShoulder", "RightArm", "RightForeArm", "RightHand"},
    }  # fmt: skip


def test_left_right_from_geometry_when_names_are_silent(lafan1_skeleton):
    from dataclasses import replace

    anon = replace(lafan1_skeleton, joint_names=tuple(f"j{i}" for i in range(22)))
    anon.__dict__.pop("groups", None)
    g = anon.groups
    assert [anon.joint_names[i] for i in g["left_leg"]] == ["j1", "j2", "j3", "j4"]
    assert [anon.joint_names[i] for i in g["right_arm"]] == ["j18", "j19", "j20", "j21"]


def test_redundant_root_collapsed_and_restored():
    files = {p.stem: p for p in bandai_files()}
    moving = ["dataset-1_dash_normal_001", "dataset-1_run_normal_001", "dataset-1_walk-back_normal_001",
              "dataset-1_walk_normal_002"]  # fmt: skip
    skels = []
    for stem in moving + ["dataset-1_bow_active_001"]:
        bvh = read_bvh(files[stem])
        full = motion_from_bvh(bvh, collapse_root=False)
        m = motion_from_bvh(bvh)
        skels.append(m.skeleton)
        assert m.skeleton.joint_names[0] == "Hips" and m.skeleton.collapsed_root.name == "joint_Root"
        assert torch.allclose(m.positions(), full.positions()[:, 1:], atol=1e-9)
        back = motion_to_bvh(m)
        assert back.names == bvh.names and back.channels == bvh.channels
        again = motion_from_bvh(parse_bvh(format_bvh(back).encode()), collapse_root=False)
        # every real joint is where it was; the restored level itself sits at the origin
        assert torch.allclose(again.positions()[:, 1:], full.positions()[:, 1:], atol=1e-4)
    # one dataset, one skeleton: same joints and layout whether or not the root moved
    assert len({s.joint_names for s in skels}) == 1 and len({s.channels for s in skels}) == 1


def test_bandai_six_channel_translations_kept():
    m = load_bvh(bandai_files()[0])
    assert all(len(c) == 6 for c in m.skeleton.channels)
    bvh = motion_to_bvh(m)
    orig = read_bvh(bandai_files()[0])
    # non-root translation channels are constant; they come back as written
    assert np.abs(bvh.motion[:, 12:15] - orig.motion[:, 12:15]).max() < 1e-9


def test_heading_faces_walking_direction():
    m = load_bvh([p for p in bandai_files() if p.stem == "dataset-1_walk_normal_001"][0])
    P = m.positions()
    fwd = m.skeleton.forward(P)
    disp = P[-1, 0] - P[0, 0]
    disp = disp * torch.tensor([1.0, 0, 1.0], dtype=disp.dtype)
    disp = disp / disp.norm()
    assert float((fwd.mean(0) / fwd.mean(0).norm() * disp).sum()) > 0.95


def test_lafan1_heading_rule():
    from mofusion.evaluation.inbetween import lafan1_forward
    from mofusion.geometry import matrix_to_quat

    R = torch.tensor([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)  # +90 deg about Z
    f = lafan1_forward(matrix_to_quat(R).numpy())
    assert np.allclose(f, [-1.0, 0.0, 0.0])  # local +Y -> world -X (the protocol projects it on the floor)


def test_units_guessed():
    assert load_bvh(bandai_files()[0]).skeleton.unit == 0.01
    assert abs(load_bvh(cmu_files()[3]).skeleton.unit - 0.0254 / 0.45) < 1e-12
    assert 1.5 < canonical_skeleton().height() < 1.8
