"""Heuristic retargeting between a source skeleton and the canonical one.

How a source clip becomes a canonical clip
------------------------------------------
1. **Joint mapping** by name (:mod:`mofusion.skeleton.aliases`), falling back
   to the topology groups when no convention matches.
2. **Segments.** For each mapped canonical joint j, its *segments* go to the
   mapped canonical joints whose nearest mapped ancestor is j. The canonical
   rest vector ``d`` of a segment is fixed; the source vector ``b(t)`` is the
   matching source segment in the source joint's own frame. It is constant
   unless unmapped source joints in between rotate (CMU's ``LHipJoint``).
3. **Rest-pose alignment** ``W_j`` (constant per joint) maps the source joint's
   local frame to the canonical joint's: ``W_j b = d``. It is fitted once per
   skeleton (:meth:`RetargetPlan.fit`):
   * two or more segments (pelvis, chest): the best-fit rotation (Kabsch);
   * one segment: the swing that aligns it, with the twist about the bone
     chosen so the canonical local rotations have zero mean twist over the
     fitting clips (without clips: the twist implied by the parent's frame);
   * no segment (hands, feet, head): the nearest mapped ancestor's ``W``.
   This handles T-poses, A-poses and rigs whose zero pose is no pose at all
   (Bandai-Namco's Unity-like frames need ~90 degree offsets).
4. **Per frame**: ``G_c(j) = G_s(j) W_j^-1 C_j(t)``, where the correction
   ``C_j`` re-aims the segments where ``b(t)`` moves (a swing for one segment,
   Kabsch for several); ``C_j = I`` when ``b`` is constant. So single-segment
   bones keep their exact world direction.
5. **Unmapped canonical joints** get identity local rotations; **unmapped
   source joints** are folded into their nearest mapped ancestor (their
   rotation is absorbed in the mapped descendants' global rotations).
6. **Scale and floor.** The canonical bones are fixed, so scaling is the root
   trajectory's: by the leg-length ratio (default) or by the height ratio
   ``H_canonical / H_source`` (foot-to-head bone-length sums, see
   :meth:`Skeleton.height`). The root height is then shifted so that the
   floors match (from a standing pose, refined on the fitting clips).

The inverse (:func:`inverse_retarget`) applies ``G_s = G_c C^-1 W`` and gives
unmapped source joints either a reference clip's rotations (exact round trip)
or their mean rotation over the fitting clips.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

from mofusion.errors import RetargetError
from mofusion.geometry import best_fit_rotation, minimal_rotation, rotation_about_axis, twist_angle
from mofusion.skeleton.aliases import DEFAULT_ALIASES, candidates, strip_namespace
from mofusion.skeleton.canonical import canonical_skeleton
from mofusion.skeleton.motion import UNIT_CANDIDATES, Motion
from mofusion.skeleton.skeleton import Skeleton
from mofusion.skeleton.kinematics import forward_kinematics

MIN_SEGMENT = 1e-4  # metres; shorter segments (CMU's zero-length ones) carry no direction


# ----------------------------------------------------------------------------- mapping
def map_joints(
    source: Skeleton, target: Skeleton | None = None, aliases: dict[str, dict[str, str]] | None = None
) -> tuple[dict[int, int], str]:
    """Map target (canonical) joints to source joints.

    Returns ({target index: source index}, convention name). The convention
    matching the most joints wins; when it matches under half of the canonical
    joints, the topology groups decide ("topology").
    """
    target = target or canonical_skeleton()
    tables = dict(DEFAULT_ALIASES)
    if aliases:
        tables.update(aliases)
    src_names = {strip_namespace(n): i for i, n in enumerate(source.joint_names)}
    best: tuple[int, str, dict[int, int]] = (-1, "", {})
    for conv, table in tables.items():
        m, used = {}, set()
        for tname, value in table.items():
            if tname not in target.joint_names:
                continue
            # the first candidate the rig has that no earlier entry took
            sname = next((c for c in candidates(value) if c in src_names and c not in used), None)
            if sname is not None:
                m[target.index(tname)] = src_names[sname]
                used.add(sname)
        if len(m) > best[0]:
            best = (len(m), conv, m)
    n, conv, mapping = best
    if n < target.num_joints // 2:
        mapping, conv = _map_by_topology(source, target), "topology"
    if 0 not in mapping:
        raise RetargetError(f"skeleton {source.name!r}: no joint maps to the canonical pelvis")
    _check_mapping(source, target, mapping)
    return mapping, conv


def _main_chain(skel: Skeleton, group: list[int]) -> list[int]:
    """The group's chain from its first joint, following the largest subtree."""
    if not group:
        return []
    chain = [group[0]]
    while True:
        kids = [k for k in skel.children[chain[-1]] if k in group]
        if not kids:
            return chain
        chain.append(max(kids, key=lambda k: len(skel.subtree(k))))


def _map_by_topology(source: Skeleton, target: Skeleton) -> dict[int, int]:
    sg, tg = source.groups, target.groups
    rest = source.rest_positions()
    m = {0: sg["root"][-1]}
    for part in ("left_leg", "right_leg", "spine", "left_arm", "right_arm", "head"):
        s_chain = _main_chain(source, sg[part])
        t_chain = _main_chain(target, tg[part])
        if part.endswith("leg"):
            # skip zero-length joints at the base of a leg (CMU's LHipJoint)
            s_chain = [j for j in s_chain if np.linalg.norm(rest[j] - rest[source.parents[j]]) > 1e-9] or s_chain
            s_chain = s_chain[: len(t_chain)]
        if not s_chain or not t_chain:
            continue
        if len(s_chain) >= len(t_chain):
            if part.endswith("arm"):
                picks = s_chain[: len(t_chain)]
            else:
                # spread: first and last kept, the rest evenly
                picks = [s_chain[round(i * (len(s_chain) - 1) / max(1, len(t_chain) - 1))] for i in range(len(t_chain))]
            pairs = zip(t_chain, picks)
        else:
            # fewer source joints: keep the ends (a missing collar or spine2 is fine)
            pairs = zip(t_chain[len(t_chain) - len(s_chain) :], s_chain) if part.endswith("arm") else zip(
                [t_chain[round(i * (len(t_chain) - 1) / max(1, len(s_chain) - 1))] for i in range(len(s_chain))], s_chain
            )
        for t, s in pairs:
            m[t] = s
    return m


def _check_mapping(source: Skeleton, target: Skeleton, mapping: dict[int, int]) -> None:
    for t, s in mapping.items():
        a = nearest_mapped_ancestor(target, mapping, t)
        if a is not None and mapping[a] not in source.path_to_root(s)[1:]:
            raise RetargetError(
                f"joint mapping is not consistent with the trees: canonical {target.joint_names[t]!r} -> "
                f"{source.joint_names[s]!r}, but its mapped ancestor {target.joint_names[a]!r} -> "
                f"{source.joint_names[mapping[a]]!r} is not an ancestor of it in {source.name!r}"
            )


def nearest_mapped_ancestor(skel: Skeleton, mapping: dict[int, int], j: int) -> int | None:
    p = skel.parents[j]
    while p >= 0 and p not in mapping:
        p = skel.parents[p]
    return p if p >= 0 else None


# ----------------------------------------------------------------------------- plan
@dataclass(eq=False)
class RetargetPlan:
    """Everything needed to retarget one source skeleton, both ways.

    Attributes:
        source, target: the skeletons.
        mapping: {target joint: source joint}.
        convention: which alias table matched (or "topology").
        unit: metres per source unit (detected or configured).
        unit_name: its name ("cm", "cmu", ...) or "custom".
        scale: metres per source unit after height matching (H_target / H_source).
        height_shift: metres added to the root height (leg-proportion fix).
        alignment: (Jt, 3, 3) the rest alignments ``W`` (identity where unmapped).
        unmapped_rotations: (Js, 3, 3) mean local rotation of each source joint
            over the fitting clips (used for unmapped joints by the inverse).
    """

    source: Skeleton
    target: Skeleton
    mapping: dict[int, int]
    convention: str
    unit: float
    unit_name: str
    scale: float
    height_shift: float
    alignment: torch.Tensor
    unmapped_rotations: torch.Tensor
    segments: dict[int, list[int]] = field(default_factory=dict)
    height_scale: float = 1.0
    root_scale: str = "leg"

    def leg_length(self) -> tuple[float, float]:
        """(source, target) rest thigh + shin length, mean of both sides, in their units."""
        out = []
        for skel, idx in ((self.source, lambda t: self.mapping.get(t)), (self.target, lambda t: t)):
            rest = skel.rest_positions()
            sides = []
            for side in ("L", "R"):
                chain = [idx(self.target.index(f"{side}_{n}")) for n in ("hip", "knee", "ankle")]
                if None in chain:
                    continue
                sides.append(sum(np.linalg.norm(rest[b] - rest[a]) for a, b in zip(chain[:-1], chain[1:])))
            out.append(float(np.mean(sides)) if sides else 0.0)
        return out[0], out[1]

    # -------------------------------------------------------------- fitting
    @classmethod
    def fit(
        cls,
        source: Skeleton,
        motions: list[Motion] | None = None,
        target: Skeleton | None = None,
        aliases: dict[str, dict[str, str]] | None = None,
        unit: float | str | None = None,
        root_scale: str = "leg",
    ) -> "RetargetPlan":
        """Fit a plan for ``source`` (optionally from clips, which fix bone twists).

        ``root_scale`` picks how the root trajectory is scaled (the canonical
        bones are fixed, so this is all that scaling changes): "height", the
        ratio of foot-to-head bone-length sums, or "leg" (default), the ratio of
        thigh + shin lengths, which keeps strides and floor contact consistent
        with the canonical legs when the source's legs are proportionally longer
        or shorter (CMU's are ~10 % longer than SMPL's at equal height).
        """
        target = target or canonical_skeleton()
        mapping, conv = map_joints(source, target, aliases)
        if mapping[0] != 0:
            raise RetargetError(
                f"skeleton {source.name!r}: the canonical pelvis maps to {source.joint_names[mapping[0]]!r}, "
                "which is not the root (collapse the redundant root first)"
            )
        if unit is None:
            unit_value, unit_name = source.unit, _unit_name(source.unit)
        elif isinstance(unit, str):
            if unit not in UNIT_CANDIDATES:
                raise RetargetError(f"unknown unit {unit!r}; valid: {sorted(UNIT_CANDIDATES)}")
            unit_value, unit_name = UNIT_CANDIDATES[unit], unit
        else:
            unit_value, unit_name = float(unit), _unit_name(float(unit))
        segments = {t: [c for c in mapping if nearest_mapped_ancestor(target, mapping, c) == t] for t in mapping}
        Js, Jt = source.num_joints, target.num_joints
        dt = torch.float64
        # mean local rotations of source joints (identity when no clips)
        if motions:
            rots = torch.cat([m.rotations.to(dt) for m in motions], 0)
            unmapped = _chordal_mean(rots)
            frames = [m.to(dt) for m in motions]
        else:
            unmapped = torch.eye(3, dtype=dt).expand(Js, 3, 3).clone()
            frames = []
        plan = cls(
            source=source, target=target, mapping=mapping, convention=conv, unit=unit_value, unit_name=unit_name,
            scale=1.0, height_shift=0.0, alignment=torch.eye(3, dtype=dt).expand(Jt, 3, 3).clone(),
            unmapped_rotations=unmapped, segments=segments,
        )
        # Source segment vectors b in each mapped source joint's frame: from the clips
        # (mean direction) or from the zero pose with unmapped joints at their mean.
        if frames:
            fks = [m.fk() for m in frames]  # once per clip: both globals and positions are used
            Gs = torch.cat([g for g, _ in fks], 0)
            Ps = torch.cat([p for _, p in fks], 0)
        else:

            Gs, Ps = forward_kinematics(unmapped[None], source.translations(1, dtype=dt), source.parents)
        t_rest = torch.as_tensor(target.rest_positions(), dtype=dt)
        W = plan.alignment
        for t in range(Jt):
            if t not in mapping:
                continue
            s = mapping[t]
            segs = [c for c in segments[t] if _seg_ok(t_rest, t, c)]
            a = nearest_mapped_ancestor(target, mapping, t)
            Wp = W[a] if a is not None else torch.eye(3, dtype=dt)
            if not segs:
                W[t] = Wp
                continue
            d = torch.stack([t_rest[c] - t_rest[t] for c in segs])  # (K, 3)
            b = _source_segments(Gs, Ps, s, [mapping[c] for c in segs])  # (F, K, 3)
            b_mean = _unit(_unit(b).mean(0))
            if len(segs) >= 2:
                A = best_fit_rotation(_unit(d), b_mean)  # A d ~ b, i.e. W^-1
                W[t] = A.transpose(-1, -2)
            else:
                d1 = _unit(d[0])
                S = minimal_rotation(Wp @ b_mean[0], d1) @ Wp
                theta = torch.zeros((), dtype=dt)
                if frames and a is not None:
                    L = Gs[:, mapping[a]].transpose(-1, -2) @ Gs[:, s]
                    M = Wp @ L @ S.transpose(-1, -2)
                    tw = twist_angle(M, d1)
                    theta = torch.atan2(torch.sin(tw).mean(), torch.cos(tw).mean())
                W[t] = rotation_about_axis(d1, theta) @ S
        plan.alignment = W
        # scale to the canonical height, then the floor shift from a standing pose
        h_src = source.height()
        if h_src <= 0:
            raise RetargetError(f"skeleton {source.name!r} has zero height")
        plan.height_scale = target.height() * target.unit / h_src
        if root_scale == "height":
            plan.scale = plan.height_scale
        elif root_scale == "leg":
            ls, lt = plan.leg_length()
            plan.scale = lt * target.unit / ls if ls > 0 else plan.height_scale
        else:
            raise RetargetError(f"root_scale must be 'height' or 'leg', got {root_scale!r}")
        plan.root_scale = root_scale
        plan.height_shift = plan._standing_shift()
        if frames:
            # With clips, match the floors directly (median over clips of the
            # lowest foot): bent-leg clips otherwise drift by the leg-length mismatch.
            gaps = []
            for m in frames:
                r = retarget(m, plan)
                fs = float(m.positions()[:, plan.source_feet(), 1].min()) * plan.scale
                ft = float(r.positions()[:, plan.target_feet(), 1].min())
                gaps.append(fs - ft)
            plan.height_shift += float(np.median(gaps))
        return plan

    def target_feet(self) -> list[int]:
        return [self.target.index(n) for n in ("L_ankle", "R_ankle", "L_foot", "R_foot") if n in self.target.joint_names]

    def _standing_shift(self) -> float:
        """Metres to add to the scaled root height so a standing pose keeps its floor."""
        dt = torch.float64
        tgt = self.target
        R = torch.eye(3, dtype=dt).expand(1, tgt.num_joints, 3, 3)
        rest = Motion(tgt, R.clone(), tgt.translations(1, dtype=dt), fps=30.0)
        src = inverse_retarget(rest, self, apply_shift=False)
        p_s = src.positions()[0] * self.scale
        p_t = rest.positions()[0]
        feet_t = self.target_feet()
        feet_s = self.source_feet()
        h_t = float(p_t[0, 1] - p_t[feet_t, 1].min())
        h_s = float(p_s[0, 1] - p_s[feet_s, 1].min())
        return h_t - h_s

    def source_feet(self) -> list[int]:
        """Source joints mapped from the canonical ankles and toes."""
        names = ("L_ankle", "R_ankle", "L_foot", "R_foot")
        return [self.mapping[self.target.index(n)] for n in names if self.target.index(n) in self.mapping]

    def summary(self) -> str:
        m = ", ".join(
            f"{self.target.joint_names[t]}<-{self.source.joint_names[s]}" for t, s in sorted(self.mapping.items())
        )
        return (
            f"retarget {self.source.name!r} -> {self.target.name!r}: convention={self.convention}, "
            f"unit={self.unit_name} ({self.unit:g} m/unit), root scale ({self.root_scale})={self.scale:.5f} m/unit "
            f"(height ratio {self.height_scale:.5f}), "
            f"height_shift={self.height_shift * 100:.1f} cm, {len(self.mapping)} joints mapped: {m}"
        )

    # -------------------------------------------------------------- per-frame corrections
    def corrections(self, Gs: torch.Tensor, Ps: torch.Tensor) -> dict[int, torch.Tensor]:
        """``C_j(t)`` (F, 3, 3) for every mapped target joint with segments, from source FK."""
        dt = Gs.dtype
        t_rest = torch.as_tensor(self.target.rest_positions(), dtype=dt)
        out = {}
        for t, s in self.mapping.items():
            segs = [c for c in self.segments[t] if _seg_ok(t_rest, t, c)]
            if not segs:
                continue
            d = _unit(torch.stack([t_rest[c] - t_rest[t] for c in segs]))
            b = _source_segments(Gs, Ps, s, [self.mapping[c] for c in segs])
            valid = b.norm(dim=-1) > 1e-9
            Wb = _unit(torch.einsum("ij,fkj->fki", self.alignment[t].to(dt), b))
            if len(segs) == 1:
                C = minimal_rotation(d[0].expand_as(Wb[:, 0]), Wb[:, 0])
            else:
                C = best_fit_rotation(d.expand_as(Wb), Wb, valid.to(dt))
            out[t] = C
        return out


def _unit_name(u: float) -> str:
    for k, v in UNIT_CANDIDATES.items():
        if math.isclose(v, u, rel_tol=1e-9):
            return k
    return "custom"


def _unit(v: torch.Tensor) -> torch.Tensor:
    return v / v.norm(dim=-1, keepdim=True).clamp_min(1e-12)


def _seg_ok(t_rest: torch.Tensor, t: int, c: int) -> bool:
    return float((t_rest[c] - t_rest[t]).norm()) > MIN_SEGMENT


def _source_segments(Gs: torch.Tensor, Ps: torch.Tensor, s: int, ends: list[int]) -> torch.Tensor:
    """(F, K, 3) vectors from source joint s to each of ``ends``, in s's local frame."""
    v = Ps[:, ends] - Ps[:, s : s + 1]
    return torch.einsum("fji,fkj->fki", Gs[:, s], v)


def _chordal_mean(R: torch.Tensor) -> torch.Tensor:
    """(F, J, 3, 3) -> (J, 3, 3) rotation closest to the arithmetic mean."""
    import roma

    return roma.special_procrustes(R.mean(0))


# ----------------------------------------------------------------------------- apply
def retarget(motion: Motion, plan: RetargetPlan) -> Motion:
    """Source clip -> canonical clip (local rotations, root position in metres)."""
    if motion.skeleton.num_joints != plan.source.num_joints:
        raise RetargetError(
            f"clip {motion.name!r} has {motion.skeleton.num_joints} joints, the plan's skeleton "
            f"{plan.source.name!r} has {plan.source.num_joints}"
        )
    dt = motion.rotations.dtype
    Gs, Ps = motion.fk()
    C = plan.corrections(Gs, Ps)
    tgt = plan.target
    N = motion.num_frames
    W = plan.alignment.to(dt)
    Gc: list[torch.Tensor] = []
    for t in range(tgt.num_joints):
        p = tgt.parents[t]
        if t in plan.mapping:
            G = Gs[:, plan.mapping[t]] @ W[t].transpose(-1, -2)
            if t in C:
                G = G @ C[t]
        else:
            G = Gc[p]
        Gc.append(G)
    Gc_t = torch.stack(Gc, 1)
    local = Gc_t.clone()
    par = torch.tensor([max(p, 0) for p in tgt.parents])
    local[:, 1:] = Gc_t[:, par[1:]].transpose(-1, -2) @ Gc_t[:, 1:]
    root = Ps[:, plan.mapping[0]] * plan.scale
    root = root + torch.tensor([0.0, plan.height_shift, 0.0], dtype=dt)
    return Motion(tgt, local, tgt.translations(N, root, dtype=dt), fps=motion.fps, name=motion.name)


def inverse_retarget(
    motion: Motion, plan: RetargetPlan, reference: Motion | None = None, apply_shift: bool = True
) -> Motion:
    """Canonical clip -> source skeleton, in source units.

    ``reference`` (a source clip of the same length, e.g. the clip that was
    retargeted) supplies the unmapped joints' rotations, the per-frame segment
    corrections and per-frame translations, which makes the round trip exact;
    without it unmapped joints take their mean rotation from the fitting clips.
    """
    dt = motion.rotations.dtype
    src = plan.source
    N = motion.num_frames
    Gc, Pc = motion.fk()
    W = plan.alignment.to(dt)
    if reference is not None:
        if reference.num_frames != N:
            raise RetargetError(f"reference clip has {reference.num_frames} frames, the motion {N}")
        ref = reference.to(dt)
        Gr, Pr = ref.fk()
        C = plan.corrections(Gr, Pr)
        ref_local = ref.rotations
        trans = ref.translations.clone()
    else:
        C = {}
        ref_local = plan.unmapped_rotations.to(dt).expand(N, -1, -1, -1)
        trans = src.translations(N, dtype=dt)
    inv_map = {s: t for t, s in plan.mapping.items()}
    Gs: list[torch.Tensor] = []
    local = torch.empty((N, src.num_joints, 3, 3), dtype=dt)
    for s in range(src.num_joints):
        p = src.parents[s]
        if s in inv_map:
            t = inv_map[s]
            G = Gc[:, t]
            if t in C:
                G = G @ C[t].transpose(-1, -2)
            G = G @ W[t]
            local[:, s] = G if p < 0 else Gs[p].transpose(-1, -2) @ G
        else:
            local[:, s] = ref_local[:, s]
            G = local[:, s] if p < 0 else Gs[p] @ local[:, s]
        Gs.append(G)
    root = Pc[:, 0]
    if apply_shift:
        root = root - torch.tensor([0.0, plan.height_shift, 0.0], dtype=dt)
    trans[:, 0] = root / plan.scale
    return Motion(src, local, trans, fps=motion.fps, name=motion.name)


# ----------------------------------------------------------------------------- measuring
@dataclass
class RetargetReport:
    """Figures of one retargeted clip (angles in degrees, lengths in metres)."""

    bones: list[str]
    mean_angle: float
    per_bone_angle: dict[str, float]
    worst_bone: str
    floor_error: float
    roundtrip_error: float
    roundtrip_error_no_reference: float


def scored_bones(plan: RetargetPlan, min_length: float = 1e-3) -> list[tuple[int, int]]:
    """(target ancestor, target joint) pairs of bones between two mapped joints.

    A bone is scored when both its canonical and source segments are at least
    ``min_length`` metres (CMU has zero-length ones).
    """
    out = []
    t_rest = plan.target.rest_positions() * plan.target.unit
    s_rest = plan.source.rest_positions() * plan.scale
    for t in sorted(plan.mapping):
        a = nearest_mapped_ancestor(plan.target, plan.mapping, t)
        if a is None:
            continue
        lt = np.linalg.norm(t_rest[t] - t_rest[a])
        # source segment length in a pose-independent way: sum of offsets along the path only if rigid
        path_len = np.linalg.norm(s_rest[plan.mapping[t]] - s_rest[plan.mapping[a]])
        if lt >= min_length and path_len >= min_length:
            out.append((a, t))
    return out


def measure_retarget(source: Motion, plan: RetargetPlan, retargeted: Motion | None = None) -> RetargetReport:
    """Bone-direction, floor and round-trip figures for one clip."""
    src = source.to(torch.float64)
    tgt = retargeted.to(torch.float64) if retargeted is not None else retarget(src, plan)
    Ps = src.positions()
    Pt = tgt.positions()
    bones = scored_bones(plan)
    names, angles = [], []
    for a, t in bones:
        us = _unit(Ps[:, plan.mapping[t]] - Ps[:, plan.mapping[a]])
        ut = _unit(Pt[:, t] - Pt[:, a])
        ang = torch.rad2deg(torch.acos((us * ut).sum(-1).clamp(-1, 1)))
        names.append(f"{plan.target.joint_names[a]}->{plan.target.joint_names[t]}")
        angles.append(float(ang.mean()))
    feet_s = plan.source_feet()
    feet_t = plan.target_feet()
    floor_s = float(Ps[:, feet_s, 1].min()) * plan.scale
    floor_t = float(Pt[:, feet_t, 1].min())
    mapped = sorted(plan.mapping.values())
    back = inverse_retarget(tgt, plan, reference=src).positions()
    back_nr = inverse_retarget(tgt, plan).positions()
    rt = float((back[:, mapped] - Ps[:, mapped]).norm(dim=-1).max()) * plan.unit
    rt_nr = float((back_nr[:, mapped] - Ps[:, mapped]).norm(dim=-1).max()) * plan.unit
    per = dict(zip(names, angles))
    worst = max(per, key=per.get) if per else ""
    return RetargetReport(
        bones=names, mean_angle=float(np.mean(angles)) if angles else 0.0, per_bone_angle=per, worst_bone=worst,
        floor_error=abs(floor_t - floor_s), roundtrip_error=rt, roundtrip_error_no_reference=rt_nr,
    )
