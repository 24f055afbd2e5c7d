"""Body-part editing: selections and masks, per-feature in-painting keeping known features exactly, and
the command on native skeletons read back by joint name with an independent reader."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mofusion.cli.main import main
from mofusion.errors import ConfigError
from mofusion.motion.features import FeatureSpec
from mofusion.skeleton import canonical_skeleton
from mofusion.tasks.edit import edit, edit_mask, feature_mask, select_joints
from tests.conftest import shared_path


def test_selections_by_group_union_and_name_with_errors_listing_the_valid_ones():
    sk = canonical_skeleton()
    arm, traj = select_joints(sk, ["left_arm"])
    assert [sk.joint_names[j] for j in arm] == ["L_collar", "L_shoulder", "L_elbow", "L_wrist"] and not traj
    up, _ = select_joints(sk, ["upper_body"])
    assert set(arm) < set(up) and sk.joint_names.index("L_knee") not in up
    j, traj = select_joints(sk, ["R_knee", "trajectory"])
    assert j == [sk.joint_names.index("R_knee")] and traj
    with pytest.raises(ConfigError, match="parts: root, left_leg.*joints: pelvis"):
        select_joints(sk, ["left_wing"])


def test_feature_mask_joins_rotation_and_position_and_moves_descendants():
    sk = canonical_skeleton()
    spec = FeatureSpec(22)
    e = sk.joint_names.index("L_elbow")
    m = feature_mask(sk, [e])
    r0, p0 = spec.rotations.start, spec.positions.start
    assert m[r0 + 6 * e: r0 + 6 * e + 6].all() and m[p0 + 3 * e: p0 + 3 * e + 3].all()
    w = sk.joint_names.index("L_wrist")
    assert m[p0 + 3 * w: p0 + 3 * w + 3].all() and not m[r0 + 6 * w: r0 + 6 * w + 6].any()  # moves, keeps its rotation
    assert not m[spec.root_position].any() and not m[spec.root_velocity].any()
    assert int(m.sum()) == 6 + 3 * 2
    t = feature_mask(sk, [], trajectory=True)
    assert t[spec.root_position].all() and t[spec.root_velocity].all() and int(t.sum()) == 6
    em = edit_mask(10, range(3, 6), m)
    assert em[3:6].equal(m.expand(3, -1)) and not em[:3].any() and not em[6:].any()
    with pytest.raises(ConfigError, match="no frame inside"):
        edit_mask(10, range(20, 30), m)


def test_per_feature_inpainting_returns_the_known_features_exactly(tiny_text_ckpt):
    from mofusion.stages.checkpoint import load_stage
    from mofusion.tasks.inpainting import KnownFrames, inpaint

    m = load_stage(tiny_text_ckpt, expect="pretrain")
    D = m.backbone.feature_dim
    x = torch.randn(1, 12, D, generator=torch.Generator().manual_seed(0))
    resynth = edit_mask(12, range(4, 9), feature_mask(m.skeleton, select_joints(m.skeleton, ["right_arm"])[0]))
    known = KnownFrames(x, ~resynth[None])
    net = m.eval_denoiser()
    fm = torch.ones(1, 12, dtype=torch.bool)
    for step0 in (False, True):
        y = inpaint(lambda a, t, c: net(a, t, fm, None), m._sampler(5, "respaced"), known, "vanilla", step0=step0,
                    generator=torch.Generator().manual_seed(1))
        assert torch.equal(y[~resynth[None]], x[~resynth[None]])  # the sampler's own output, no mask applied after
        assert not torch.allclose(y[resynth[None]], x[resynth[None]])
    out = edit(m, x[0], resynth, steps=3, text="a person waves", guidance=2.0, generator=torch.Generator().manual_seed(2))
    assert torch.equal(out[~resynth], x[0][~resynth])
    # delta editing: the same guarantee, and the edited channels differ from the RePaint-style edit's
    d = edit(m, x[0], resynth, steps=3, postprocessor="delta", generator=torch.Generator().manual_seed(2))
    assert torch.equal(d[~resynth], x[0][~resynth]) and not torch.allclose(d[resynth], out[resynth])
    with pytest.raises(Exception, match="vanilla, repaint or delta"):
        edit(m, x[0], resynth, steps=3, postprocessor="slerp")


def _channels_by_name(path):
    from mofusion.formats.bvh import read_bvh

    d = read_bvh(path)
    return {n: d.joint_channels(j) for j, n in enumerate(d.names)}, d


@pytest.mark.parametrize("clip,joints,frames", [
    (("bandai-namco", "dataset-2", "data", "dataset-2_walk_normal_006.bvh"), "left_arm", (30, 90)),
    (("cmu-xia", "xia_test", "angry_13_000.bvh"), "right_leg,trajectory", (20, 100)),
])
def test_edit_command_copies_every_unselected_channel_and_frame(tmp_path, tiny_text_ckpt, clip, joints, frames):
    from mofusion.formats.bvh_motion import load_bvh
    from mofusion.tasks.edit import TRAJECTORY
    from tests.bvh_oracle import world_by_name

    src = shared_path(*clip)
    out = tmp_path / "edit.bvh"
    a, b = frames
    assert main(["edit", "--ckpt", str(tiny_text_ckpt), "--bvh", str(src), "--joints", joints, "--frames", f"{a}-{b}",
                 "--text", "a person waves", "--steps", "3", "--out", str(out)]) == 0
    before, _ = _channels_by_name(src)
    after, _ = _channels_by_name(out)
    sk = load_bvh(src).skeleton
    names = joints.split(",")
    sel, traj = select_joints(sk, [n for n in names if n != TRAJECTORY] + ([TRAJECTORY] if TRAJECTORY in names else []))
    sel_names = {sk.joint_names[j] for j in sel}
    outside = np.r_[0:a, b + 1:len(before[sk.joint_names[0]])]
    for n, v in before.items():
        assert np.array_equal(after[n][outside], v[outside]), n  # every frame outside the range, every joint
        if n not in sel_names and not (traj and n in (sk.joint_names[0], list(before)[0])):
            assert np.array_equal(after[n], v), n  # every channel of an unselected joint
    assert any(not np.allclose(after[n][a:b + 1], before[n][a:b + 1]) for n in sel_names)
    # the independent reader: joints outside the edited subtrees do not move in world space
    w0, w1 = world_by_name(src), world_by_name(out)
    moved = {sk.joint_names[k] for j in sel for k in sk.subtree(j)}
    for n in w0:
        if n not in moved and not traj:
            np.testing.assert_allclose(w1[n], w0[n], rtol=1e-6, atol=1e-4, err_msg=n)  # bvhio is float32
    assert main(["edit", "--ckpt", str(tiny_text_ckpt), "--bvh", str(src), "--joints", "left_wing", "--frames",
                 "0-5", "--out", str(tmp_path / "x.bvh")]) == 2


def test_meet_borders_removes_a_constant_offset_exactly(tmp_path):
    """An edit that is the clip with one constant extra rotation on its selected joints: the border offsets
    are that rotation's inverse on both sides, so meeting the borders gives back the clip (scipy oracle)."""
    from scipy.spatial.transform import Rotation

    from mofusion.formats.bvh_motion import load_bvh
    from mofusion.tasks.edit import meet_borders
    from tests.conftest import write_lafan1_like

    src = load_bvh(write_lafan1_like(tmp_path / "a.bvh", frames=40))
    sel = [3, 7]
    Q = torch.as_tensor(Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix(), dtype=src.rotations.dtype)
    R = src.rotations.clone()
    R[:, sel] = Q @ R[:, sel]
    edited = type(src)(src.skeleton, R, src.translations.clone(), fps=src.fps)
    span = range(10, 30)
    out = meet_borders(edited, src, sel, span, blend_s=0.0)  # position only
    torch.testing.assert_close(out.rotations[span.start:span.stop, sel], src.rotations[span.start:span.stop, sel],
                               atol=1e-6, rtol=0)
    # outside the span and on unselected joints nothing moves
    assert torch.equal(out.rotations[:10], edited.rotations[:10])
    others = [j for j in range(src.skeleton.num_joints) if j not in sel]
    assert torch.equal(out.rotations[:, others], edited.rotations[:, others])
    # different offsets at the two borders: the span meets each border's kept frame's value continuously
    R2 = src.rotations.clone()
    ramp = torch.as_tensor(Rotation.from_rotvec(np.linspace([0, 0, 0], [0, 0.6, 0], 40)).as_matrix(),
                           dtype=src.rotations.dtype)
    R2[:, sel] = ramp[:, None] @ R2[:, sel]
    out2 = meet_borders(type(src)(src.skeleton, R2, src.translations.clone(), fps=src.fps), src, sel, span,
                        blend_s=0.0)
    step_in = (out2.rotations[10, sel] - src.rotations[9, sel]).abs().max()
    assert step_in < (R2[10, sel] - src.rotations[9, sel]).abs().max()


def test_meet_borders_velocity_blend_meets_the_kept_frames_step(tmp_path):
    """``blend_s`` > 0: an edit turning at its own rate gets, at each border, the per-frame rotation step of
    the two kept frames beside it (scipy oracle for the steps; the file keeps the frames outside the span),
    the root's positions too (trajectory); the middle of the span is the position-met edit alone."""
    from scipy.spatial.transform import Rotation

    from mofusion.formats.bvh_motion import load_bvh
    from mofusion.tasks.edit import meet_borders
    from tests.conftest import write_lafan1_like

    src = load_bvh(write_lafan1_like(tmp_path / "a.bvh", frames=60))
    sel = [3, 7]
    spin = torch.as_tensor(Rotation.from_rotvec(np.linspace([0, 0, 0], [0.9, 0.4, -0.3], 60)).as_matrix(),
                           dtype=src.rotations.dtype)
    R = src.rotations.clone()
    R[:, sel] = spin[:, None] @ R[:, sel]
    T = src.translations.clone()
    T[:, 0] += torch.linspace(0, 0.5, 60, dtype=T.dtype)[:, None] * torch.tensor([1.0, 0.0, 0.5], dtype=T.dtype)
    edited = type(src)(src.skeleton, R, T, fps=src.fps)
    span = range(20, 40)
    out = meet_borders(edited, src, sel, span, trajectory=True, blend_s=0.25)

    def step(Ra, Rb):
        return Rotation.from_matrix(Rb.numpy()) * Rotation.from_matrix(Ra.numpy()).inv()

    Ro, Rs = out.rotations, src.rotations
    for j in sel:
        assert (step(Rs[19, j], Ro[20, j]) * step(Rs[18, j], Rs[19, j]).inv()).magnitude() < 1e-6, j
        assert (step(Ro[39, j], Rs[40, j]) * step(Rs[40, j], Rs[41, j]).inv()).magnitude() < 1e-6, j
    To, Ts = out.translations[:, 0], src.translations[:, 0]
    torch.testing.assert_close(To[20] - Ts[19], Ts[19] - Ts[18], atol=1e-9, rtol=0)
    torch.testing.assert_close(Ts[40] - To[39], Ts[41] - Ts[40], atol=1e-9, rtol=0)
    plain = meet_borders(edited, src, sel, span, trajectory=True, blend_s=0.0)
    assert (step(Rs[19, sel[0]], plain.rotations[20, sel[0]]) * step(Rs[18, sel[0]], Rs[19, sel[0]]).inv()).magnitude() > 1e-3
    torch.testing.assert_close(out.rotations[30, sel], plain.rotations[30, sel], atol=1e-12, rtol=0)


def test_meet_borders_velocity_blend_leaves_no_jitter_at_the_edges(tmp_path):
    """An edit that jitters frame to frame (±0.05 rad about one axis, alternating) on a clip turning at a
    constant rate: near each border the blend follows the kept frames continued at that rate, so the change of
    step at the edge frames is a small fraction of the jitter's (scipy oracle), while the middle of the span
    is the edit's own; position-only meeting leaves the jitter there."""
    from scipy.spatial.transform import Rotation

    from mofusion.formats.bvh_motion import load_bvh
    from mofusion.tasks.edit import meet_borders
    from tests.conftest import write_lafan1_like

    src = load_bvh(write_lafan1_like(tmp_path / "a.bvh", frames=60))
    sel = [3, 7]
    spin = torch.as_tensor(Rotation.from_rotvec(np.linspace([0, 0, 0], [1.2, 0.3, -0.6], 60)).as_matrix(),
                           dtype=src.rotations.dtype)
    R = src.rotations.clone()
    R[:, sel] = spin[:, None]  # every selected joint turns at a constant rate
    src = type(src)(src.skeleton, R, src.translations.clone(), fps=src.fps)
    sign = torch.tensor([(-1.0) ** f for f in range(60)], dtype=R.dtype)
    jit = torch.as_tensor(Rotation.from_rotvec(np.outer(sign.numpy() * 0.05, [0.0, 1.0, 0.0])).as_matrix(), dtype=R.dtype)
    span = range(20, 40)
    Re = R.clone()  # jitter inside the span only: the frames outside it are the clip's, as every caller writes
    Re[span.start:span.stop, sel] = jit[span.start:span.stop, None] @ R[span.start:span.stop, sel]
    edited = type(src)(src.skeleton, Re, src.translations.clone(), fps=src.fps)

    def accel(out, f, j):  # change of per-frame step at frame f (rad)
        r = [Rotation.from_matrix(out.rotations[g, j].numpy()) for g in (f - 1, f, f + 1)]
        return ((r[2] * r[1].inv()) * (r[1] * r[0].inv()).inv()).magnitude()

    out = meet_borders(edited, src, sel, span, blend_s=0.25)
    plain = meet_borders(edited, src, sel, span, blend_s=0.0)
    for j in sel:
        for f in (19, 20, 21, 38, 39, 40):  # the frames around each border
            assert accel(out, f, j) < 0.02, (j, f, accel(out, f, j))
        assert max(accel(plain, f, j) for f in (20, 21, 38, 39)) > 0.15  # the jitter, about 0.2 rad
        assert accel(out, 30, j) > 0.15  # the middle is the edit's own
