"""The :class:`Skeleton` data structure, topology grouping and heading."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import torch

from mofusion.errors import SkeletonError

GROUP_NAMES = ("root", "left_leg", "right_leg", "spine", "left_arm", "right_arm", "head")
UP = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class CollapsedRoot:
    """A redundant root removed on reading; writing restores it (zero channels)."""

    name: str
    offset: tuple[float, float, float]
    channels: tuple[str, ...]


@dataclass(eq=False)
class Skeleton:
    """A kinematic tree.

    Attributes:
        joint_names: (J,) names, topological order (parents before children).
        parents: (J,) parent index, -1 for the root (joint 0).
        offsets: (J, 3) rest offsets to the parent in the skeleton's units.
        end_sites: joint index -> End Site offset (3,), for export.
        translated: (J,) whether the joint's translation varies per frame (the
            root always does). Others use their offset.
        channels: (J,) BVH channel layout per joint, used when writing, so a file
            read and written keeps its layout (Bandai-Namco: 6 channels each).
        unit: metres per skeleton unit (0.01 for centimetres).
        name: a label, e.g. "bandai" or "canonical".
        collapsed_root: the redundant root removed on reading, if any.
    """

    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    end_sites: dict[int, np.ndarray] = field(default_factory=dict)
    translated: tuple[bool, ...] = ()
    channels: tuple[tuple[str, ...], ...] = ()
    unit: float = 1.0
    name: str = ""
    collapsed_root: CollapsedRoot | None = None

    def __post_init__(self):
        J = len(self.joint_names)
        self.joint_names = tuple(self.joint_names)
        self.parents = tuple(int(p) for p in self.parents)
        self.offsets = np.asarray(self.offsets, dtype=np.float64).reshape(J, 3)
        if len(self.parents) != J:
            raise SkeletonError(f"{J} joint names but {len(self.parents)} parents")
        if J == 0 or self.parents[0] != -1 or any(p < 0 for p in self.parents[1:]):
            raise SkeletonError("joint 0 must be the only root (parent -1)")
        if any(p >= j for j, p in enumerate(self.parents) if j):
            raise SkeletonError("parents must come before their children")
        if len(set(self.joint_names)) != J:
            raise SkeletonError("joint names must be unique")
        if not self.translated:
            self.translated = (True,) + (False,) * (J - 1)
        self.translated = tuple(bool(t) for t in self.translated)
        if not self.channels:
            rot = ("Zrotation", "Yrotation", "Xrotation")
            pos = ("Xposition", "Yposition", "Zposition")
            self.channels = tuple(pos + rot if t else rot for t in self.translated)
        self.channels = tuple(tuple(c) for c in self.channels)

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict:
        """Plain JSON-able form (lists and numbers); :meth:`from_dict` inverts it."""
        return {
            "joint_names": list(self.joint_names),
            "parents": list(self.parents),
            "offsets": self.offsets.tolist(),
            "end_sites": {str(k): np.asarray(v).tolist() for k, v in self.end_sites.items()},
            "translated": list(self.translated),
            "channels": [list(c) for c in self.channels],
            "unit": self.unit,
            "name": self.name,
            "collapsed_root": None if self.collapsed_root is None else {
                "name": self.collapsed_root.name, "offset": list(self.collapsed_root.offset),
                "channels": list(self.collapsed_root.channels)},
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Skeleton":
        cr = d.get("collapsed_root")
        return cls(
            joint_names=tuple(d["joint_names"]),
            parents=tuple(d["parents"]),
            offsets=np.asarray(d["offsets"], dtype=np.float64),
            end_sites={int(k): np.asarray(v, dtype=np.float64) for k, v in d.get("end_sites", {}).items()},
            translated=tuple(d.get("translated", ())),
            channels=tuple(tuple(c) for c in d.get("channels", ())),
            unit=float(d.get("unit", 1.0)),
            name=d.get("name", ""),
            collapsed_root=None if cr is None else CollapsedRoot(cr["name"], tuple(cr["offset"]), tuple(cr["channels"])),
        )

    def signature(self) -> str:
        """A short hash of names, parents and offsets: equal for clips on the same rig."""
        import hashlib

        h = hashlib.sha1(repr((self.joint_names, self.parents)).encode())
        h.update((np.round(self.offsets * self.unit, 4) + 0.0).tobytes())  # +0.0 folds -0.0
        return h.hexdigest()[:12]

    # ------------------------------------------------------------------ structure
    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    def index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise SkeletonError(f"skeleton {self.name!r} has no joint {name!r}") from None

    @cached_property
    def children(self) -> list[list[int]]:
        ch: list[list[int]] = [[] for _ in self.joint_names]
        for j, p in enumerate(self.parents):
            if p >= 0:
                ch[p].append(j)
        return ch

    def subtree(self, j: int) -> list[int]:
        out, stack = [], [j]
        while stack:
            k = stack.pop()
            out.append(k)
            stack.extend(reversed(self.children[k]))
        return sorted(out)

    def rest_positions(self) -> np.ndarray:
        """(J, 3) joint positions with every local rotation at identity (skeleton units)."""
        pos = np.zeros((self.num_joints, 3))
        for j, p in enumerate(self.parents):
            pos[j] = self.offsets[j] + (pos[p] if p >= 0 else 0.0)
        pos[0] = 0.0
        return pos

    def bone_lengths(self) -> np.ndarray:
        """(J,) length of each joint's offset (0 for the root)."""
        L = np.linalg.norm(self.offsets, axis=1)
        L[0] = 0.0
        return L

    def reordered(self, names) -> tuple["Skeleton", list[int]]:
        """The same tree with its joints in the order ``names`` (parents before children).

        Returns (skeleton, perm) with ``perm[k]`` the index in ``self`` of new joint k, so per-joint
        arrays ``x[..., perm, :]`` follow the new order. Raises :class:`SkeletonError` naming the joints
        that are missing or extra, or the first joint that would come before its parent.
        """
        names = tuple(names)
        missing = [n for n in self.joint_names if n not in names]
        extra = [n for n in names if n not in self.joint_names]
        if missing or extra or len(names) != self.num_joints:
            raise SkeletonError(f"skeleton {self.name!r}: cannot reorder its joints to the given names "
                                f"(missing {missing[:8]}, not in the skeleton {extra[:8]})")
        perm = [self.joint_names.index(n) for n in names]
        new_of = {old: k for k, old in enumerate(perm)}
        parents = tuple(-1 if self.parents[old] < 0 else new_of[self.parents[old]] for old in perm)
        for k, p in enumerate(parents):
            if (k == 0) != (p < 0) or p >= k:
                raise SkeletonError(f"skeleton {self.name!r}: in the order given, joint {names[k]!r} does not "
                                    "follow its parent (the root must be first and parents before children)")
        skel = Skeleton(
            joint_names=names, parents=parents, offsets=self.offsets[perm],
            end_sites={new_of[k]: v for k, v in self.end_sites.items()},
            translated=tuple(self.translated[o] for o in perm), channels=tuple(self.channels[o] for o in perm),
            unit=self.unit, name=self.name, collapsed_root=self.collapsed_root,
        )
        return skel, perm

    def path_to_root(self, j: int) -> list[int]:
        out = [j]
        while self.parents[out[-1]] >= 0:
            out.append(self.parents[out[-1]])
        return out

    def translations(self, num_frames: int, root_position: torch.Tensor | None = None, dtype=torch.float64) -> torch.Tensor:
        """(N, J, 3) local translations from the offsets, the root's set to ``root_position`` (N, 3)."""
        t = torch.as_tensor(self.offsets, dtype=dtype).expand(num_frames, -1, -1).clone()
        if root_position is not None:
            t[:, 0] = root_position
        return t

    # ------------------------------------------------------------------ grouping
    @cached_property
    def groups(self) -> dict[str, list[int]]:
        return topology_groups(self)

    def heading_joints(self) -> tuple[int, int, int, int]:
        """(left hip, right hip, left shoulder, right shoulder) joint indices for the heading."""
        g = self.groups
        rest = self.rest_positions()

        def hip(chain):
            # skip zero-length joints at the base of the leg (CMU's LHipJoint)
            for j in chain:
                if np.linalg.norm(rest[j] - rest[0]) > 1e-6:
                    return j
            return chain[0]

        def shoulder(chain):
            return chain[1] if len(chain) >= 4 else chain[0]

        return hip(g["left_leg"]), hip(g["right_leg"]), shoulder(g["left_arm"]), shoulder(g["right_arm"])

    def forward(self, positions: torch.Tensor) -> torch.Tensor:
        """Facing direction on the floor, unit (..., 3) with y = 0, from global joint positions (..., J, 3).

        Geometric: ``up x across`` where ``across`` is (right hip - left hip) + (right shoulder - left
        shoulder), after Holden et al. 2016, so it depends on positions alone. (The LaFAN1 benchmark's
        reference rule, the root's local +Y axis, is the protocol's:
        :func:`mofusion.evaluation.inbetween.protocol.lafan1_forward`.)
        """
        lh, rh, ls, rs = self.heading_joints()
        across = (positions[..., rh, :] - positions[..., lh, :]) + (positions[..., rs, :] - positions[..., ls, :])
        up = torch.tensor([0.0, 1.0, 0.0], dtype=positions.dtype, device=positions.device).expand_as(across)
        f = torch.cross(up, across, dim=-1)
        f = f * torch.tensor([1.0, 0.0, 1.0], dtype=f.dtype, device=f.device)
        return f / f.norm(dim=-1, keepdim=True).clamp_min(1e-9)

    def height(self) -> float:
        """Rest-pose sum of bone lengths from a foot to the head, in skeleton units.

        A bone-length sum rather than a standing height, because some rigs'
        zero pose (Bandai-Namco's) is not a standing pose.
        """
        g = self.groups
        L = self.bone_lengths()
        foot = _main_chain_end(self, g["left_leg"])
        top = _main_chain_end(self, g["head"]) if g["head"] else g["spine"][-1]
        up_path = set(self.path_to_root(foot)) ^ set(self.path_to_root(top))
        return float(sum(L[j] for j in up_path))

    def __repr__(self) -> str:
        return f"Skeleton({self.name!r}, J={self.num_joints}, unit={self.unit})"


# ----------------------------------------------------------------------------- naming
_CAMEL = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+")


def name_tokens(name: str) -> list[str]:
    """Lower-case word tokens of a joint name: 'LHipJoint' -> ['l', 'hip', 'joint']."""
    out = []
    for part in re.split(r"[_\-:.\s|]+", name):
        out.extend(t.lower() for t in _CAMEL.findall(part))
    return out


def side_from_name(name: str) -> int:
    """+1 for left, -1 for right, 0 when the name does not say."""
    toks = set(name_tokens(name))
    left = bool(toks & {"l", "left", "lft"})
    right = bool(toks & {"r", "right", "rt", "rgt"})
    return int(left) - int(right)


# ----------------------------------------------------------------------------- topology
def topology_groups(skel: Skeleton) -> dict[str, list[int]]:
    """Group joints from the tree alone: root, legs, spine, arms, head.

    * The pelvis is the first branching joint below the root that carries a pair of legs; the joints
      on the way to it are the ``root`` group, with the pelvis itself.
    * Legs are a symmetric pair (equal subtree sizes, at least :data:`MIN_LEG_JOINTS` joints each:
      hip, knee, ankle) among the pelvis's children, or among the children of a joint one or two
      levels below it that carries both thighs apart from the spine (Reallusion CC's
      ``CC_Base_Hip -> CC_Base_Pelvis -> thighs`` beside ``CC_Base_Hip -> CC_Base_Waist -> spine``).
      Such carrier joints join the ``root`` group. A first branching joint whose other children are
      no legs (Unreal's ``root`` carrying ``pelvis`` and IK bones) hands over to its largest child.
    * Among the pelvis's children the spine is the largest subtree (the legs' carrier excluded).
    * The spine runs up to the first branching joint (the chest, included); the chest's symmetric
      pair of subtrees are the arms, what remains is the head.
    * Left and right come from joint names where they say so, else from the rest-pose x coordinate
      (+x is the body's left, as on the canonical skeleton).

    Returns a dict with keys :data:`GROUP_NAMES`, each a list of joint indices in tree order (``head``
    may be empty). Raises :class:`SkeletonError` naming the joint where grouping failed and what it
    found there.
    """
    ch = skel.children
    size = [len(skel.subtree(j)) for j in range(skel.num_joints)]
    nm = skel.joint_names

    def describe(joints) -> str:
        return ", ".join(f"{nm[k]!r} ({size[k]} joints)" for k in joints) or "none"

    root_chain = [0]
    tried: list[str] = []
    while True:
        while len(ch[root_chain[-1]]) == 1:
            root_chain.append(ch[root_chain[-1]][0])
        pelvis = root_chain[-1]
        kids = ch[pelvis]
        if not kids:
            raise SkeletonError(f"skeleton {skel.name!r}: cannot find the legs" + "".join(tried) +
                                f"; no joint below {nm[0]!r} has two or more children (a pelvis)")
        found = _find_legs(skel, pelvis, size)
        if found is not None:
            legs, carriers = found
            break
        tried.append(f"; {nm[pelvis]!r} carries {describe(kids)}, and no pair of legs (two equal subtrees of "
                     f"at least {MIN_LEG_JOINTS} joints) among them or up to two joints below them")
        if len(kids) < 2 or len(tried) > 1:  # hand over once, past helper bones beside the pelvis
            raise SkeletonError(f"skeleton {skel.name!r}: cannot find the legs" + "".join(tried))
        root_chain.append(max(kids, key=lambda k: size[k]))  # IK or helper bones beside the real pelvis
    leg_branch = carriers[0] if carriers else None
    spine_cands = [k for k in kids if k not in legs and k != leg_branch]
    if not spine_cands:
        raise SkeletonError(f"skeleton {skel.name!r}: pelvis {nm[pelvis]!r} carries the legs {describe(legs)} but "
                            "no spine beside them")
    spine_root = max(spine_cands, key=lambda k: size[k])
    spine = [spine_root]
    while len(ch[spine[-1]]) == 1:
        spine.append(ch[spine[-1]][0])
    chest = spine[-1]
    ckids = ch[chest]
    arms = _symmetric_pair(ckids, size) if len(ckids) >= 2 else None
    if arms is None:
        raise SkeletonError(f"skeleton {skel.name!r}: no symmetric pair of arms under the chest {nm[chest]!r}, "
                            f"which carries {describe(ckids)}")
    head: list[int] = []
    for k in ckids:
        if k not in arms:
            head.extend(skel.subtree(k))
    # joints beside the legs and the spine (a tail, IK bones, the legs' carrier and its other children)
    side_roots = [k for j in root_chain for k in ch[j] if k not in root_chain and k not in legs and k != spine_root]
    side_roots += [k for c in carriers for k in ch[c] if k not in carriers and k not in legs]
    extra = [j for k in side_roots if k not in carriers for j in skel.subtree(k)] + list(carriers)
    rest = skel.rest_positions()

    def side(chain_root: int) -> float:
        votes = sum(side_from_name(nm[j]) for j in skel.subtree(chain_root))
        return votes if votes != 0 else float(np.sign(rest[skel.subtree(chain_root)][:, 0].mean() - rest[pelvis, 0]))

    def order(pair):
        a, b = pair
        sa, sb = side(a), side(b)
        if sa == sb:
            raise SkeletonError(f"skeleton {skel.name!r}: cannot tell left from right for {nm[a]!r} and {nm[b]!r}")
        return (a, b) if sa > sb else (b, a)

    ll, rl = order(legs)
    la, ra = order(arms)
    return {
        "root": sorted(set(root_chain + extra)),
        "left_leg": skel.subtree(ll),
        "right_leg": skel.subtree(rl),
        "spine": spine,
        "left_arm": skel.subtree(la),
        "right_arm": skel.subtree(ra),
        "head": sorted(head),
    }


#: a leg has at least a hip, a knee and an ankle
MIN_LEG_JOINTS = 3


def _find_legs(skel: Skeleton, pelvis: int, size: list[int]) -> tuple[tuple[int, int], list[int]] | None:
    """((left-or-right leg, other leg), carriers): the legs directly under ``pelvis``, or under a chain
    of at most two carrier joints below one of its children; None when there are none."""
    ch = skel.children

    def legs_among(cands):
        return _symmetric_pair([k for k in cands if size[k] >= MIN_LEG_JOINTS], size)

    direct = legs_among(ch[pelvis])
    if direct is not None:
        return direct, []
    spine_side = max(ch[pelvis], key=lambda k: size[k])  # the spine, arms and head outweigh the legs
    for k in ch[pelvis]:
        if k == spine_side:
            continue
        chain = [k]
        for _ in range(2):
            pair = legs_among(ch[chain[-1]])
            if pair is not None:
                return pair, chain
            if len(ch[chain[-1]]) != 1:
                break
            chain.append(ch[chain[-1]][0])
    return None


def _main_chain_end(skel: Skeleton, group: list[int]) -> int:
    """The last joint of a group's chain from its first joint, following the largest subtree (a head's
    chain ends at the head, not at an eye or a jaw that happens to have a larger index)."""
    j = group[0]
    while True:
        kids = [k for k in skel.children[j] if k in group]
        if not kids:
            return j
        j = max(kids, key=lambda k: len(skel.subtree(k)))


def _symmetric_pair(cands: list[int], size: list[int]) -> tuple[int, int] | None:
    best = None
    for i, a in enumerate(cands):
        for b in cands[i + 1 :]:
            if size[a] == size[b] and (best is None or size[a] > size[best[0]]):
                best = (a, b)
    return best
