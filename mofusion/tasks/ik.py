"""Inverse kinematics with the diffusion prior (the paper's procedure): in-paint the rotations given the
known positions, then refine by gradient descent on an L1 forward-kinematics loss to the targets.

**Targets** are world positions (metres, Y up) of any subset of joints over the clip's frames: every joint
(the paper's case) or sparse ones (feet, hands, head, pelvis).

**How targets enter the codec.** The features hold root-relative positions with the heading taken from the
hips and shoulders. When those four joints are targets the heading comes from them, as in the codec;
otherwise it comes from the pelvis trajectory: the direction of its smoothed planar velocity, held where
the pelvis is slower than 0.2 m/s (and +Z when it never moves). The known features are then the target
joints' heading-free positions, the root position and the root velocity (when the pelvis is a target);
rotations and every other joint are in-painted (RePaint-style, the known features noised to the current
step, :func:`mofusion.tasks.edit.edit`).

**Refinement** works in world space on the target skeleton, from the in-painted start and from that start
with its bones swung onto the targets (closed form; each frame keeps the better): Adam on the 6D local rotations and the root
position (fixed at the pelvis target when there is one), loss ``mean |FK(R, root)_j - target_j|`` over the target joints, plus a small pull towards the
initial rotations (``prior_weight``) so joints the targets do not constrain (a bone's twist, unconstrained
limbs) stay where the prior put them. A few Levenberg-Marquardt steps (:func:`polish`, minimal-norm, so
those joints stay put too) then land the targets to micrometres where a pose meets them.

**Baselines without the prior**: the same refinement from the rest pose, or from random rotations.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from mofusion.geometry import matrix_to_6d, sixd_to_matrix
from mofusion.motion.features import FeatureSpec, heading_angle, yaw_matrix
from mofusion.skeleton.kinematics import forward_kinematics
from mofusion.skeleton.skeleton import Skeleton

#: the sparse target set, by canonical joint name
SPARSE = ("pelvis", "L_ankle", "R_ankle", "L_foot", "R_foot", "L_wrist", "R_wrist", "head")


@dataclass
class IKTargets:
    """World positions ``positions`` (N, K, 3) in metres of the joints ``joints`` (K indices into the
    skeleton), at ``fps``."""

    positions: torch.Tensor
    joints: list[int]
    fps: float


def heading_from_targets(t: IKTargets, skeleton: Skeleton) -> torch.Tensor:
    """(N,) yaw: from hips and shoulders when all four are targets, else from the pelvis trajectory."""
    hj = list(skeleton.heading_joints())
    if all(j in t.joints for j in hj):
        full = torch.zeros(t.positions.shape[0], skeleton.num_joints, 3, dtype=t.positions.dtype)
        full[:, t.joints] = t.positions
        return heading_angle(skeleton.forward(full))
    if 0 not in t.joints:
        raise ValueError("IK targets need the pelvis (root) or both hips and shoulders, to place the heading")
    root = t.positions[:, t.joints.index(0)]
    v = torch.zeros_like(root)
    v[1:-1] = (root[2:] - root[:-2]) * t.fps / 2
    if len(root) > 1:
        v[0], v[-1] = v[1] if len(root) > 2 else root[1] - root[0], v[-2] if len(root) > 2 else root[1] - root[0]
    k = torch.tensor([1.0, 2.0, 3.0, 2.0, 1.0], dtype=v.dtype)
    k = k / k.sum()
    pad = torch.nn.functional.pad(v[:, [0, 2]].T[None], (2, 2), mode="replicate")
    vs = torch.nn.functional.conv1d(pad, k.view(1, 1, -1).repeat(2, 1, 1), groups=2)[0].T
    moving = vs.norm(dim=-1) > 0.2
    raw = torch.atan2(vs[:, 0], vs[:, 1])
    # each frame takes the heading of the last moving frame at or before it; +Z (yaw 0) before any
    idx = torch.where(moving, torch.arange(len(root)), torch.full((len(root),), -1)).cummax(0).values
    return torch.where(idx >= 0, raw[idx.clamp_min(0)], torch.zeros_like(raw))


def ik_features(t: IKTargets, skeleton: Skeleton) -> tuple[torch.Tensor, torch.Tensor]:
    """(denormalised features (N, D), known (N, D) bool) that encode the targets on ``skeleton``."""
    spec = FeatureSpec(skeleton.num_joints)
    N = t.positions.shape[0]
    x = torch.zeros(N, spec.dim, dtype=torch.float64)
    known = torch.zeros(N, spec.dim, dtype=torch.bool)
    P = t.positions.double()
    yaw = heading_from_targets(t, skeleton).double()
    has_root = 0 in t.joints
    root = P[:, t.joints.index(0)] if has_root else None
    if has_root:
        x[:, spec.root_position] = root
        known[:, spec.root_position] = True
        vel = torch.zeros(N, 3, dtype=torch.float64)
        if N > 1:
            d = root[1:] - root[:-1]
            dl = torch.einsum("nij,nj->ni", yaw_matrix(-yaw[:-1]), d)
            dyaw = torch.remainder(yaw[1:] - yaw[:-1] + torch.pi, 2 * torch.pi) - torch.pi
            vel[:-1, 0], vel[:-1, 1], vel[:-1, 2] = dl[:, 0], dl[:, 2], dyaw
            vel[:-1] *= t.fps
            vel[-1] = vel[-2]
        x[:, spec.root_velocity] = vel
        known[:, spec.root_velocity] = True
        rel = P.clone()
        rel[..., [0, 2]] -= root[:, None, [0, 2]]
        inv = torch.einsum("nij,nkj->nki", yaw_matrix(-yaw), rel)
        p0 = spec.positions.start
        for k, j in enumerate(t.joints):
            x[:, p0 + 3 * j: p0 + 3 * j + 3] = inv[:, k]
            known[:, p0 + 3 * j: p0 + 3 * j + 3] = True
    return x, known


def target_error(skeleton: Skeleton, t: IKTargets, R: torch.Tensor, root: torch.Tensor) -> torch.Tensor:
    """(N,) the largest target joint's position error (metres) per frame of local rotations R (N, J, 3, 3)."""
    tr = skeleton.translations(R.shape[0], dtype=torch.float64) * skeleton.unit
    tr[:, 0] = root.double()
    _, P = forward_kinematics(R.double(), tr, skeleton.parents)
    return (P[:, t.joints] - t.positions.double()).norm(dim=-1).amax(-1)


def refine(skeleton: Skeleton, t: IKTargets, R0: torch.Tensor, root0: torch.Tensor, iters: int = 300,
           lr: float = 0.02, prior_weight: float = 1e-3, restarts: int = 6,
           tol: float = 0.005, restart_iters: int = 3, polish_iters: int = 20) -> tuple[torch.Tensor, torch.Tensor]:
    """Adam on 6D local rotations (N, J, 6) and the root (N, 3) from ``R0`` (N, J, 3, 3) and ``root0``:
    L1 FK loss (metres) to the targets plus ``prior_weight`` times the squared distance to the start; the
    learning rate anneals to 1% of ``lr`` along a cosine, so the targets are met to millimetres.

    Frames are independent, and some settle in a local minimum (a limb bent the wrong way misses its
    target by centimetres to decimetres). So the descent runs from two starts in one batch, ``R0`` and
    ``R0`` with its bones swung onto the targets (:func:`swing_to_targets`: the start's twists, the targets'
    bone directions; exact for full targets), and each frame keeps the one that lands closer. Then, up to
    ``restarts`` times, every frame whose worst target is more than ``tol`` metres off (and more than twice
    the clip's median, which bounds the cost where no pose meets the targets) starts again from its own pose
    and four neighbours' (the nearest landed frame on each
    side, and the adjacent frames), all in one batched descent of ``restart_iters`` times ``iters``
    iterations, and keeps the solution that lands closest, when it lands closer. Last, ``polish_iters``
    damped least-squares steps (:func:`polish`) close what Adam leaves of the targets' error: a limb near
    full extension, whose bend's gradient vanishes, otherwise stays a centimetre or two short."""
    N = R0.shape[0]
    idx = torch.arange(N)
    swung = swing_to_targets(skeleton, t, R0)
    if torch.equal(swung, R0.double()):  # no target has a target child: nothing to swing
        R, root = _descend(skeleton, t, R0, root0, iters, lr, prior_weight)
    else:  # both starts in one batched descent; each frame keeps the one that lands closer
        two = IKTargets(t.positions.repeat(2, 1, 1), t.joints, t.fps)
        R2, root2 = _descend(skeleton, two, torch.cat([R0.double(), swung]), root0.double().repeat(2, 1), iters, lr,
                             prior_weight)
        pick = target_error(skeleton, two, R2, root2).view(2, N).argmin(0)
        R, root = R2.view(2, N, *R2.shape[1:])[pick, idx], root2.view(2, N, 3)[pick, idx]
    for _ in range(restarts):
        err = target_error(skeleton, t, R, root)
        # a clip whose targets no pose meets to ``tol`` (another rig's bone lengths) restarts its outliers only
        bad = err > max(tol, 2 * float(err.median()))
        if not bool(bad.any()):
            break
        b, good = idx[bad], idx[~bad]
        # (at most half the frames exceed twice the median, so a landed frame exists on one side at least)
        left = torch.where(good[None] < b[:, None], good[None], -1).amax(1)
        right = torch.where(good[None] > b[:, None], good[None], N).amin(1)
        # the frame itself too: a limb near full extension converges slowly (its bend's gradient vanishes), and
        # the longer descent of a restart (``restart_iters``) lands it
        sources = torch.cat([b, left.where(left >= 0, right), right.where(right < N, left), (b - 1).clamp(0, N - 1),
                             (b + 1).clamp(0, N - 1)])
        k = len(sources) // len(b)
        sub = IKTargets(t.positions[bad].repeat(k, 1, 1), t.joints, t.fps)
        R2, root2 = _descend(skeleton, sub, R[sources], root[bad].repeat(k, 1), restart_iters * iters, lr, prior_weight)
        e2 = target_error(skeleton, sub, R2, root2).view(k, -1)
        pick = e2.argmin(0)  # the best of the k starts, per frame
        cols = torch.arange(len(b))
        R2, root2 = R2.view(k, len(b), *R2.shape[1:])[pick, cols], root2.view(k, len(b), 3)[pick, cols]
        better = e2[pick, cols] < err[bad]
        R[b[better]], root[b[better]] = R2[better], root2[better]
    return polish(skeleton, t, R, root, polish_iters)


def polish(skeleton: Skeleton, t: IKTargets, R: torch.Tensor, root: torch.Tensor, iters: int = 20,
           damping: float = 1e-2) -> tuple[torch.Tensor, torch.Tensor]:
    """Levenberg-Marquardt (damped least squares, Wampler 1986) on the targets' squared position error, per
    frame: local rotations R (N, J, 3, 3) and the root (N, 3, metres; held when the pelvis is a target) ->
    the same, polished. Each step turns joint j by ``exp([w_j])`` in its own frame (``R_j <- R_j exp(w_j)``),
    whose effect on a target descendant e is ``(G_j w_j) x (P_e - P_j)`` (the Jacobian in closed form), and
    is the minimal-norm step ``J^T (J J^T + l^2 I)^-1 (-r)``: joints the targets do not constrain stay put.
    A frame keeps a step only when its error falls (then ``l`` shrinks threefold; else it grows tenfold), so
    the error never rises; reachable targets land to micrometres in a few steps, from any start near them."""
    from mofusion.geometry import axis_angle_to_matrix

    if iters <= 0:
        return R, root
    N, J = R.shape[:2]
    joints = list(t.joints)
    K = len(joints)
    parents = list(skeleton.parents)
    desc = torch.zeros(J, K, dtype=torch.float64)  # desc[j, k]: the k-th target joint is a strict descendant of j
    for k, e in enumerate(joints):
        a = parents[e]
        while a >= 0:
            desc[a, k] = 1.0
            a = parents[a]
    fixed = 0 in joints
    tgt = t.positions.double()
    base = skeleton.translations(N, dtype=torch.float64) * skeleton.unit
    R, root = R.double().clone(), root.double().clone()
    if fixed:
        root = tgt[:, joints.index(0)].clone()

    def fk(R_, root_):
        tr = base.clone()
        tr[:, 0] = root_
        return forward_kinematics(R_, tr, parents)

    G, P = fk(R, root)
    r = P[:, joints] - tgt  # (N, K, 3)
    cost = r.pow(2).sum((-1, -2))
    lam = torch.full((N,), damping, dtype=torch.float64)
    eye = torch.eye(3 * K, dtype=torch.float64)
    for _ in range(iters):
        if float(cost.max()) < 1e-14:  # every frame within 0.1 micrometres
            break
        axes = G.transpose(-1, -2)  # (N, J, 3 axes, 3): row a is joint j's local axis a in world space
        arm = P[:, None, joints] - P[:, :, None]  # (N, J, K, 3): P_e - P_j
        cols = torch.cross(axes[:, :, :, None].expand(N, J, 3, K, 3), arm[:, :, None].expand(N, J, 3, K, 3), dim=-1)
        Jm = (cols * desc[None, :, None, :, None]).permute(0, 3, 4, 1, 2).reshape(N, 3 * K, 3 * J)
        if not fixed:  # the root's translation moves every target alike
            Jm = torch.cat([Jm, torch.eye(3, dtype=torch.float64).repeat(K, 1).expand(N, 3 * K, 3)], -1)
        A = Jm @ Jm.transpose(-1, -2) + lam[:, None, None] ** 2 * eye
        step = (Jm.transpose(-1, -2) @ torch.linalg.solve(A, -r.reshape(N, 3 * K, 1))).squeeze(-1)
        R_new = R @ axis_angle_to_matrix(step[:, : 3 * J].reshape(N, J, 3))
        root_new = root if fixed else root + step[:, 3 * J:]
        G_new, P_new = fk(R_new, root_new)
        r_new = P_new[:, joints] - tgt
        cost_new = r_new.pow(2).sum((-1, -2))
        ok = cost_new < cost
        R, root = torch.where(ok[:, None, None, None], R_new, R), torch.where(ok[:, None], root_new, root)
        G, P = torch.where(ok[:, None, None, None], G_new, G), torch.where(ok[:, None, None], P_new, P)
        r, cost = torch.where(ok[:, None, None], r_new, r), torch.where(ok, cost_new, cost)
        lam = torch.where(ok, lam / 3, lam * 10)
    return R, root


def swing_to_targets(skeleton: Skeleton, t: IKTargets, R: torch.Tensor) -> torch.Tensor:
    """Local rotations R (N, J, 3, 3) with their bones swung onto the targets: from the root down, a joint
    that is a target and has target children (bones of non-zero length) turns its global rotation by the
    smallest rotation taking its bone onto the target bone (one child), or by the best-fit rotation of its
    bones (several, Kabsch), so those children's directions are the targets'. Twist about a single bone,
    and every joint without such targets, keep R's local rotations (the prior's, in :func:`refine`).
    With every joint a target on the targets' own rig this lands every joint exactly: the closed-form
    start that frees a frame the descent left in a local minimum (a limb bent the wrong way)."""
    from mofusion.geometry import best_fit_rotation, minimal_rotation

    parents = list(skeleton.parents)
    assert all(p < j for j, p in enumerate(parents)), "parents come before their children"
    off = torch.as_tensor(skeleton.offsets * skeleton.unit, dtype=torch.float64)
    tgt = {j: t.positions[:, k].double() for k, j in enumerate(t.joints)}
    R = R.double().clone()
    G = torch.empty_like(R)
    for j, p in enumerate(parents):
        Gj = R[:, j] if p < 0 else G[:, p] @ R[:, j]
        kids = [c for c in skeleton.children[j] if c in tgt and float(off[c].norm()) > 1e-6]
        if j in tgt and kids:
            src = torch.einsum("nij,kj->nki", Gj, off[kids])  # (N, K, 3) the bones as R has them
            dst = torch.stack([tgt[c] - tgt[j] for c in kids], 1)  # the bones as the targets have them
            D = minimal_rotation(src[:, 0], dst[:, 0]) if len(kids) == 1 else best_fit_rotation(src, dst)
            Gj = D @ Gj
            R[:, j] = Gj if p < 0 else G[:, p].transpose(-1, -2) @ Gj
        G[:, j] = Gj
    return R


def _descend(skeleton: Skeleton, t: IKTargets, R0: torch.Tensor, root0: torch.Tensor, iters: int, lr: float,
             prior_weight: float) -> tuple[torch.Tensor, torch.Tensor]:
    """One annealed Adam descent of :func:`refine` from ``R0``, ``root0``."""
    r6_0 = matrix_to_6d(R0.double()).detach()
    r6 = r6_0.clone().requires_grad_(True)
    N = R0.shape[0]
    base = skeleton.translations(N, dtype=torch.float64) * skeleton.unit
    # the root joint's position is the root translation: a pelvis target fixes it exactly (optimised with
    # the rotations, L1 would trade it off against the other joints and settle centimetres away)
    fixed = 0 in t.joints
    root = (t.positions[:, t.joints.index(0)].double().clone() if fixed
            else root0.double().clone().requires_grad_(True))
    opt = torch.optim.Adam([r6] if fixed else [r6, root], lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, max(iters, 1), eta_min=lr * 0.01)
    tgt = t.positions.double()
    for _ in range(iters):
        opt.zero_grad()
        tr = base.clone()
        tr[:, 0] = root
        _, P = forward_kinematics(sixd_to_matrix(r6), tr, skeleton.parents)
        loss = (P[:, t.joints] - tgt).abs().sum(-1).mean() + prior_weight * ((r6 - r6_0) ** 2).sum(-1).mean()
        loss.backward()
        opt.step()
        sched.step()
    return sixd_to_matrix(r6.detach()), root.detach().clone()


def initial_pose(skeleton: Skeleton, N: int, kind: str, t: IKTargets, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """The prior-free starts: ``rest`` (identity rotations) or ``random`` (uniform rotations), the root at
    the pelvis target (or the targets' centroid)."""
    J = skeleton.num_joints
    if kind == "rest":
        R = torch.eye(3, dtype=torch.float64).expand(N, J, 3, 3).clone()
    elif kind == "random":
        g = torch.Generator().manual_seed(seed)
        q = torch.randn(N, J, 4, generator=g, dtype=torch.float64)
        q = q / q.norm(dim=-1, keepdim=True)
        w, x, y, z = q.unbind(-1)
        R = torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                         2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                         2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1).view(N, J, 3, 3)
    else:
        raise ValueError(f"initial pose {kind!r}: rest or random")
    root = t.positions[:, t.joints.index(0)] if 0 in t.joints else t.positions.mean(1)
    return R, root.double()


def geodesic_deg(A: torch.Tensor, B: torch.Tensor) -> torch.Tensor:
    """Angle (degrees) of ``A^T B`` for rotation matrices (..., 3, 3): the geodesic distance, twist included."""
    tr = (A.transpose(-1, -2) @ B).diagonal(dim1=-2, dim2=-1).sum(-1)
    return torch.rad2deg(torch.arccos(((tr - 1) / 2).clamp(-1.0, 1.0)))
