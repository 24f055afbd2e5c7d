"""KIT's MMM format: the reference model (Simox robot XML) and MMM motion XML.

The MMM model is a tree of ``RobotNode`` elements. A node has an optional fixed
``Transform`` (4x4, translation in mm, for a 1 m tall subject) and an optional
one-axis joint: ``revolute`` about ``axis`` (radians) or ``prismatic`` (ignored:
the motions do not drive them). A motion gives, per frame, ``RootPosition``
(mm, world, Z up), ``RootRotation`` (roll, pitch, yaw in radians: R = Rz Ry Rx)
and ``JointPosition``: one angle per name of ``JointOrder``.

:func:`mmm_skeleton` folds the model into a :class:`Skeleton`: a node with a
fixed transform starts a joint; the revolute nodes that follow it without a
transform of their own (``LSx -> LSz -> LSy``) become that joint's one local
rotation, composed in chain order. Fingers and eyes are dropped. Translations
are scaled by the subject's height (``ModelProcessorConfig/Height``) and
converted to metres; the world is turned from Z up to this project's Y up by a
-90 degree rotation about X, applied to the root.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from mofusion.errors import MoFusionError
from mofusion.geometry import euler_to_matrix, rotation_about_axis
from mofusion.skeleton.motion import Motion
from mofusion.skeleton.skeleton import Skeleton

#: node-name fragments of the subtrees that are dropped (not body joints)
_DROPPED = ("Finger", "Eye")
#: Z up (MMM) -> Y up (ours): (x, y, z) -> (x, z, -y)
Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


class MmmError(MoFusionError):
    """A malformed MMM model or motion file; the message names the file."""

    def __init__(self, path, message: str):
        super().__init__(f"{path}: {message}")


@dataclass
class _Node:
    name: str
    translation: np.ndarray  # (3,) mm at height 1
    rotation: np.ndarray  # (3, 3) fixed rotation
    axis: np.ndarray | None  # revolute axis or None
    children: list[str]


@dataclass
class MmmModel:
    """The parsed reference model: the folded joint tree, before height scaling.

    Attributes:
        joint_names: (J,) joint names, parents first; side prefixes ``L_`` / ``R_``.
        parents: (J,) parent indices.
        offsets: (J, 3) offsets in mm for a 1 m subject, MMM axes (Z up).
        fixed: (J, 3, 3) fixed rotation of each joint's first node.
        dofs: per joint, the (MMM node name, axis (3,)) revolute DOFs in chain order.
        end_sites: joint name -> end-site offset (mm at 1 m, MMM axes) of a pruned DOF-less leaf.
    """

    joint_names: list[str]
    parents: list[int]
    offsets: np.ndarray
    fixed: np.ndarray
    dofs: list[list[tuple[str, np.ndarray]]]
    end_sites: dict[str, np.ndarray]
    path: str = ""


def _joint_name(node: str) -> str:
    base = node.replace("_joint", "")
    for suffix in ("Segment", "segment"):
        base = base.replace(suffix, "")
    # MMM prefixes the side with one letter (LS, RK) or the word (LeftHand)
    for word, tag in (("Left", "L_"), ("Right", "R_")):
        if base.startswith(word):
            return tag + base[len(word):]
    if len(base) >= 2 and base[0] in "LR" and base[1].isupper():
        return base[0] + "_" + base[1:]
    return base


def _xml_root(path: Path, what: str) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except (OSError, ET.ParseError) as e:
        raise MmmError(path, f"cannot read the {what}: {e}") from e


def read_mmm_model(path: str | os.PathLike) -> MmmModel:
    """Parse the MMM reference model (``mmm.xml``) into a folded joint tree."""
    path = Path(path)
    root = _xml_root(path, "MMM model")
    nodes: dict[str, _Node] = {}
    for el in root.iter("RobotNode"):
        name = el.get("name")
        tr, rot = np.zeros(3), np.eye(3)
        m = el.find("Transform/Matrix4x4")
        if m is not None:
            try:
                rows = np.array([[float(m.find(f"row{i}").get(f"c{j}")) for j in range(1, 5)] for i in range(1, 5)])
            except (AttributeError, TypeError, ValueError) as e:
                raise MmmError(path, f"node {name!r}: bad Matrix4x4 ({e})") from e
            tr, rot = rows[:3, 3], rows[:3, :3]
        axis = None
        j = el.find("Joint")
        if j is not None and j.get("type") == "revolute":
            a = j.find("axis")
            axis = np.array([float(a.get(k)) for k in "xyz"]) if a is not None else None
        nodes[name] = _Node(name, tr, rot, axis, [c.get("name") for c in el.findall("Child")])
    start = root.get("RootNode")
    if start not in nodes:
        raise MmmError(path, f"root node {start!r} is not defined")

    names, parents, offsets, fixed, dofs = [], [], [], [], []

    def visit(node_name: str, parent: int, pending: np.ndarray):
        node = nodes.get(node_name)
        if node is None:
            raise MmmError(path, f"child {node_name!r} is not defined")
        if any(d in node_name for d in _DROPPED):
            return
        has_transform = bool(np.any(node.translation) or not np.allclose(node.rotation, np.eye(3)))
        if parent < 0 or has_transform:
            names.append(_joint_name(node_name) if parent >= 0 else "root")
            parents.append(parent)
            offsets.append(pending + node.translation)
            fixed.append(node.rotation)
            dofs.append([])
            me = len(names) - 1
        else:
            me = parent
        # the root's own revolute (a yaw about z) is driven by RootRotation, not JointPosition
        if node.axis is not None and parent >= 0:
            dofs[me].append((node_name, node.axis))
        for c in node.children:
            visit(c, me, np.zeros(3))

    visit(start, -1, np.zeros(3))
    # leaf joints without DOFs (hand tips, head top, foot height/length markers) become end sites
    # of their parent; repeat, because removing one can leave its parent a DOF-less leaf
    end_sites: dict[str, np.ndarray] = {}
    while True:
        has_child = set(parents)
        leaf = [j for j in range(1, len(names)) if j not in has_child and not dofs[j]]
        if not leaf:
            break
        for j in leaf:
            parent = names[parents[j]]
            end_sites.pop(names[j], None)
            if parent not in end_sites or np.linalg.norm(offsets[j]) > np.linalg.norm(end_sites[parent]):
                end_sites[parent] = offsets[j]
        keep = [j for j in range(len(names)) if j not in leaf]
        remap = {old: new for new, old in enumerate(keep)}
        names = [names[j] for j in keep]
        parents = [remap[parents[j]] if parents[j] >= 0 else -1 for j in keep]
        offsets, fixed, dofs = [offsets[j] for j in keep], [fixed[j] for j in keep], [dofs[j] for j in keep]
    return MmmModel(names, parents, np.array(offsets), np.array(fixed), dofs, end_sites, str(path))


@dataclass
class MmmMotion:
    """One MMM motion: raw values as in the file.

    Attributes:
        joint_order: DOF names of ``JointPosition`` columns.
        root_position: (N, 3) mm, Z up.
        root_rotation: (N, 3) roll, pitch, yaw (rad).
        joint_angles: (N, K) radians.
        timesteps: (N,) seconds.
        height: subject height in metres.
    """

    joint_order: list[str]
    root_position: np.ndarray
    root_rotation: np.ndarray
    joint_angles: np.ndarray
    timesteps: np.ndarray
    height: float
    path: str = ""

    @property
    def fps(self) -> float:
        if len(self.timesteps) < 2:
            return 100.0
        return float(1.0 / np.median(np.diff(self.timesteps)))


def _floats(text: str | None, n: int, path, frame: int, what: str) -> np.ndarray:
    try:
        v = np.array((text or "").split(), dtype=np.float64)
    except ValueError as e:
        raise MmmError(path, f"frame {frame}: {what}: {e}") from e
    if v.size != n:
        raise MmmError(path, f"frame {frame}: {what} has {v.size} values, expected {n}")
    return v


def read_mmm_motion(path: str | os.PathLike) -> MmmMotion:
    """Parse an MMM motion file (``<id>_mmm.xml``); the first ``Motion`` element is read."""
    path = Path(path)
    mot = _xml_root(path, "MMM motion").find("Motion")
    if mot is None:
        raise MmmError(path, "no <Motion> element")
    order = [j.get("name") for j in mot.findall("JointOrder/Joint")]
    h = mot.find("ModelProcessorConfig/Height")
    height = float(h.text) if h is not None and h.text else 1.0
    frames = mot.findall("MotionFrames/MotionFrame")
    if not frames:
        raise MmmError(path, "no <MotionFrame> elements")
    N, K = len(frames), len(order)
    pos, rot, ang, ts = np.zeros((N, 3)), np.zeros((N, 3)), np.zeros((N, K)), np.zeros(N)
    for i, f in enumerate(frames):
        pos[i] = _floats(f.findtext("RootPosition"), 3, path, i, "RootPosition")
        rot[i] = _floats(f.findtext("RootRotation"), 3, path, i, "RootRotation")
        ang[i] = _floats(f.findtext("JointPosition"), K, path, i, "JointPosition")
        ts[i] = _floats(f.findtext("Timestep"), 1, path, i, "Timestep")[0]
    return MmmMotion(order, pos, rot, ang, ts, height, str(path))


def mmm_skeleton(model: MmmModel, height: float) -> Skeleton:
    """The folded model as a :class:`Skeleton` in metres, Y up, for a subject ``height`` m tall."""
    k = height / 1000.0
    off = (model.offsets * k) @ Z_UP_TO_Y_UP.T
    ends = {model.joint_names.index(n): (v * k) @ Z_UP_TO_Y_UP.T for n, v in model.end_sites.items()}
    return Skeleton(model.joint_names, model.parents, off, end_sites=ends, unit=1.0, name="kit-mmm")


def mmm_motion(model: MmmModel, motion: MmmMotion, name: str = "") -> Motion:
    """FK-ready :class:`Motion` (Y up, metres) of an MMM motion on the folded model.

    Local rotation of a joint = its fixed rotation, then its revolute DOFs in
    chain order; angles a motion does not list stay 0. The rotations are
    expressed in the Y-up frame by conjugating with the axis change ``C``:
    ``R' = C R C^T``, and the root gets ``C Rz(yaw) Ry(pitch) Rx(roll) C^T``.
    """
    N = motion.root_position.shape[0]
    col = {n: k for k, n in enumerate(motion.joint_order)}
    J = len(model.joint_names)
    C = torch.as_tensor(Z_UP_TO_Y_UP)
    R = torch.as_tensor(model.fixed).expand(N, J, 3, 3).clone()
    ang = torch.as_tensor(motion.joint_angles)
    for j, dofs in enumerate(model.dofs):
        for node, axis in dofs:
            if node in col:
                Rj = rotation_about_axis(torch.as_tensor(axis).expand(N, 3), ang[:, col[node]])
                R[:, j] = R[:, j] @ Rj
    # roll, pitch, yaw: R = Rz(yaw) Ry(pitch) Rx(roll) = intrinsic "ZYX" with angles (yaw, pitch, roll)
    rpy = torch.as_tensor(motion.root_rotation)
    R0 = euler_to_matrix(torch.rad2deg(rpy[:, [2, 1, 0]]), "ZYX")
    R[:, 0] = R0 @ R[:, 0]
    R = C @ R @ C.T
    skel = mmm_skeleton(model, motion.height)
    trans = torch.as_tensor(skel.offsets).expand(N, J, 3).clone()
    trans[:, 0] = (torch.as_tensor(motion.root_position) / 1000.0) @ C.T
    return Motion(skel, R, trans, fps=motion.fps, name=name)
