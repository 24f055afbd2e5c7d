"""MMM reader: a hand-made model with a closed-form answer, and the real KIT sample."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mofusion.formats.mmm import MmmError, mmm_motion, read_mmm_model, read_mmm_motion
from tests.conftest import shared_path

MODEL = """<?xml version='1.0'?>
<Robot Type='t' RootNode='root_joint'>
  <RobotNode name='root_joint'><Child name='BPSegment_joint'/></RobotNode>
  <RobotNode name='BPSegment_joint'>
    <Transform><Matrix4x4 units='mm'>
      <row1 c1='1' c2='0' c3='0' c4='0'/><row2 c1='0' c2='1' c3='0' c4='0'/>
      <row3 c1='0' c2='0' c3='1' c4='100'/><row4 c1='0' c2='0' c3='0' c4='1'/>
    </Matrix4x4></Transform>
    <Child name='BPx_joint'/>
  </RobotNode>
  <RobotNode name='BPx_joint'><Joint type='revolute'><axis x='1' y='0' z='0'/></Joint><Child name='BTSegment_joint'/></RobotNode>
  <RobotNode name='BTSegment_joint'>
    <Transform><Matrix4x4 units='mm'>
      <row1 c1='1' c2='0' c3='0' c4='0'/><row2 c1='0' c2='1' c3='0' c4='0'/>
      <row3 c1='0' c2='0' c3='1' c4='200'/><row4 c1='0' c2='0' c3='0' c4='1'/>
    </Matrix4x4></Transform>
    <Joint type='revolute'><axis x='0' y='0' z='1'/></Joint>
  </RobotNode>
</Robot>
"""

MOTION = """<?xml version='1.0'?>
<MMM><Motion name='m'>
  <ModelProcessorConfig type='Winter'><Height>2.0</Height></ModelProcessorConfig>
  <JointOrder><Joint name='BPx_joint'/><Joint name='BTSegment_joint'/></JointOrder>
  <MotionFrames>
    <MotionFrame><Timestep>0</Timestep><RootPosition>1000 0 500</RootPosition><RootRotation>0 0 0</RootRotation>
      <JointPosition>0 0</JointPosition></MotionFrame>
    <MotionFrame><Timestep>0.01</Timestep><RootPosition>1000 0 500</RootPosition><RootRotation>0 0 {yaw}</RootRotation>
      <JointPosition>{angle} 0</JointPosition></MotionFrame>
  </MotionFrames>
</Motion></MMM>
"""


def test_closed_form_chain(tmp_path):
    (tmp_path / "model.xml").write_text(MODEL)
    (tmp_path / "m_mmm.xml").write_text(MOTION.format(angle=math.pi / 2, yaw=math.pi / 2))
    model = read_mmm_model(tmp_path / "model.xml")
    # BT has no child and only a DOF: it stays a joint; the root has no DOF of its own
    assert model.joint_names == ["root", "BP", "BT"]
    mot = mmm_motion(model, read_mmm_motion(tmp_path / "m_mmm.xml"))
    assert mot.fps == pytest.approx(100.0)
    P = mot.positions().numpy()
    # frame 0, Z up: root (1, 0, 0.5) m; BP 0.1 m * height 2 above; BT another 0.4 m
    # Y up is (x, z, -y)
    assert np.allclose(P[0], [[1, 0.5, 0], [1, 0.7, 0], [1, 1.1, 0]], atol=1e-9)
    # frame 1: yaw 90 deg about Z, then BP rotates 90 deg about its x: the BP -> BT segment (0, 0, 0.4)
    # becomes Rz(90) Rx(90) (0, 0, 0.4) = Rz(90) (0, -0.4, 0) = (0.4, 0, 0) in Z-up
    bt_zup = np.array([1.0, 0.0, 0.7]) + np.array([0.4, 0.0, 0.0])
    assert np.allclose(P[1, 2], [bt_zup[0], bt_zup[2], -bt_zup[1]], atol=1e-9)


def test_root_rotation_is_roll_pitch_yaw(tmp_path):
    """RootRotation (roll, pitch, yaw) = Rz(yaw) Ry(pitch) Rx(roll), checked against scipy (intrinsic ZYX)."""
    from scipy.spatial.transform import Rotation

    from mofusion.formats.mmm import Z_UP_TO_Y_UP

    roll, pitch, yaw = 0.3, -0.5, 1.2
    text = MOTION.format(angle=0.0, yaw=yaw).replace(f"<RootRotation>0 0 {yaw}</RootRotation>",
                                                     f"<RootRotation>{roll} {pitch} {yaw}</RootRotation>")
    (tmp_path / "model.xml").write_text(MODEL)
    (tmp_path / "m_mmm.xml").write_text(text)
    mot = mmm_motion(read_mmm_model(tmp_path / "model.xml"), read_mmm_motion(tmp_path / "m_mmm.xml"))
    R_zup = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    C = Z_UP_TO_Y_UP
    assert np.allclose(mot.rotations[1, 0].numpy(), C @ R_zup @ C.T, atol=1e-9)
    # and the chain above the root follows it: BP sits 0.2 m along the rotated z axis
    P = mot.positions()[1].numpy()
    assert np.allclose(P[1] - P[0], C @ (R_zup @ [0, 0, 0.2]), atol=1e-9)


def test_bad_motion_names_the_file(tmp_path):
    (tmp_path / "bad_mmm.xml").write_text(MOTION.format(angle="oops", yaw=0))
    with pytest.raises(MmmError, match="bad_mmm.xml.*frame 1.*JointPosition"):
        read_mmm_motion(tmp_path / "bad_mmm.xml")
    (tmp_path / "trunc_mmm.xml").write_text(MOTION.format(angle=0, yaw=0)[:300])
    with pytest.raises(MmmError, match="trunc_mmm.xml"):
        read_mmm_motion(tmp_path / "trunc_mmm.xml")


@pytest.mark.shared_data
def test_real_kit_sample_walks_forward():
    root = shared_path("kit-ml", "mmm-sample")
    model = read_mmm_model(root / "mmm_model.xml")
    mot = mmm_motion(model, read_mmm_motion(root / "00001_mmm.xml"))
    assert mot.num_frames == 378 and mot.fps == pytest.approx(100.0)
    P = mot.positions()
    groups = mot.skeleton.groups
    assert {mot.skeleton.joint_names[j] for j in groups["left_leg"]} >= {"L_H", "L_K", "L_A"}
    # "A person is walking forwards": the body's forward direction agrees with its travel
    fwd = mot.skeleton.forward(P).mean(0)
    travel = P[-1, 0] - P[0, 0]
    assert float(travel[[0, 2]].norm()) > 1.0
    assert float((fwd[[0, 2]] @ travel[[0, 2]]) / travel[[0, 2]].norm()) > 0.9
    # standing on the floor, Y up: feet low, head high
    assert float(P[:, groups["head"]][..., 1].min()) > float(P[:, groups["left_leg"][-1]][..., 1].max()) + 1.0
