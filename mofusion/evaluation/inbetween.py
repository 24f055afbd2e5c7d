"""The LaFAN1 in-betweening protocol (Harvey et al. 2020), reusable from code.

* **Clips.** Local rotations as quaternions (w, x, y, z), made continuous over the whole clip
  before windowing; root positions and offsets in file units (cm for LaFAN1 and Bandai-Namco).
* **Windows.** Test: 65 frames every 40; statistics: 50 frames every 20, from the training clips;
  windows are taken ``while i + window < len(clip)``.
* **Normalisation.** Each window's root X and Z are centred on their mean over the window, then the
  window is rotated about Y so that the forward direction at frame 9 (the last context frame) faces
  +X. ``facing="lafan1"`` uses the reference rule (the root's local +Y axis, projected on the floor);
  ``facing="skeleton"`` uses :meth:`Skeleton.forward` (hips and shoulders).
* **Layout.** Context frames 0-9, n transition frames, the target keyframe at 10 + n; only the n
  transition frames are scored, for n in {5, 15, 30, 45}.
* **Metrics.** L2Q and NPSS on global quaternions (quaternion FK of the continuous local ones, so
  signs propagate as in the reference), L2P on global positions normalised by the statistics
  windows' per-dimension mean and std (ddof = 0).
* **Methods.** A method is a callable ``method(query) -> (local quats (B, n, J, 4), root (B, n, 3))``;
  each method's output is made continuous from the ground truth's frame 9 before FK.
"""

from __future__ import annotations

import fnmatch
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from mofusion.geometry import matrix_to_quat, quat_multiply, quat_rotate
from mofusion.skeleton.skeleton import Skeleton

N_PAST = 10
LENGTHS = (5, 15, 30, 45)


# ----------------------------------------------------------------------------- quaternion helpers (numpy, float64)
def continuous(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip quaternion signs along ``axis`` so consecutive ones have a non-negative dot product."""
    q = np.moveaxis(q.copy(), axis, 0)
    for i in range(1, q.shape[0]):
        flip = (q[i] * q[i - 1]).sum(-1) < 0
        q[i][flip] *= -1
    return np.moveaxis(q, 0, axis)


def lafan1_slerp(x: np.ndarray, y: np.ndarray, a: float) -> np.ndarray:
    """The reference slerp: flip y where the dot product is negative, linear when 1 - dot < 0.01."""
    x, y = x.copy(), y.copy()
    d = (x * y).sum(-1)
    neg = d < 0
    d[neg] = -d[neg]
    y[neg] = -y[neg]
    linear = (1.0 - d) < 0.01
    om = np.arccos(np.clip(d, -1, 1))
    so = np.where(linear, 1.0, np.sin(om))
    a0 = np.where(linear, 1.0 - a, np.sin((1.0 - a) * om) / so)
    a1 = np.where(linear, a, np.sin(a * om) / so)
    return a0[..., None] * x + a1[..., None] * y


def quat_fk(q: np.ndarray, x: np.ndarray, parents) -> tuple[np.ndarray, np.ndarray]:
    """Quaternion FK: local quats (..., J, 4) and local translations (..., J, 3) -> global (quats, positions)."""
    qt, xt = torch.as_tensor(q), torch.as_tensor(x)
    gq, gx = [qt[..., 0, :]], [xt[..., 0, :]]
    for j in range(1, len(parents)):
        p = parents[j]
        gx.append(quat_rotate(gq[p], xt[..., j, :]) + gx[p])
        gq.append(quat_multiply(gq[p], qt[..., j, :]))
    return torch.stack(gq, -2).numpy(), torch.stack(gx, -2).numpy()


def _yaw_quat(angle: np.ndarray) -> np.ndarray:
    """Quaternion of a rotation by ``angle`` about +Y, (..., 4)."""
    return np.stack([np.cos(angle / 2), np.zeros_like(angle), np.sin(angle / 2), np.zeros_like(angle)], -1)


# ----------------------------------------------------------------------------- data
@dataclass
class ClipArrays:
    """A clip: continuous local quats (N, J, 4), local translations (N, J, 3) (root: its position)."""

    name: str
    quats: np.ndarray
    trans: np.ndarray


def clip_arrays(motion, name: str = "") -> ClipArrays:
    q = matrix_to_quat(motion.rotations.double()).numpy()
    return ClipArrays(name or motion.name, continuous(q, 0), motion.translations.double().numpy())


def windows(clips: list[ClipArrays], window: int, offset: int) -> tuple[np.ndarray, np.ndarray]:
    """(quats (W, window, J, 4), trans (W, window, J, 3)) of every ``while i + window < len`` window."""
    Q, X = [], []
    for c in clips:
        i = 0
        while i + window < c.quats.shape[0]:
            Q.append(c.quats[i: i + window])
            X.append(c.trans[i: i + window])
            i += offset
    if not Q:
        raise ValueError(f"no clip is longer than {window} frames")
    return np.stack(Q), np.stack(X)


def normalise(Q: np.ndarray, X: np.ndarray, skeleton: Skeleton, facing: str = "skeleton",
              n_past: int = N_PAST) -> tuple[np.ndarray, np.ndarray]:
    """Centre root X, Z on each window's mean; turn each window about Y so frame ``n_past - 1`` faces +X."""
    X = X.copy()
    xz = X[:, :, 0, [0, 2]].mean(1, keepdims=True)
    X[:, :, 0, 0] -= xz[..., 0]
    X[:, :, 0, 2] -= xz[..., 1]
    gq, gx = quat_fk(Q, X, skeleton.parents)
    k = n_past - 1
    if facing == "lafan1":
        fwd = quat_rotate(torch.as_tensor(gq[:, k, 0]), torch.tensor([0.0, 1.0, 0.0]).expand(len(gq), 3)).numpy()
    elif facing == "skeleton":
        fwd = skeleton.forward(torch.as_tensor(gx[:, k])).numpy()
    else:
        raise ValueError(f"facing must be 'lafan1' or 'skeleton', got {facing!r}")
    # yaw that takes the projected forward to +X: a rotation by -atan2(-z, x) about +Y
    ang = np.arctan2(-fwd[:, 2], fwd[:, 0])  # angle of fwd from +X, counterclockwise about +Y
    inv = _yaw_quat(-ang)[:, None]  # (W, 1, 4)
    Q = Q.copy()
    Q[:, :, 0] = quat_multiply(torch.as_tensor(inv), torch.as_tensor(Q[:, :, 0])).numpy()
    X[:, :, 0] = quat_rotate(torch.as_tensor(inv).expand(X.shape[0], X.shape[1], 4), torch.as_tensor(X[:, :, 0])).numpy()
    return Q, X


# ----------------------------------------------------------------------------- methods
@dataclass
class InbetweenQuery:
    """A transition to fill. ``context_*``: frames 0..9; ``target_*``: frame 10 + n (all normalised).

    quats: local (B, F, J, 4); root: (B, F, 3); offsets: local translations of the context (B, 10, J, 3).
    """

    context_quats: np.ndarray
    context_root: np.ndarray
    target_quats: np.ndarray
    target_root: np.ndarray
    offsets: np.ndarray
    n: int
    skeleton: Skeleton
    fps: float


Method = Callable[[InbetweenQuery], tuple[np.ndarray, np.ndarray]]


def as_quats(rot) -> np.ndarray:
    """A method's local rotations as quaternions (w, x, y, z): from quaternions (..., 4), matrices
    (..., 3, 3) or 6D (..., 6) (signs are then fixed by the continuity pass)."""
    from mofusion.geometry import sixd_to_matrix

    r = torch.as_tensor(np.asarray(rot), dtype=torch.float64)
    if r.shape[-1] == 4:
        return r.numpy()
    if r.shape[-1] == 6:
        r = sixd_to_matrix(r)
    if r.shape[-2:] == (3, 3):
        return matrix_to_quat(r).numpy()
    raise ValueError(f"rotations of shape {tuple(r.shape)}: expected (..., 4), (..., 3, 3) or (..., 6)")


def zero_velocity(q: InbetweenQuery):
    """Zero-Vel: hold the last context frame."""
    return (np.repeat(q.context_quats[:, -1:], q.n, 1), np.repeat(q.context_root[:, -1:], q.n, 1))


def interpolation(q: InbetweenQuery):
    """Interp: lerp the root, slerp (the reference's) the local quaternions, frame 9 to frame 10 + n."""
    ws = np.linspace(0.0, 1.0, q.n + 2)[1:-1]
    a, b = q.context_quats[:, -1], q.target_quats[:, 0]
    quats = np.stack([lafan1_slerp(a, b, w) for w in ws], 1)
    quats /= np.linalg.norm(quats, axis=-1, keepdims=True)
    ra, rb = q.context_root[:, -1], q.target_root[:, 0]
    root = np.stack([ra + (rb - ra) * w for w in ws], 1)
    return quats, root


METHODS: dict[str, Method] = {"zero_vel": zero_velocity, "interp": interpolation}


# ----------------------------------------------------------------------------- the protocol
@dataclass
class Benchmark:
    """Prepared test windows and L2P statistics; :meth:`evaluate` scores methods."""

    skeleton: Skeleton
    fps: float
    test_q: np.ndarray
    test_x: np.ndarray
    x_mean: np.ndarray
    x_std: np.ndarray

    @classmethod
    def build(cls, train: list[ClipArrays], test: list[ClipArrays], skeleton: Skeleton, fps: float,
              facing: str = "skeleton") -> "Benchmark":
        sq, sx = normalise(*windows(train, 50, 20), skeleton, facing)
        _, gx = quat_fk(sq, sx, skeleton.parents)
        flat = gx.reshape(gx.shape[0], gx.shape[1], -1)
        mean, std = flat.mean(axis=(0, 1)), flat.std(axis=(0, 1))  # per dimension, ddof = 0
        tq, tx = normalise(*windows(test, 65, 40), skeleton, facing)
        return cls(skeleton, fps, tq, tx, mean, std)

    @property
    def num_windows(self) -> int:
        return int(self.test_q.shape[0])

    def query(self, n: int) -> InbetweenQuery:
        return InbetweenQuery(self.test_q[:, :N_PAST], self.test_x[:, :N_PAST, 0], self.test_q[:, N_PAST + n: N_PAST + n + 1],
                              self.test_x[:, N_PAST + n: N_PAST + n + 1, 0], self.test_x[:, :N_PAST], n,
                              self.skeleton, self.fps)

    def evaluate(self, methods: dict[str, Method], lengths=LENGTHS, detail: bool = False) -> dict:
        """``{method: {"L2Q"|"L2P"|"NPSS": {n: value}}, "n_test_windows": W}``. With ``detail``, each method
        also gets ``per_window`` (L2Q and L2P per test window, {n: (W,) list}, whose mean is the score) and
        ``discontinuity`` ({n: m/s}, see :func:`boundary_discontinuity`)."""
        from mofusion.metrics import L2P, L2Q, NPSS

        parents = self.skeleton.parents
        out: dict = {}
        for name, method in methods.items():
            res = {"L2Q": {}, "L2P": {}, "NPSS": {}}
            if detail:
                res["per_window"] = {"L2Q": {}, "L2P": {}}
                res["discontinuity"] = {}
            for n in lengths:
                sl = slice(N_PAST, N_PAST + n)
                rot, root = method(self.query(n))
                quats = as_quats(rot)
                # continuous from the ground truth's frame 9, so a sign flip of one joint cannot flip its descendants
                seq = np.concatenate([self.test_q[:, N_PAST - 1: N_PAST], quats], 1)
                seq = continuous(seq, 1)[:, 1:]
                trans = self.test_x[:, sl].copy()
                trans[:, :, 0] = root
                pq, px = quat_fk(seq, trans, parents)
                tq, tx = quat_fk(self.test_q[:, sl], self.test_x[:, sl], parents)
                l2q, l2p, npss = L2Q(), L2P(self.x_mean, self.x_std), NPSS()
                l2q.update(torch.as_tensor(pq), torch.as_tensor(tq))
                l2p.update(torch.as_tensor(px), torch.as_tensor(tx))
                npss.update(torch.as_tensor(pq), torch.as_tensor(tq))
                res["L2Q"][n], res["L2P"][n], res["NPSS"][n] = (float(m.compute()) for m in (l2q, l2p, npss))
                if detail:
                    # per window, as the metrics compute them (every window has n frames, so their mean is the score)
                    res["per_window"]["L2Q"][n] = np.linalg.norm((pq - tq).reshape(*pq.shape[:2], -1), axis=-1).mean(1).tolist()
                    pn = (px.reshape(*px.shape[:2], -1) - self.x_mean) / self.x_std
                    tn = (tx.reshape(*tx.shape[:2], -1) - self.x_mean) / self.x_std
                    res["per_window"]["L2P"][n] = np.linalg.norm(pn - tn, axis=-1).mean(1).tolist()
                    res["discontinuity"][n] = boundary_discontinuity(self, seq, root, n)
            out[name] = res
        out["n_test_windows"] = self.num_windows
        return out


def boundary_discontinuity(bench: "Benchmark", quats: np.ndarray, root: np.ndarray, n: int) -> float:
    """The jump in joint velocity at the two borders of the gap, against the ground truth's (m/s).

    With global positions P (frames 8 .. 10 + n, the gap filled by the method), the velocity jump at
    the left border is ``(P10 - P9) - (P9 - P8)`` and at the right border
    ``(P[10+n] - P[9+n]) - (P[9+n] - P[8+n])``; the score is the mean over windows, joints and both
    borders of ``|jump_method - jump_truth|``, times fps and the skeleton's unit (metres).
    """
    lo, hi = N_PAST - 2, N_PAST + n + 1
    q_gt, x_gt = bench.test_q[:, lo:hi], bench.test_x[:, lo:hi]
    q_m, x_m = q_gt.copy(), x_gt.copy()
    q_m[:, 2: 2 + n] = quats
    x_m[:, 2: 2 + n, 0] = root
    _, P_gt = quat_fk(q_gt, x_gt, bench.skeleton.parents)
    _, P_m = quat_fk(continuous(q_m, 1), x_m, bench.skeleton.parents)

    def jumps(P):
        v = P[:, 1:] - P[:, :-1]  # frames lo+1 .. hi-1 minus their predecessors
        left = v[:, 1] - v[:, 0]  # (P10 - P9) - (P9 - P8)
        right = v[:, -1] - v[:, -2]  # (P[10+n] - P[9+n]) - (P[9+n] - P[8+n])
        return np.stack([left, right], 1)

    d = np.linalg.norm(jumps(P_m) - jumps(P_gt), axis=-1)
    return float(d.mean() * bench.fps * bench.skeleton.unit)


def mean_over_seeds(runs: list[dict]) -> dict:
    """Average :meth:`Benchmark.evaluate` results (with ``detail``) of the same methods over sampling seeds:
    scores and discontinuities by their mean, per-window errors window by window."""
    out: dict = {"n_test_windows": runs[0]["n_test_windows"]}
    for name in [k for k in runs[0] if k != "n_test_windows"]:
        r0 = runs[0][name]
        res: dict = {}
        for m in ("L2Q", "L2P", "NPSS"):
            res[m] = {n: float(np.mean([r[name][m][n] for r in runs])) for n in r0[m]}
        if "per_window" in r0:
            res["per_window"] = {m: {n: np.mean([r[name]["per_window"][m][n] for r in runs], 0).tolist()
                                     for n in r0["per_window"][m]} for m in ("L2Q", "L2P")}
            res["discontinuity"] = {n: float(np.mean([r[name]["discontinuity"][n] for r in runs]))
                                    for n in r0["discontinuity"]}
        res["seeds"] = len(runs)
        out[name] = res
    return out


def bootstrap_improvement(model: list[float], baseline: list[float], num: int = 2000, seed: int = 0,
                          level: float = 0.95) -> tuple[float, float, float]:
    """Relative improvement ``1 - mean(model) / mean(baseline)`` over paired per-window errors, and its
    bootstrap interval (windows resampled with replacement): (estimate, low, high)."""
    a, b = np.asarray(model, dtype=np.float64), np.asarray(baseline, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired errors differ in shape: {a.shape} vs {b.shape}")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(a), size=(num, len(a)))
    boot = 1.0 - a[idx].mean(1) / b[idx].mean(1)
    lo, hi = np.quantile(boot, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(1.0 - a.mean() / b.mean()), float(lo), float(hi)


def markdown_table(results: dict, lengths=LENGTHS) -> str:
    methods = [k for k in results if k != "n_test_windows"]
    lengths = [n for n in lengths if n in results[methods[0]]["L2Q"]] if methods else lengths
    head = "| method | " + " | ".join(f"{m} n={n}" for m in ("L2Q", "L2P", "NPSS") for n in lengths) + " |"
    sep = "| --- |" + " --- |" * (3 * len(lengths))
    rows = [head, sep]
    for name in methods:
        r = results[name]
        rows.append(f"| {name} | " + " | ".join(f"{r[m][n]:.4f}" for m in ("L2Q", "L2P", "NPSS") for n in lengths) + " |")
    return "\n".join(rows) + f"\n\n{results['n_test_windows']} test windows"


# ----------------------------------------------------------------------------- datasets
def bandai_clips(root: Path, split_file: str = "bandai") -> tuple[list[ClipArrays], list[ClipArrays], Skeleton, float]:
    """Bandai-Namco at 30 fps on its native skeleton (redundant root collapsed): (train, test, skeleton, fps)."""
    from mofusion.data.splits import load_split_file
    from mofusion.skeleton.motion import load_bvh

    rules = load_split_file(split_file)
    train, test, skel, fps = [], [], None, 30.0
    for f in sorted(Path(root).glob("dataset-*/data/*.bvh")):
        stem = f.stem
        if any(fnmatch.fnmatchcase(stem, g) for g in rules["val"]):
            continue
        m = load_bvh(f, unit="cm")
        if skel is None:  # one topology for every clip; offsets travel with each clip's translations
            skel, fps = m.skeleton, m.fps
        (test if any(fnmatch.fnmatchcase(stem, g) for g in rules["test"]) else train).append(clip_arrays(m, stem))
    if not test:
        raise FileNotFoundError(f"no Bandai-Namco test clips under {root}")
    return train, test, skel, fps


def lafan1_clips(root: Path, test_subjects=(5,)) -> tuple[list[ClipArrays], list[ClipArrays], Skeleton, float]:
    """Any folder in the LaFAN1 layout (``<name>_subjectK.bvh``): subjects in ``test_subjects`` test, the rest stats."""
    import re

    from mofusion.skeleton.motion import load_bvh

    train, test, skel, fps = [], [], None, 30.0
    for f in sorted(Path(root).rglob("*.bvh")):
        m = re.search(r"_subject(\d+)$", f.stem)
        if not m:
            continue
        mo = load_bvh(f, unit="cm", collapse_root=False)
        skel, fps = mo.skeleton, mo.fps
        (test if int(m.group(1)) in test_subjects else train).append(clip_arrays(mo, f.stem))
    if not test or not train:
        raise FileNotFoundError(f"{root}: need <name>_subjectK.bvh files with test subjects {test_subjects} and others")
    return train, test, skel, fps


def save_results(results: dict, json_path: str | None, md_path: str | None) -> None:
    if json_path:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(results, indent=1))
    if md_path:
        Path(md_path).parent.mkdir(parents=True, exist_ok=True)
        Path(md_path).write_text(markdown_table(results) + "\n")


# ----------------------------------------------------------------------------- a fine-tuned model as a method
def query_motions(q: InbetweenQuery) -> tuple[list, torch.Tensor]:
    """The query as native clips of 10 + n + 1 frames (each window with its own offsets) and the known
    mask (B, 10 + n + 1). The gap frames hold Interp only so the codec has whole clips; they are
    unknown to the model (only the known frames' values are used)."""
    from mofusion.geometry import quat_to_matrix
    from mofusion.skeleton.motion import Motion

    gq, groot = interpolation(q)
    quats = np.concatenate([q.context_quats, gq, q.target_quats], 1)
    root = np.concatenate([q.context_root, groot, q.target_root], 1)
    B, L = quats.shape[:2]
    R = quat_to_matrix(torch.as_tensor(quats, dtype=torch.float64))
    motions = []
    for b in range(B):
        trans = torch.as_tensor(q.offsets[b, 0], dtype=torch.float64).expand(L, -1, -1).clone()
        trans[:, 0] = torch.as_tensor(root[b])
        motions.append(Motion(q.skeleton, R[b], trans, fps=q.fps))
    known = torch.ones(B, L, dtype=torch.bool)
    known[:, N_PAST: N_PAST + q.n] = False
    return motions, known


def query_features(q: InbetweenQuery) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`query_motions` encoded: denormalised native features (B, 10 + n + 1, D) and the known mask."""
    from mofusion.motion.features import encode

    motions, known = query_motions(q)
    return torch.stack([encode(m) for m in motions]).double(), known


def _fill_batched(module, raw: torch.Tensor, known: torch.Tensor, postprocessor: str, seed: int, n: int,
                  steps: int | None, batch_size: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(int(seed) * 1000 + n)
    return torch.cat([module.fill(raw[i: i + batch_size], known[i: i + batch_size], postprocessor, steps, g).cpu()
                      for i in range(0, raw.shape[0], batch_size)])


def model_method(module, postprocessor: str, seed: int, steps: int | None = None, batch_size: int = 256) -> Method:
    """A fine-tuned :class:`~mofusion.stages.finetune_inbetween.InbetweenFinetuneModule` as a protocol method:
    the query's known frames in, ``postprocessor`` in-painting, the gap's local quats and root (file units) out.
    Noise comes from a generator seeded with ``seed`` (per gap length), so rows differ only in the post-processor."""
    from mofusion.motion.features import FeatureSpec

    def method(q: InbetweenQuery):
        raw, known = query_features(q)
        spec = FeatureSpec(q.skeleton.num_joints)
        out = _fill_batched(module, raw, known, postprocessor, seed, q.n, steps, batch_size)[:, N_PAST: N_PAST + q.n]
        J = q.skeleton.num_joints
        rot6 = out[..., spec.rotations].reshape(*out.shape[:2], J, 6)
        root = out[..., spec.root_position] / q.skeleton.unit  # metres -> file units
        return as_quats(rot6.numpy()), root.numpy()

    return method


def evaluate_baselines(bench: Benchmark, lengths=LENGTHS) -> dict:
    """Zero-Vel and Interp with per-window errors and discontinuities (the rows every table compares to)."""
    return bench.evaluate(dict(METHODS), lengths, detail=True)


def improvement_lines(results: dict, methods, lengths=(15, 30), baseline: str = "interp") -> str:
    """``method n=15 L2Q: +31.2% [27.0, 35.1] over interp`` lines: the relative improvement of the
    (seed-averaged) per-window errors and its bootstrap 95% interval over test windows."""
    lines = []
    for m in methods:
        for n in lengths:
            for metric in ("L2Q", "L2P"):
                pw = results[m]["per_window"][metric]
                if n not in pw:
                    continue
                est, lo, hi = bootstrap_improvement(pw[n], results[baseline]["per_window"][metric][n])
                lines.append(f"{m} n={n} {metric}: {100 * est:+.1f}% [{100 * lo:.1f}, {100 * hi:.1f}] over {baseline}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- the manual-retargeting baseline
def manual_plans(data_cfg) -> dict:
    """Retargeting plans of the one source in ``data_cfg``, per rig signature, fitted as the prepared
    canonical corpus fits them (the same clips), so a manually retargeted model is scored through the
    same retargeting it was trained on."""
    from mofusion.data.cache import PrepareOptions, _fit_plans
    from mofusion.data.source import source_class

    (name, scfg), = data_cfg.sources.items()
    source = source_class(name)(scfg)
    return _fit_plans(source, source.items(), PrepareOptions(skeleton="canonical"))


def manual_method(module, plans: dict, postprocessor: str, seed: int, steps: int | None = None,
                  batch_size: int = 256) -> Method:
    """The manual baseline as a protocol method: each native query is retargeted to the canonical skeleton
    (the rig's plan), filled by a model fine-tuned on retargeted clips (no adapter), and inverse-retargeted
    to the native skeleton. The inverse takes unmapped joints and segment corrections from the native
    Interp clip (known frames only), so nothing of the ground-truth gap is used."""
    from dataclasses import replace as dc_replace

    from mofusion.motion.features import decode, encode
    from mofusion.skeleton.canonical import canonical_skeleton
    from mofusion.skeleton.retarget import RetargetPlan, inverse_retarget, retarget

    canon = canonical_skeleton()

    def method(q: InbetweenQuery):
        natives, known = query_motions(q)
        feats, used = [], []
        for nat in natives:
            skel = dc_replace(q.skeleton, offsets=nat.translations[0].numpy().copy())
            skel.offsets[0] = q.skeleton.offsets[0]
            plan = plans.get(skel.signature())
            if plan is None:  # a rig the fitting clips missed: its rest pose alone fixes the plan
                plan = plans[skel.signature()] = RetargetPlan.fit(skel)
            nat.skeleton = skel
            used.append(plan)
            feats.append(encode(retarget(nat, plan)))
        out = _fill_batched(module, torch.stack(feats).double(), known, postprocessor, seed, q.n, steps, batch_size)
        rots, roots = [], []
        for b, nat in enumerate(natives):
            back = inverse_retarget(decode(out[b], canon, q.fps), used[b], reference=nat)
            rots.append(back.rotations[N_PAST: N_PAST + q.n])
            roots.append(back.translations[N_PAST: N_PAST + q.n, 0])
        return as_quats(torch.stack(rots).numpy()), torch.stack(roots).numpy()

    return method


def score_model(bench: Benchmark, module, postprocessors, seeds, lengths=LENGTHS, steps: int | None = None,
                plans: dict | None = None, label: str = "") -> dict:
    """A fine-tuned module's rows: per post-processor, :meth:`Benchmark.evaluate` (with detail) for each seed,
    averaged (:func:`mean_over_seeds`). ``plans`` (:func:`manual_plans`) scores a model without adapter through
    retargeting and back. Rows are named ``label/post`` (or ``post``); progress is printed per seed."""
    import time

    out = {}
    for post in postprocessors:
        runs = []
        for seed in seeds:
            method = (manual_method(module, plans, post, seed, steps) if plans is not None
                      else model_method(module, post, seed, steps))
            t0 = time.perf_counter()
            runs.append(bench.evaluate({post: method}, lengths, detail=True))
            r = runs[-1][post]
            print(f"{label or 'model'} {post} seed {seed}: " + ", ".join(
                f"n={n} L2Q {r['L2Q'][n]:.3f} L2P {r['L2P'][n]:.3f}" for n in lengths)
                + f" ({time.perf_counter() - t0:.0f} s)", flush=True)
        out[f"{label}/{post}" if label else post] = mean_over_seeds(runs)[post]
    return out
