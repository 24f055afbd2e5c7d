"""The LaFAN1 in-betweening protocol (Harvey et al. 2020): windows, normalisation, baselines, scoring.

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

from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from mofusion.geometry import matrix_to_quat, quat_continuity, quat_multiply, quat_rotate, sixd_to_matrix
from mofusion.metrics import L2P, L2Q, NPSS
from mofusion.skeleton.skeleton import Skeleton

N_PAST = 10
LENGTHS = (5, 15, 30, 45)


# ----------------------------------------------------------------------------- quaternion helpers (numpy, float64)
def continuous(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip quaternion signs along ``axis`` so consecutive ones have a non-negative dot product
    (:func:`mofusion.geometry.quat_continuity`, the reference code's rule, on numpy arrays)."""
    return quat_continuity(torch.as_tensor(q), dim=axis).numpy()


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


def lafan1_forward(root_quats: np.ndarray) -> np.ndarray:
    """The LaFAN1 reference's facing rule: the root's local +Y axis in the world, (..., 3), from global
    root quaternions (..., 4). (Other data faces by hips and shoulders, :meth:`Skeleton.forward`.)"""
    q = torch.as_tensor(root_quats)
    return quat_rotate(q, torch.tensor([0.0, 1.0, 0.0], dtype=q.dtype).expand(*q.shape[:-1], 3)).numpy()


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
        fwd = lafan1_forward(gq[:, k, 0])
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
                P = [torch.as_tensor(a) for a in (pq, tq, px, tx)]
                l2q.update(P[0], P[1])
                l2p.update(P[2], P[3])
                npss.update(P[0], P[1])
                res["L2Q"][n], res["L2P"][n], res["NPSS"][n] = (float(m.compute()) for m in (l2q, l2p, npss))
                if detail:
                    # per window, from the metrics' own per-frame errors (every window has n frames, so the
                    # mean of these is the score)
                    res["per_window"]["L2Q"][n] = l2q.errors(P[0], P[1]).mean(1).tolist()
                    res["per_window"]["L2P"][n] = l2p.errors(P[2], P[3]).mean(1).tolist()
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


def evaluate_baselines(bench: Benchmark, lengths=LENGTHS) -> dict:
    """Zero-Vel and Interp with per-window errors and discontinuities (the rows every table compares to)."""
    return bench.evaluate(dict(METHODS), lengths, detail=True)
