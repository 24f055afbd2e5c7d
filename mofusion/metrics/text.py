"""TEMOS's text-to-motion metrics (Petrovich et al. 2022): APE and AVE in four variants, best of k.

Joint positions (B, N, J, 3) in metres, Y up, with ``lengths`` (B,) real frames.
:func:`temos_transform` reproduces TEMOS's RIFKE round trip (``Rifke.forward`` then
``ComputeMetrics.transform``), which expresses each sequence in a frame aligned to its
first frame:

* the floor is TEMOS's soft-min over time of the per-frame lowest foot joint,
  ``floor = m - log(0.5 + exp(m - M))`` (m, M: minimum and maximum over time), computed
  in the data's native unit (``floor_unit`` metres per unit: millimetres for KIT), since
  the log term makes it unit-dependent;
* the heading is ``atan2`` of the forward direction from the hips and shoulders
  (``across = RH - LH + RS - LS``, ``forward = (-across_z, across_x)``);
* root: (trajectory x, height, trajectory z); trajectory: the planar root path; local
  (pose): the non-root joints root-relative in the plane, heading removed, absolute
  height; global (joints): every joint in the first-frame-aligned world.

APE: L2 error summed over frames, divided by the total frame count (frame-weighted), averaged
over joints for local and global. AVE: L2 norm of the difference of unbiased per-coordinate
temporal variances (divide by L - 1), averaged over sequences and joints.
"""

from __future__ import annotations


import torch
from torchmetrics import Metric

from mofusion.skeleton.skeleton import Skeleton

VARIANTS = ("root", "traj", "pose", "joints")


def temos_floor(y_low: torch.Tensor, softness: float = 0.5) -> torch.Tensor:
    """Soft-min over time (last dim) of the per-frame lowest foot height: m - log(s + exp(m - M))."""
    m, M = y_low.min(-1).values, y_low.max(-1).values
    return m - torch.log(softness + torch.exp(m - M))


def _heading_joints(skeleton: Skeleton, heading: str = "hips_shoulders") -> tuple[int, int, int, int]:
    """(LH, RH, LS, RS) indices. ``heading="temos"`` copies TEMOS's published code, which looks the
    joints up after dropping the root, so it reads the next joint of its MMM list: the knees and
    elbows (LK, RK, LE, RE) on TEMOS's 21-joint MMM layout."""
    lh, rh, ls, rs = skeleton.heading_joints()
    if heading == "temos":
        return lh + 1, rh + 1, ls + 1, rs + 1
    if heading != "hips_shoulders":
        raise ValueError(f"heading must be 'hips_shoulders' or 'temos', got {heading!r}")
    return lh, rh, ls, rs


def _feet(skeleton: Skeleton) -> list[int]:
    g = skeleton.groups
    feet = []
    for side in ("left_leg", "right_leg"):
        chain = g[side]
        feet += chain[-2:] if len(chain) >= 2 else chain
    return feet


def temos_transform(joints: torch.Tensor, skeleton: Skeleton, floor_unit: float = 1.0, heading: str = "hips_shoulders"):
    """One sequence (N, J, 3) in metres -> (joints (N, J, 3), poses (N, J-1, 3), root (N, 3), traj (N, 2))."""
    lh, rh, ls, rs = _heading_joints(skeleton, heading)
    feet = _feet(skeleton)
    x = joints.double().clone()
    low = x[:, feet, 1].min(-1).values / floor_unit
    x[..., 1] -= temos_floor(low) * floor_unit
    across = x[:, rh] - x[:, lh] + x[:, rs] - x[:, ls]
    forward = torch.nn.functional.normalize(torch.stack((-across[:, 2], across[:, 0]), -1), dim=-1)
    translation = x[:, 0].clone()
    root_y = translation[:, 1]
    trajectory = translation[:, [0, 2]]
    poses = x[:, 1:].clone()
    poses[..., [0, 2]] -= trajectory[:, None, :]
    vel_traj = torch.cat([torch.zeros_like(trajectory[:1]), torch.diff(trajectory, dim=0)], 0)
    angles = torch.atan2(forward[:, 0], forward[:, 1])
    sin, cos = forward[:, 0], forward[:, 1]
    # inverse heading rotation (TEMOS matrix_of_angles(cos, sin, inv=True)): rows (cos, sin), (-sin, cos)
    rot_inv = torch.stack((torch.stack((cos, sin), -1), torch.stack((-sin, cos), -1)), -2)
    local_xz = torch.einsum("nlj,njk->nlk", poses[..., [0, 2]], rot_inv)
    poses_local = torch.stack((local_xz[..., 0], poses[..., 1], local_xz[..., 1]), -1)
    vel_local = torch.einsum("nj,njk->nk", vel_traj, rot_inv)
    # ComputeMetrics.transform: back to a world aligned with the first frame's heading
    rel = angles - angles[0]
    c, s = torch.cos(rel), torch.sin(rel)
    rot = torch.stack((torch.stack((c, -s), -1), torch.stack((s, c), -1)), -2)
    xz = torch.einsum("nlj,njk->nlk", poses_local[..., [0, 2]], rot)
    poses_w = torch.stack((xz[..., 0], poses_local[..., 1], xz[..., 1]), -1)
    traj = torch.cumsum(torch.einsum("nj,njk->nk", vel_local, rot), 0)
    traj = traj - traj[:1]
    root = torch.stack((traj[:, 0], root_y, traj[:, 1]), -1)
    full = torch.cat([torch.zeros_like(poses_w[:, :1]), poses_w], 1)
    full[:, 0, 1] = root_y
    full[..., [0, 2]] += traj[:, None, :]
    return full, poses_local, root, traj


def _variance(x: torch.Tensor) -> torch.Tensor:
    L = x.shape[0]
    return ((x - x.mean(0)) ** 2).sum(0) / max(L - 1, 1)


def sequence_errors(pred: torch.Tensor, true: torch.Tensor, lengths, skeleton: Skeleton, floor_unit: float = 1.0,
                    heading: str = "hips_shoulders"):
    """Per sequence: APE sums over frames {variant: (B,)} (joint-averaged for pose/joints), AVE {variant: (B,)}
    and lengths (B,)."""
    ape = {v: [] for v in VARIANTS}
    ave = {v: [] for v in VARIANTS}
    for b, L in enumerate(torch.as_tensor(lengths).tolist()):
        P = temos_transform(pred[b, :L], skeleton, floor_unit, heading)
        T = temos_transform(true[b, :L], skeleton, floor_unit, heading)
        (pj, pp, pr, pt), (tj, tp, tr, tt) = P, T
        ape["root"].append((pr - tr).norm(dim=-1).sum())
        ape["traj"].append((pt - tt).norm(dim=-1).sum())
        ape["pose"].append((pp - tp).norm(dim=-1).sum(0).mean())
        ape["joints"].append((pj - tj).norm(dim=-1).sum(0).mean())
        ave["root"].append((_variance(pr) - _variance(tr)).norm())
        ave["traj"].append((_variance(pt) - _variance(tt)).norm())
        ave["pose"].append((_variance(pp) - _variance(tp)).norm(dim=-1).mean())
        ave["joints"].append((_variance(pj) - _variance(tj)).norm(dim=-1).mean())
    st = lambda d: {k: torch.stack(v) for k, v in d.items()}  # noqa: E731
    return st(ape), st(ave), torch.as_tensor(lengths, dtype=torch.float64)


class _TemosMetric(Metric):
    full_state_update = False
    kind = ""

    def __init__(self, skeleton: Skeleton, floor_unit: float = 1.0, heading: str = "hips_shoulders", **kwargs):
        super().__init__(**kwargs)
        self.skeleton, self.floor_unit, self.heading = skeleton, float(floor_unit), heading
        for v in VARIANTS:
            self.add_state(v, default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("frames", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("sequences", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")

    def per_sequence(self, pred, true, lengths) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        """{variant: (B,)} the per-sequence terms this metric sums, and the lengths (for best of k)."""
        ape, ave, L = sequence_errors(pred, true, lengths, self.skeleton, self.floor_unit, self.heading)
        return (ape if self.kind == "APE" else ave), L

    def update_terms(self, terms: dict[str, torch.Tensor], lengths: torch.Tensor) -> None:
        """Add per-sequence terms (what ``update`` does after :meth:`per_sequence`); clears the cached result."""
        self._computed = None
        self._update_count += 1
        for v in VARIANTS:
            setattr(self, v, getattr(self, v) + terms[v].sum().to(self.frames))
        self.frames += lengths.sum().to(self.frames)
        self.sequences += lengths.numel()

    def update(self, pred: torch.Tensor, true: torch.Tensor, lengths) -> None:
        """pred, true: (B, N, J, 3) joint positions in metres; lengths: (B,) real frames."""
        self.update_terms(*self.per_sequence(pred, true, lengths))

    def compute(self) -> dict[str, torch.Tensor]:
        denom = self.frames if self.kind == "APE" else self.sequences
        return {f"{self.kind}_{v}": (getattr(self, v) / denom).float() for v in VARIANTS}


class APE(_TemosMetric):
    """Average positional error, frame-weighted: ``{"APE_root", "APE_traj", "APE_pose", "APE_joints"}`` (m)."""

    kind = "APE"


class AVE(_TemosMetric):
    """Average variance error, sequence-weighted: ``{"AVE_root", "AVE_traj", "AVE_pose", "AVE_joints"}`` (m^2)."""

    kind = "AVE"


class BestOfK:
    """Best of k samples per sequence, for any :class:`APE` / :class:`AVE` metric.

    ``select=None`` (default): the minimum over the k samples per sequence, separately per variant.
    ``select="APE_root"``: TEMOS's ``compute_best`` as published, one sample per sequence (the lowest
    APE root) gives every variant.
    ``update(preds (k, B, N, J, 3), true, lengths)``; ``compute()`` is the wrapped metric's.
    """

    def __init__(self, metric: _TemosMetric, select: str | None = None):
        if select not in (None, "APE_root"):
            raise ValueError(f"select must be None or 'APE_root', got {select!r}")
        self.metric, self.select = metric, select

    def update(self, preds: torch.Tensor, true: torch.Tensor, lengths) -> None:
        m = self.metric
        if self.select is None:
            terms = [m.per_sequence(p, true, lengths) for p in preds]
            best = {v: torch.stack([t[0][v] for t in terms]).min(0).values for v in VARIANTS}
            m.update_terms(best, terms[0][1])
            return
        full = [sequence_errors(p, true, lengths, m.skeleton, m.floor_unit, m.heading) for p in preds]
        pick = torch.stack([f[0]["root"] for f in full]).argmin(0)  # (B,) by APE root
        mine = 0 if m.kind == "APE" else 1
        stacked = {v: torch.stack([f[mine][v] for f in full]) for v in VARIANTS}
        best = {v: stacked[v].gather(0, pick[None]).squeeze(0) for v in VARIANTS}
        m.update_terms(best, full[0][2])

    def compute(self):
        return self.metric.compute()

    def reset(self):
        self.metric.reset()
