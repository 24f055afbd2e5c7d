"""The TEMOS text-to-motion protocol, and its "mean motion" baseline.

* A method gets the sentences and the lengths (frames at 12.5 fps, the ground truth's duration)
  and returns joint positions (metres, Y up) at 12.5 fps on the benchmark's skeleton.
* Its output is upsampled linearly to the ground truth's rate (100 Hz for KIT, TEMOS's rule;
  30 fps for Bandai-Namco) and compared over the common length with APE and AVE
  (:mod:`mofusion.metrics.text`), in all four variants, best of 1 and of k.
* Datasets: Bandai-Namco's labelled clips on the canonical skeleton at 30 fps (the default here:
  the content and style labels give the sentences; test = the split file's test clips, the
  training split fits baselines), and KIT-ML (MMM motions at 100 Hz) when the user has it.
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from mofusion.metrics import APE, AVE, BestOfK
from mofusion.skeleton.skeleton import Skeleton
from mofusion.data.cache import PrepareOptions, prepare
from mofusion.data.config import source_config
from mofusion.data.source import source_class
from mofusion.data.splits import load_split_file
from mofusion.motion.features import decode

GEN_FPS = 12.5


@dataclass
class TextClip:
    """A test or training clip: its sentences and joint positions (N, J, 3) in metres at ``fps``."""

    id: str
    texts: tuple[str, ...]
    joints: np.ndarray
    fps: float


Method = Callable[[list[str], list[int]], list[np.ndarray]]


def generation_length(clip: TextClip, gen_fps: float = GEN_FPS) -> int:
    """Frames at ``gen_fps`` within the clip's span: ``floor((N - 1) gen_fps / fps) + 1``, which is TEMOS's
    ``len(arange(0, N, 8))`` = ceil(N / 8) for 100 Hz -> 12.5 fps."""
    return int(np.floor((clip.joints.shape[0] - 1) / clip.fps * gen_fps + 1e-9)) + 1


def upsample(x: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    """Linear resampling along time of (L, J, 3); frames run while inside the input's span."""
    L = x.shape[0]
    M = int(np.floor((L - 1) / fps_in * fps_out + 1e-9)) + 1
    t = np.arange(M) * fps_in / fps_out
    i0 = np.clip(np.floor(t).astype(int), 0, L - 1)
    i1 = np.clip(i0 + 1, 0, L - 1)
    a = (t - i0)[:, None, None]
    return x[i0] * (1 - a) + x[i1] * a


def resample_frames(x: np.ndarray, M: int) -> np.ndarray:
    """Linear resampling of (L, J, 3) to M frames spanning the same duration."""
    L = x.shape[0]
    t = np.linspace(0, L - 1, M)
    i0 = np.floor(t).astype(int)
    i1 = np.minimum(i0 + 1, L - 1)
    a = (t - i0)[:, None, None]
    return x[i0] * (1 - a) + x[i1] * a


def _first_frame_frame(joints: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """Joints expressed with frame 0's root at the origin (in the plane) and frame 0 facing +Z."""
    f = skeleton.forward(torch.as_tensor(joints[:1])).numpy()[0]
    ang = np.arctan2(f[0], f[2])
    c, s = np.cos(-ang), np.sin(-ang)
    R = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    x = joints.copy()
    x[..., [0, 2]] -= joints[0, 0, [0, 2]]
    return x @ R.T


class MeanMotion:
    """The average training clip: each clip in its first-frame frame, resampled to ``knots`` samples
    over its duration, averaged; a query of L frames gets that mean resampled to L frames."""

    def __init__(self, train: list[TextClip], skeleton: Skeleton, knots: int = 64):
        tracks = [resample_frames(_first_frame_frame(c.joints, skeleton), knots) for c in train]
        if not tracks:
            raise ValueError("MeanMotion needs training clips")
        self.mean = np.mean(tracks, axis=0)

    def __call__(self, texts: list[str], lengths: list[int]) -> list[np.ndarray]:
        return [resample_frames(self.mean, L) for L in lengths]


def evaluate(method: Method, test: list[TextClip], skeleton: Skeleton, k: int = 10, floor_unit: float = 1.0,
             gen_fps: float = GEN_FPS, seed_fn=None, heading: str = "hips_shoulders", select: str | None = None) -> dict:
    """{"@1": {APE_*, AVE_*}, f"@{k}": {...}} over the test clips; sample i of k calls ``method`` once more
    (``seed_fn(i)``, if given, runs before each call, so stochastic methods can be seeded)."""
    results = {}
    texts = [c.texts[0] if c.texts else "" for c in test]
    lengths = [generation_length(c, gen_fps) for c in test]
    samples = []
    for i in range(k):
        if seed_fn is not None:
            seed_fn(i)
        samples.append(method(texts, lengths))
    for kk in sorted({1, k}):
        ape = BestOfK(APE(skeleton, floor_unit, heading), select)
        ave = BestOfK(AVE(skeleton, floor_unit, heading), select)
        for j, c in enumerate(test):
            preds = [upsample(np.asarray(s[j]), gen_fps, c.fps) for s in samples[:kk]]
            n = min(min(p.shape[0] for p in preds), c.joints.shape[0])
            P = torch.as_tensor(np.stack([p[:n] for p in preds]))[:, None]
            T = torch.as_tensor(c.joints[:n])[None]
            ape.update(P, T, [n])
            ave.update(P, T, [n])
        results[f"@{kk}"] = {**{k2: float(v) for k2, v in ape.compute().items()},
                             **{k2: float(v) for k2, v in ave.compute().items()}}
    return results


def bandai_text_clips(cache_dir: str | None = None, fps: float = 30.0) -> tuple[list[TextClip], list[TextClip], Skeleton]:
    """Bandai-Namco on the canonical skeleton at ``fps`` (through the prepared cache): (train, test, skeleton).

    Test: the test clips of ``conf/splits/bandai.yaml``; train: the training split (val excluded).
    """

    corpus = prepare("bandai", source_config("bandai"), PrepareOptions(fps=fps, cache_dir=cache_dir))
    rules = load_split_file("bandai")
    train, test = [], []
    for i, rec in enumerate(corpus.clips):
        split = "test" if any(fnmatch.fnmatchcase(rec.id, g) for g in rules["test"]) else (
            "val" if any(fnmatch.fnmatchcase(rec.id, g) for g in rules["val"]) else "train")
        if split == "val":
            continue
        m = decode(torch.from_numpy(np.array(corpus.clip_features(i))), corpus.skeleton, fps)
        clip = TextClip(rec.id, tuple(rec.texts), m.positions().numpy(), fps)
        (test if split == "test" else train).append(clip)
    return train, test, corpus.skeleton


#: TEMOS's 21 MMM joints ("mmm" joint type), named as on the folded MMM model of mofusion.formats.mmm
TEMOS_MMM_JOINTS = ("root", "BP", "BT", "BLN", "BUN", "L_S", "L_E", "L_W", "R_S", "R_E", "R_W",
                    "L_H", "L_K", "L_A", "L_Mrot", "L_Fx", "R_H", "R_K", "R_A", "R_Mrot", "R_Fx")  # fmt: skip


def joint_subset(skeleton: Skeleton, names) -> tuple[Skeleton, list[int]]:
    """The skeleton restricted to ``names`` (parents: nearest kept ancestor), and their indices."""
    idx = [skeleton.index(n) for n in names]
    keep = {j: k for k, j in enumerate(idx)}
    parents = []
    for j in idx:
        p = skeleton.parents[j]
        while p >= 0 and p not in keep:
            p = skeleton.parents[p]
        parents.append(keep[p] if p >= 0 else -1)
    rest = skeleton.rest_positions()
    offsets = [rest[j] - (rest[idx[parents[k]]] if parents[k] >= 0 else rest[j]) for k, j in enumerate(idx)]
    sub = Skeleton(tuple(names), tuple(parents), np.asarray(offsets), unit=skeleton.unit, name=f"{skeleton.name}-subset")
    return sub, idx


def kit_text_clips(root: str | None = None, annotations: str | None = None,
                   test_ids: str | None = None) -> tuple[list[TextClip], list[TextClip], Skeleton]:
    """KIT-ML at 100 Hz on TEMOS's 21 MMM joints (of the folded MMM model): (train, test, skeleton).

    The split comes from the annotations' split files (the TMR / HumanML3D split), or ``test_ids``:
    a file of test ids, e.g. TEMOS's ``datasets/kit-splits/test`` (then everything else trains).
    """
    ids = set(open(test_ids).read().split()) if test_ids else None

    opts = {k: v for k, v in (("root", root), ("annotations", annotations)) if v}
    src = source_class("kit")(source_config("kit", opts))
    train, test, skel = [], [], None
    for it in src.items():
        c = src.load(it)
        skel, idx = joint_subset(c.motion.skeleton, TEMOS_MMM_JOINTS)
        tc = TextClip(c.id, c.texts, c.motion.positions().numpy()[:, idx], c.motion.fps)
        split = ("test" if c.id in ids else "train") if ids is not None else c.split
        if split == "test":
            test.append(tc)
        elif split == "train":
            train.append(tc)
    return train, test, skel


def markdown(results: dict, name: str) -> str:
    cols = [f"{m}_{v}" for m in ("APE", "AVE") for v in ("root", "traj", "pose", "joints")]
    rows = ["| method | k | " + " | ".join(cols) + " |", "| --- | --- |" + " --- |" * len(cols)]
    for kk, r in results.items():
        rows.append(f"| {name} | {kk} | " + " | ".join(f"{r[c]:.4f}" for c in cols) + " |")
    return "\n".join(rows)
