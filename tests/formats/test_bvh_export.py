"""What our BVH writer emits, read back by name with independent readers (bvhio; Blender where installed).

The canonical skeleton is stored in SMPL order, which is not the depth-first order a HIERARCHY nests
joints in; a writer that nested depth first but wrote channel values in memory order scrambled every
such file while every in-memory check passed. These tests build skeletons in orders that are not depth
first and compare world positions joint by joint, by name, on the file.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from mofusion.errors import BvhError
from mofusion.formats.bvh import BvhData, depth_first_order, read_bvh, write_bvh
from mofusion.geometry import euler_to_matrix
from mofusion.skeleton import Motion, Skeleton, canonical_skeleton
from mofusion.formats.bvh_motion import load_bvh, motion_from_bvh, save_bvh
from mofusion.skeleton.retarget import RetargetPlan, retarget
from tests.bvh_oracle import angle_deg, blender_world, bone_errors, foot_floor, names_in_file, plan_bones, world_by_name
from tests.conftest import cmu_files

POS = ("Xposition", "Yposition", "Zposition")
ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")


def random_motion(seed: int, frames: int = 12) -> Motion:
    """A random tree stored in a random topological order (parents first, not depth first), random
    channel layouts (positions on some non-root joints), random smooth motion; centimetre-like units."""
    rng = np.random.default_rng(seed)
    J = int(rng.integers(6, 30))
    parents = [-1] + [int(rng.integers(0, j)) for j in range(1, J)]
    offsets = rng.uniform(-30, 30, (J, 3))
    offsets[0] = 0
    translated = [True] + [bool(rng.random() < 0.15) for _ in range(J - 1)]
    channels = []
    for j in range(J):
        rot = tuple(f"{a}rotation" for a in ORDERS[rng.integers(6)])
        if translated[j]:
            ch = list(POS + rot)
            rng.shuffle(ch)
            channels.append(tuple(ch))
        else:
            channels.append(rot)
    skel = Skeleton(joint_names=[f"j{seed}_{k}" for k in range(J)], parents=parents, offsets=offsets,
                    translated=tuple(translated), channels=tuple(channels), unit=0.01, name=f"random{seed}")
    eul = torch.as_tensor(rng.uniform(-170, 170, (frames, J, 3)))
    R = torch.empty(frames, J, 3, 3, dtype=torch.float64)
    for j, ch in enumerate(channels):
        order = "".join(c[0] for c in ch if c.endswith("rotation"))
        R[:, j] = euler_to_matrix(eul[:, j], order)
    trans = skel.translations(frames).clone()
    moving = torch.as_tensor(translated)
    trans[:, moving] += torch.as_tensor(rng.normal(0, 5, (frames, int(moving.sum()), 3)))
    return Motion(skel, R, trans, fps=30.0, name=f"random{seed}")


def _by_name(motion: Motion) -> dict[str, np.ndarray]:
    P = motion.positions().numpy()
    return {n: P[:, k] for k, n in enumerate(motion.skeleton.joint_names)}


def _extent(world: dict[str, np.ndarray]) -> float:
    P = np.stack(list(world.values()), 1)
    return float(np.ptp(P.reshape(-1, 3), axis=0).max())


def assert_same_by_name(expected: dict[str, np.ndarray], got: dict[str, np.ndarray], rel: float = 1e-5):
    assert set(got) == set(expected), sorted(set(got) ^ set(expected))
    tol = rel * _extent(expected)
    worst = max(expected, key=lambda n: np.abs(got[n] - expected[n]).max())
    err = np.abs(got[worst] - expected[worst]).max()
    assert err <= tol, f"joint {worst!r} off by {err:.3g} (tolerance {tol:.3g})"


def test_random_trees_in_any_order_read_back_by_name(tmp_path):
    not_depth_first = 0
    for seed in range(12):
        m = random_motion(seed)
        parents = list(m.skeleton.parents)
        not_depth_first += depth_first_order(parents) != list(range(len(parents)))
        out = tmp_path / f"r{seed}.bvh"
        save_bvh(out, m)
        expected = _by_name(m)
        assert_same_by_name(expected, world_by_name(out))  # bvhio
        ours = motion_from_bvh(read_bvh(out), collapse_root=False)
        assert list(ours.skeleton.joint_names) == names_in_file(out)  # the reader gives file order
        assert_same_by_name(expected, _by_name(ours))
        # and the reader's clip, put back in memory order by name, is the written one
        back = ours.conformed(m.skeleton)
        assert torch.allclose(back.positions(), m.positions(), atol=1e-4)
    assert not_depth_first >= 10  # the test exercises the case that was broken


def test_canonical_skeleton_file_by_name(tmp_path):
    skel = canonical_skeleton()
    assert depth_first_order(skel.parents) != list(range(skel.num_joints))  # SMPL order is not depth first
    rng = np.random.default_rng(0)
    R = euler_to_matrix(torch.as_tensor(rng.uniform(-60, 60, (20, 22, 3))), "ZYX")
    trans = skel.translations(20, torch.as_tensor(rng.normal(0, 0.3, (20, 3))) + torch.tensor([0, 0.9, 0.0]))
    m = Motion(skel, R, trans, fps=30.0, name="c")
    out = tmp_path / "c.bvh"
    save_bvh(out, m)
    assert names_in_file(out)[:5] == ["pelvis", "L_hip", "L_knee", "L_ankle", "L_foot"]
    assert_same_by_name(_by_name(m), world_by_name(out))
    back = load_bvh(out, unit="m").conformed(skel)
    assert back.skeleton.joint_names == skel.joint_names
    assert torch.allclose(back.positions(), m.positions(), atol=1e-5)


def test_conformed_names_what_differs():
    skel = canonical_skeleton()
    m = Motion(skel, torch.eye(3).expand(2, 22, 3, 3).double(), skel.translations(2), fps=30.0)
    other, _ = skel.reordered([skel.joint_names[k] for k in depth_first_order(skel.parents)])
    assert m.reordered(other.joint_names).conformed(skel).skeleton.joint_names == skel.joint_names
    lafan = Skeleton(joint_names=[n.replace("L_hip", "LeftUpLeg") for n in skel.joint_names], parents=skel.parents,
                     offsets=skel.offsets, name="x")
    from mofusion.errors import SkeletonError

    with pytest.raises(SkeletonError, match=r"in\.bvh.*missing \['LeftUpLeg'\], unexpected \['L_hip'\]"):
        m.conformed(lafan, what="in.bvh")
    with pytest.raises(SkeletonError, match="does not follow its parent"):
        skel.reordered(list(reversed(skel.joint_names)))


def test_retarget_command_file_equals_memory_by_name(tmp_path, capsys):
    from mofusion.cli.main import main

    src = [f for f in cmu_files() if f.stem == "neutral_01_000"][0]
    out = tmp_path / "n.bvh"
    assert main(["bvh", "retarget", str(src), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "bone directions of" in text and "worst pelvis->L_hip" in text
    m = load_bvh(src)
    plan = RetargetPlan.fit(m.skeleton, [m])
    mem = retarget(m, plan)
    assert_same_by_name(_by_name(mem), world_by_name(out))
    # bone directions on the file, by name, through bvhio: what the command reported
    errs = bone_errors(world_by_name(src), world_by_name(out), plan_bones(plan))
    mean = float(np.mean(list(errs.values())))
    assert f"mean {mean:.2f} deg" in text and mean < 3.0
    assert main(["bvh", "retarget", str(src), "--out", str(out), "--check", "0.5"]) == 3
    assert "check failed" in capsys.readouterr().err
    assert main(["bvh", "retarget", str(src), "--out", str(out), "--check", "3"]) == 0


@pytest.mark.parametrize("kind", ["mixamo", "cc"])
def test_production_rig_fixtures_retarget_through_the_file(kind, tmp_path, capsys):
    """Mixamo (65 joints, ``mixamorig:``) and Reallusion CC (legs under a pelvis child of the hip, twist
    bones, fingers, face) rigs with rest axes that are not the identity, driven by a real CMU clip."""
    from mofusion.cli.main import main
    from tests.rigs import write_rig

    src = [f for f in cmu_files() if f.stem == "angry_13_000"][0]
    rig, expected = write_rig(kind, src, tmp_path / f"{kind}.bvh", frames=90)
    skel = load_bvh(rig).skeleton
    assert skel.num_joints >= (65 if kind == "mixamo" else 85)
    assert depth_first_order(read_bvh(rig).parents) == list(range(read_bvh(rig).num_joints))
    plan = RetargetPlan.fit(skel, [load_bvh(rig)])
    assert plan.convention == kind and len(plan.mapping) == 22
    got = {plan.target.joint_names[t]: skel.joint_names[s] for t, s in plan.mapping.items()}
    assert {k: got[k] for k in expected} == expected
    # limb twist and share bones stay unmapped (CC names its neck joints NeckTwist01/02: no plain neck)
    assert not any(("Twist" in v and "NeckTwist" not in v) or "ShareBone" in v for v in got.values())
    out = tmp_path / f"{kind}_canonical.bvh"
    assert main(["bvh", "retarget", str(rig), "--out", str(out), "--check", "5"]) == 0
    capsys.readouterr()
    errs = bone_errors(world_by_name(rig), world_by_name(out), plan_bones(plan))
    assert len(errs) >= 17 and np.mean(list(errs.values())) < 5.0, errs
    # the rig's rest axes really are rotated: its zero pose is no pose (bones far from the clip's)
    zero = Motion(skel, torch.eye(3).expand(1, skel.num_joints, 3, 3).double(), skel.translations(1), fps=30.0)
    P0, P1 = zero.positions()[0].numpy(), load_bvh(rig).positions()[0].numpy()
    bones = [(p, k) for k, p in enumerate(skel.parents) if p >= 0 and np.linalg.norm(skel.offsets[k]) > 1e-6]
    off = [angle_deg(P0[k] - P0[p], P1[k] - P1[p]) for p, k in bones]
    assert np.median(off) > 30


def test_floor_of_retargeted_cmu_files(tmp_path):
    """The written file's feet meet the source's floor (scaled), and stand as high on contact frames."""
    from mofusion.run.retarget import retarget_file

    for f in [f for f in cmu_files() if f.stem in ("neutral_01_000", "angry_13_000", "sexy_01_001")]:
        out = tmp_path / f"{f.stem}.bvh"
        res = retarget_file(f, out)
        plan = res.plan
        feet = [(plan.source.joint_names[plan.mapping[t]], plan.target.joint_names[t]) for t in plan.target_feet()]
        fl = foot_floor(world_by_name(f), world_by_name(out), feet, res.source.fps, plan.scale)
        assert abs(fl["low_target"] - fl["low_source"]) <= 0.01, (f.stem, fl)
        assert fl["contact_frames"] > 20 and abs(fl["contact_target"] - fl["contact_source"]) <= 0.015, (f.stem, fl)


def test_writer_refuses_what_the_reader_would_reject(tmp_path):
    m = random_motion(0, frames=3)
    out = tmp_path / "keep.bvh"
    save_bvh(out, m)
    before = out.read_bytes()
    with pytest.raises(BvhError, match=r"keep\.bvh: cannot write a BVH with 0 frames"):
        save_bvh(out, m.slice(0, 0))
    bad = m.slice(0, 3)
    bad.translations = bad.translations.clone()
    bad.translations[1, 0, 0] = float("nan")
    with pytest.raises(BvhError, match="non-finite channel value at frame 1"):
        save_bvh(out, bad)
    assert out.read_bytes() == before and not list(tmp_path.glob(".*tmp*"))  # nothing lost, no debris
    # a frame time too small for 8 decimals is written exactly
    d = read_bvh(out)
    d.frame_time = 1e-300
    write_bvh(out, d)
    assert read_bvh(out).frame_time == 1e-300
    d.frame_time = float("inf")
    with pytest.raises(BvhError, match="frame time must be finite and positive"):
        write_bvh(out, d)
    with pytest.raises(BvhError, match="exactly one root"):
        write_bvh(out, BvhData(names=["a", "b"], parents=[-1, -1], offsets=np.zeros((2, 3)), channels=[(), ()],
                               end_sites={}, frame_time=0.1, motion=np.zeros((1, 0))))


@pytest.mark.skipif(shutil.which("blender") is None, reason="blender is not installed (Debian: apt-get install blender)")
def test_blender_imports_written_files_by_name(tmp_path):
    """Blender's own importer (the 'rU' mode of Debian's 3.4 patched at run time) on a random tree, the
    canonical skeleton and a retargeted clip: world positions by name."""
    from mofusion.run.retarget import retarget_file

    m = random_motion(3)
    a = tmp_path / "random.bvh"
    save_bvh(a, m)
    src = cmu_files()[-1]
    b = tmp_path / "retargeted.bvh"
    res = retarget_file(src, b)
    frames = [0, 5, 11]
    seen = blender_world([a, b], frames, tmp_path)
    assert_same_by_name({n: p[frames] for n, p in _by_name(m).items()}, seen[str(a)], rel=1e-4)
    assert_same_by_name({n: p[frames] for n, p in _by_name(res.written).items()}, seen[str(b)], rel=1e-4)
