"""The in-betweening protocol: helpers against scipy, normalisation, exact cases, and an independent
numpy re-implementation of the LaFAN1 reference benchmark on a LaFAN1-layout fixture."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation, Slerp

from mofusion.evaluation import inbetween as ib
from mofusion.geometry import quat_rotate
from tests.conftest import write_lafan1_like


def _wxyz(r: Rotation) -> np.ndarray:
    return np.roll(r.as_quat(), 1, axis=-1)


def test_slerp_and_continuity_against_scipy():
    rng = np.random.default_rng(0)
    r0, r1 = Rotation.random(50, random_state=1), Rotation.random(50, random_state=2)
    a, b = _wxyz(r0), _wxyz(r1)
    for w in (0.0, 0.3, 0.77, 1.0):
        ours = Rotation.from_quat(np.roll(ib.lafan1_slerp(a, b, w), -1, axis=-1))
        ref = Rotation.concatenate([Slerp([0, 1], Rotation.concatenate([r0[i], r1[i]]))([w]) for i in range(50)])
        assert np.allclose((ours * ref.inv()).magnitude(), 0, atol=1e-6)
    q = np.tile(a[:1], (6, 1)) * np.array([1, -1, 1, -1, -1, 1])[:, None]
    c = ib.continuous(q)
    assert np.all((c[1:] * c[:-1]).sum(-1) > 0) and np.allclose(np.abs(c), np.abs(q))
    del rng


def _fixture(tmp_path, n_clips=3):
    for s in (1, 2, 5):
        for k in range(n_clips):
            write_lafan1_like(tmp_path / f"walk{k}_subject{s}.bvh", frames=150, seed=10 * s + k)
    return tmp_path


def test_normalisation_centres_and_faces_plus_x(tmp_path):
    train, test, skel, fps = ib.lafan1_clips(_fixture(tmp_path))
    Q, X = ib.windows(test, 65, 40)
    for facing in ("skeleton", "lafan1"):
        nq, nx = ib.normalise(Q, X, skel, facing)
        assert np.allclose(nx[:, :, 0, [0, 2]].mean(1), 0, atol=1e-9)  # a turn about Y keeps the centring
        gq, gx = ib.quat_fk(nq, nx, skel.parents)
        if facing == "skeleton":
            f = skel.forward(torch.as_tensor(gx[:, 9])).numpy()
        else:
            f = quat_rotate(torch.as_tensor(gq[:, 9, 0]), torch.tensor([0.0, 1, 0]).expand(len(gq), 3)).numpy()
        f = f[:, [0, 2]] / np.linalg.norm(f[:, [0, 2]], axis=1, keepdims=True)
        assert np.allclose(f, [1, 0], atol=1e-6), facing


def test_windows_follow_the_reference_loop():
    c = ib.ClipArrays("c", np.zeros((130, 2, 4)), np.zeros((130, 2, 3)))
    Q, _ = ib.windows([c], 65, 40)
    assert Q.shape[0] == 2  # i = 0, 40 (80 + 65 = 145 >= 130)
    c = ib.ClipArrays("c", np.zeros((106, 2, 4)), np.zeros((106, 2, 3)))
    assert ib.windows([c], 65, 40)[0].shape[0] == 2  # 40 + 65 = 105 < 106


def test_interp_is_exact_on_an_interpolated_transition(tmp_path):
    train, test, skel, fps = ib.lafan1_clips(_fixture(tmp_path))
    bench = ib.Benchmark.build(train, test, skel, fps)
    n = 15
    q = bench.query(n)
    quats, root = ib.interpolation(q)
    bench.test_q[:, 10:10 + n] = quats  # make the truth an interpolation
    bench.test_x[:, 10:10 + n, 0] = root
    res = bench.evaluate({"interp": ib.interpolation}, lengths=(n,))
    assert res["interp"]["L2Q"][n] < 1e-9 and res["interp"]["L2P"][n] < 1e-9 and res["interp"]["NPSS"][n] < 1e-9


# ----------------------------------------------------------------------------- the reference, independently
def _ref_qmul(a, b):
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], -1)


def _ref_qrot(q, v):
    t = 2.0 * np.cross(q[..., 1:], v)
    return v + q[..., :1] * t + np.cross(q[..., 1:], t)


def _ref_fk(lq, lx, parents):
    gq, gx = [lq[..., :1, :]], [lx[..., :1, :]]
    for i in range(1, len(parents)):
        gx.append(_ref_qrot(gq[parents[i]], lx[..., i:i + 1, :]) + gx[parents[i]])
        gq.append(_ref_qmul(gq[parents[i]], lq[..., i:i + 1, :]))
    return np.concatenate(gq, -2), np.concatenate(gx, -2)


def _ref_benchmark(train, test, parents, n):
    """LaFAN1's benchmarks.py for Zero-Vel, written from the reference: windows, centring, facing on
    the root's local +Y at frame 9, quaternion FK, stats over (windows, time), L2Q / L2P."""
    def load(clips, window, offset):
        X, Q = [], []
        for c in clips:
            i = 0
            while i + window < len(c.quats):
                X.append(c.trans[i:i + window])
                Q.append(c.quats[i:i + window])
                i += offset
        X, Q = np.asarray(X), np.asarray(Q)
        xzs = np.mean(X[:, :, 0, ::2], axis=1, keepdims=True)
        X[:, :, 0, 0] -= xzs[..., 0]
        X[:, :, 0, 2] -= xzs[..., 1]
        gq, gx = _ref_fk(Q, X, parents)
        key = gq[:, 9:10, 0:1, :]
        fwd = np.array([1, 0, 1]) * _ref_qrot(key, np.array([0.0, 1.0, 0.0]))
        fwd /= np.linalg.norm(fwd, axis=-1, keepdims=True)
        # yrot = quat_between([1, 0, 0], fwd); apply its inverse to the global root
        half = fwd + np.array([1.0, 0, 0])
        half /= np.linalg.norm(half, axis=-1, keepdims=True)
        yrot = np.concatenate([np.sum(np.array([1.0, 0, 0]) * half, -1, keepdims=True),
                               np.cross(np.array([1.0, 0, 0]), half)], -1)
        inv = yrot * np.array([1, -1, -1, -1])
        Q[:, :, 0:1] = _ref_qmul(inv, Q[:, :, 0:1])
        X[:, :, 0:1] = _ref_qrot(inv, X[:, :, 0:1])
        return X, Q

    sx, sq = load(train, 50, 20)
    _, sgx = _ref_fk(sq, sx, parents)
    flat = sgx.reshape(sgx.shape[0], sgx.shape[1], -1).transpose(0, 2, 1)
    mean = flat.mean(axis=(0, 2), keepdims=True)
    std = flat.std(axis=(0, 2), keepdims=True)
    X, Q = load(test, 65, 40)
    gq, gx = _ref_fk(Q, X, parents)
    gt_q, gt_x = gq[:, 10:10 + n], gx[:, 10:10 + n]
    norm = lambda x: (x.reshape(x.shape[0], x.shape[1], -1).transpose(0, 2, 1) - mean) / std  # noqa: E731
    out = {}
    # Zero-Vel
    zq = np.repeat(Q[:, 9:10], n, 1)
    zx = X[:, 10:10 + n].copy()
    zx[:, :, 0] = X[:, 9:10, 0]
    # Interp: the reference's interpolate_local (lerp root, its quat_slerp on local quats)
    ws = np.linspace(0.0, 1.0, n + 2)[1:-1]
    a, b = Q[:, 9], Q[:, 10 + n]
    iq = []
    for w in ws:
        d = np.sum(a * b, -1)
        bb = np.where((d < 0)[..., None], -b, b)
        d = np.abs(d)
        lin = (1.0 - d) < 0.01
        om = np.arccos(np.clip(d, -1, 1))
        s0 = np.where(lin, 1 - w, np.sin((1 - w) * om) / np.where(lin, 1, np.sin(om)))
        s1 = np.where(lin, w, np.sin(w * om) / np.where(lin, 1, np.sin(om)))
        q = s0[..., None] * a + s1[..., None] * bb
        iq.append(q / np.linalg.norm(q, axis=-1, keepdims=True))
    ix = X[:, 10:10 + n].copy()
    ix[:, :, 0] = np.stack([X[:, 9, 0] + (X[:, 10 + n, 0] - X[:, 9, 0]) * w for w in ws], 1)
    for name, (mq, mx) in {"zero_vel": (zq, zx), "interp": (np.stack(iq, 1), ix)}.items():
        pq, px = _ref_fk(mq, mx, parents)
        out[name] = (np.mean(np.sqrt(np.sum((pq - gt_q) ** 2, axis=(2, 3)))),
                     np.mean(np.sqrt(np.sum((norm(px) - norm(gt_x)) ** 2, axis=1))))
    return out


def test_baselines_equal_an_independent_reference(tmp_path):
    train, test, skel, fps = ib.lafan1_clips(_fixture(tmp_path))
    bench = ib.Benchmark.build(train, test, skel, fps, facing="lafan1")
    res = bench.evaluate(ib.METHODS, lengths=(5, 30))
    for n in (5, 30):
        ref = _ref_benchmark(train, test, skel.parents, n)
        for method in ("zero_vel", "interp"):
            l2q, l2p = ref[method]
            assert res[method]["L2Q"][n] == pytest.approx(l2q, rel=1e-5), (method, n)
            assert res[method]["L2P"][n] == pytest.approx(l2p, rel=1e-5), (method, n)


def test_sign_flips_and_rotation_formats_do_not_change_scores(tmp_path):
    """A method's quaternion signs are arbitrary (continuity from frame 9 fixes them), and matrices or
    6D work as well as quaternions."""
    from mofusion.geometry import matrix_to_6d, quat_to_matrix

    train, test, skel, fps = ib.lafan1_clips(_fixture(tmp_path))
    bench = ib.Benchmark.build(train, test, skel, fps)

    def flipped(q):
        quats, root = ib.interpolation(q)
        signs = np.where(np.random.default_rng(0).random(quats.shape[:-1]) < 0.5, -1.0, 1.0)
        return quats * signs[..., None], root

    def as_matrix(q):
        quats, root = ib.interpolation(q)
        return quat_to_matrix(torch.as_tensor(quats)).numpy(), root

    def as_6d(q):
        quats, root = ib.interpolation(q)
        return matrix_to_6d(quat_to_matrix(torch.as_tensor(quats))).numpy(), root

    res = bench.evaluate({"interp": ib.interpolation, "flipped": flipped, "matrix": as_matrix, "sixd": as_6d},
                         lengths=(15,))
    for m in ("flipped", "matrix", "sixd"):
        for k in ("L2Q", "L2P", "NPSS"):
            assert res[m][k][15] == pytest.approx(res["interp"][k][15], rel=1e-6, abs=1e-9), (m, k)


def test_command_line_on_a_lafan1_layout_folder(tmp_path):
    root = _fixture(tmp_path / "lafan", n_clips=1)
    out = tmp_path / "r.json"
    r = subprocess.run([sys.executable, "benchmarks/inbetween.py", "--data", "lafan1", "--root", str(root),
                        "--methods", "zero_vel,interp", "--json", str(out), "--out", str(tmp_path / "t.md")],
                       capture_output=True, text=True, timeout=300, cwd=str(Path(__file__).resolve().parents[2]))
    assert r.returncode == 0, r.stderr
    d = json.loads(out.read_text())
    assert set(d) == {"zero_vel", "interp", "n_test_windows"} and d["n_test_windows"] == 3  # 150 frames: windows at 0, 40, 80
    assert set(d["interp"]) == {"L2Q", "L2P", "NPSS"} and set(d["interp"]["L2Q"]) == {"5", "15", "30", "45"}
    assert "| zero_vel |" in r.stdout and (tmp_path / "t.md").exists()


def _truth(bench):
    def method(q):
        sl = slice(ib.N_PAST, ib.N_PAST + q.n)
        return bench.test_q[:, sl], bench.test_x[:, sl, 0]
    return method


def test_detail_scores_average_to_the_metrics_and_truth_has_no_discontinuity(tmp_path):
    train, test, skel, fps = ib.lafan1_clips(_fixture(tmp_path))
    bench = ib.Benchmark.build(train, test, skel, fps, facing="lafan1")
    res = bench.evaluate({"truth": _truth(bench), "zero_vel": ib.zero_velocity}, (5, 15), detail=True)
    for m in ("truth", "zero_vel"):
        for n in (5, 15):
            for k in ("L2Q", "L2P"):
                assert np.isclose(np.mean(res[m]["per_window"][k][n]), res[m][k][n], rtol=1e-5)
    assert res["truth"]["discontinuity"][5] < 1e-9 and res["truth"]["L2Q"][15] < 1e-9
    # Zero-Vel stops dead at frame 10: its left-border jump is minus the truth's velocity there (by hand)
    assert res["zero_vel"]["discontinuity"][5] > 0


def test_discontinuity_by_hand():
    """One joint moving at constant velocity v; a method that holds frame 9 for the gap: the jump at the
    left border is -v (velocity drops to 0), at the right border the gap's end jumps to the target."""
    from mofusion.skeleton.skeleton import Skeleton

    skel = Skeleton(["root"], [-1], np.zeros((1, 3)), unit=0.01)
    W, F, n = 1, 30, 5
    q = np.zeros((W, F, 1, 4))
    q[..., 0] = 1.0
    x = np.zeros((W, F, 1, 3))
    x[:, :, 0, 0] = np.arange(F) * 2.0  # 2 cm per frame
    bench = ib.Benchmark(skel, 30.0, q, x, np.zeros(3), np.ones(3))
    held = np.repeat(x[:, ib.N_PAST - 1: ib.N_PAST, 0], n, 1)
    d = ib.boundary_discontinuity(bench, q[:, ib.N_PAST: ib.N_PAST + n], held, n)
    # left: (P10 - P9) - (P9 - P8) = 0 - 2 = -2 (truth 0); right: (P15 - P14) - (P14 - P13) = 12 - 0 (truth 0)
    expect = (2.0 + 12.0) / 2 * 30.0 * 0.01
    assert np.isclose(d, expect)


def test_bootstrap_and_seed_mean():
    base = np.linspace(1.0, 2.0, 50)
    est, lo, hi = ib.bootstrap_improvement(0.5 * base, base)
    assert np.isclose(est, 0.5) and np.isclose(lo, 0.5) and np.isclose(hi, 0.5)
    rng = np.random.default_rng(0)
    noisy = base * (1 + 0.3 * rng.standard_normal(50))
    est, lo, hi = ib.bootstrap_improvement(noisy, base)
    assert lo < est < hi and lo < 0.1
    runs = [{"m": {"L2Q": {5: a}, "L2P": {5: a}, "NPSS": {5: a}, "per_window": {"L2Q": {5: [a, 2 * a]}, "L2P": {5: [a, a]}},
                   "discontinuity": {5: a}}, "n_test_windows": 2} for a in (1.0, 3.0)]
    m = ib.mean_over_seeds(runs)
    assert m["m"]["L2Q"][5] == 2.0 and m["m"]["per_window"]["L2Q"][5] == [2.0, 4.0] and m["m"]["seeds"] == 2


class _KeepInput:
    """A stand-in model whose fill returns its input: the gap then holds the query's Interp filling."""

    adapter = None

    def fill(self, raw, known, post, steps, g):
        return raw


def test_model_and_manual_paths_reproduce_interp_with_an_identity_model(tmp_path):
    """The model method's encode -> features -> quats/root path, and the manual baseline's retarget ->
    inverse-retarget path, are lossless: an identity model scores exactly as Interp."""
    train, test, skel, fps = ib.lafan1_clips(_fixture(tmp_path))
    bench = ib.Benchmark.build(train, test, skel, fps, facing="lafan1")
    res = bench.evaluate({"interp": ib.interpolation, "model": ib.model_method(_KeepInput(), "delta", 0),
                          "manual": ib.manual_method(_KeepInput(), {}, "delta", 0)}, (5, 15))
    for m in ("model", "manual"):
        for k in ("L2Q", "L2P", "NPSS"):
            for n in (5, 15):
                assert np.isclose(res[m][k][n], res["interp"][k][n], rtol=1e-4, atol=1e-6), (m, k, n)


class _BlendInput(_KeepInput):
    """A stand-in model whose fill is its input (Interp) through zero-shot in-betweening's border blend."""

    def fill(self, raw, known, post, steps, g):
        from mofusion.tasks.inbetween import ZeroShotTask, meet_gap_borders

        return meet_gap_borders(raw, known, self.skeleton, self.fps, ZeroShotTask.blend_s)


def test_interp_blend_is_interp_through_the_zero_shot_border_blend(tmp_path):
    """``interp_blend`` scores as an identity model followed by :func:`meet_gap_borders`, and its first gap
    frame continues the context's last per-frame rotation step exactly (by hand, with quaternions)."""
    from mofusion.geometry import quat_to_matrix

    train, test, skel, fps = ib.lafan1_clips(_fixture(tmp_path))
    bench = ib.Benchmark.build(train, test, skel, fps, facing="lafan1")
    stand_in = _BlendInput()
    stand_in.skeleton, stand_in.fps = skel, fps
    res = bench.evaluate({"interp": ib.interpolation, "interp_blend": ib.BASELINES["interp_blend"],
                          "model": ib.model_method(stand_in, "delta", 0)}, (5, 15))
    for k in ("L2Q", "L2P", "NPSS"):
        for n in (5, 15):
            assert np.isclose(res["model"][k][n], res["interp_blend"][k][n], rtol=1e-4, atol=1e-6), (k, n)
    assert res["interp_blend"]["L2Q"][15] != res["interp"]["L2Q"][15]
    q = bench.query(15)
    quats, _ = ib.interpolation_blended(q)
    R = quat_to_matrix(torch.as_tensor(q.context_quats, dtype=torch.float64))
    want = R[:, -1] @ R[:, -2].transpose(-1, -2) @ R[:, -1]
    got = quat_to_matrix(torch.as_tensor(quats[:, 0], dtype=torch.float64))
    assert torch.allclose(got, want, atol=1e-6)
