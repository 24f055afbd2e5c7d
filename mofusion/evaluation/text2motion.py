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
from pathlib import Path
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
from mofusion.evaluation.resample import resample_frames, upsample  # noqa: F401  (part of this protocol's API)
from mofusion.stages.common import FULL_SPAN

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
    (``seed_fn(i)``, if given, runs before each call, so stochastic methods can be seeded), unless the
    method has ``sample_k(texts, lengths, k)``, which draws the k samples at once."""
    results = {}
    texts = [c.texts[0] if c.texts else "" for c in test]
    lengths = [generation_length(c, gen_fps) for c in test]
    samples = []
    sample_k = getattr(method, "sample_k", None)  # a method that draws all k samples in one batch
    if sample_k is not None and seed_fn is None:
        samples = sample_k(texts, lengths, k)
    for i in range(k - len(samples)):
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


# ----------------------------------------------------------------------------- labelled data, methods
def bandai_labelled_clips(split: str = "bandai", cache_dir: str | None = None, fps: float = 30.0):
    """Bandai-Namco (both datasets) on the canonical skeleton at ``fps``, through the prepared cache, as
    :class:`~mofusion.evaluation.recognition.LabelledClip` by the split file ``split``:
    ``({"train": [...], "val": [...], "test": [...]}, skeleton)``. Dataset-2's clips are the scored ones
    (its 10 contents x 7 styles); dataset-1's train the classifier only, so test and val keep dataset-2's."""
    from mofusion.data.splits import assign_split
    from mofusion.evaluation.recognition import LabelledClip

    corpus = prepare("bandai", source_config("bandai"), PrepareOptions(fps=fps, cache_dir=cache_dir))
    rules = load_split_file(split)
    out: dict[str, list] = {"train": [], "val": [], "test": []}
    for i, rec in enumerate(corpus.clips):
        s = assign_split(rec.id, None, rules)
        scored = rec.id.startswith("dataset-2")
        if s != "train" and not scored:
            s = "train"  # a glob that caught a dataset-1 clip: dataset-1 is never scored
        m = decode(torch.from_numpy(np.array(corpus.clip_features(i))), corpus.skeleton, fps)
        out[s].append(LabelledClip(rec.id, m.positions().numpy(), rec.labels["content"], rec.labels["style"],
                                   rec.texts[0], scored))
    return out, corpus.skeleton


class ModelMethod:
    """A text-trained checkpoint (pretraining or ``finetune_text2motion``) as a method: samples at its
    frame rate with classifier-free guidance ``guidance`` and ``steps`` respaced steps, decoded by FK to
    joint positions in metres on the canonical skeleton (a native-skeleton model's output retargeted
    there). Queries are grouped by length, one batch per length."""

    def __init__(self, ckpt, guidance: float = 1.0, steps: int | None = 20, batch: int = 512,
                 bf16: bool | None = None, parts_of=None, contrast_of=None, contrast: float = 0.0, prompt_of=None,
                 style_contrast_of=None, style_contrast: float = 0.0, contrast_span=FULL_SPAN,
                 style_contrast_span=FULL_SPAN):
        """``ckpt``: a checkpoint path, or a stage module already loaded (several scales share one).
        ``prompt_of``: a query's sentence -> the sentence the model is prompted with (e.g. its labels as
        the phrases it was trained with); None: the query itself. ``parts_of`` and ``contrast_of`` also
        read the query, and must give sentences written the model's way.
        ``parts_of``: prompt -> its parts (e.g. the action alone and the style alone): composed guidance
        (:meth:`CanonicalSampling.sample`'s ``text_parts``) instead of guidance on the whole prompt.
        ``contrast_of``: prompt -> its contrast prompt (e.g. its style alone), with scale ``contrast``: contrast
        guidance (:meth:`CanonicalSampling.sample`'s ``text_contrast``). ``style_contrast_of``: prompt -> a
        second contrast prompt (e.g. its content alone, which stresses the style), with its own scale
        ``style_contrast`` (``sample``'s ``contrasts``). ``contrast_span`` / ``style_contrast_span``: the
        ``(lo, hi)`` fractions of T whose steps each term applies at (``sample``'s contrast triples)."""
        from mofusion.stages.checkpoint import load_stage
        from mofusion.utils.hardware import bf16_is_fast

        self.module = ckpt if not isinstance(ckpt, (str, Path)) else load_stage(
            ckpt, expect=("pretrain", "finetune_text2motion"), hint="text benchmarks need a text-trained checkpoint")
        if "text" not in self.module.encoders:
            raise ValueError(f"{ckpt}: trained without text (text.enabled=false)")
        from mofusion.skeleton import canonical_skeleton

        names = self.module.skeleton.joint_names
        # the protocols compare joints on the canonical skeleton, by index: a model fine-tuned on a native
        # skeleton is scored after its output is retargeted there (a plan fitted on the decoded rig's rest pose)
        self.native = tuple(names) != tuple(canonical_skeleton().joint_names)
        self.plan = None
        self.guidance, self.steps, self.batch = float(guidance), steps, int(batch)
        self.parts_of = parts_of
        self.contrast_of, self.contrast = contrast_of, float(contrast)
        self.style_contrast_of, self.style_contrast = style_contrast_of, float(style_contrast)
        self.spans = (tuple(contrast_span), tuple(style_contrast_span))
        self.prompt_of = prompt_of
        self.fps = float(self.module.meta["fps"])
        self.bf16 = bf16_is_fast("cpu")[0] if bf16 is None else bool(bf16)

    def generate(self, texts: list[str], frames: list[int], seed: int) -> list[np.ndarray]:
        """One sample per (text, frames): joint positions (frames, J, 3) in metres."""
        out: list[np.ndarray | None] = [None] * len(texts)
        skel = self.module.skeleton
        g = torch.Generator().manual_seed(int(seed))
        for L in sorted(set(frames)):
            idx = [i for i, f in enumerate(frames) if f == L]
            for b in range(0, len(idx), self.batch):
                part = idx[b: b + self.batch]
                prompts = [texts[i] for i in part]
                if self.parts_of is not None and self.guidance != 0.0:
                    split = [self.parts_of(p) for p in prompts]
                    kw = {"text_parts": [[sp[k] for sp in split] for k in range(len(split[0]))]}
                else:
                    kw = {"text": prompts if self.prompt_of is None else [self.prompt_of(p) for p in prompts]}
                    terms = [(of, lam, span) for of, lam, span in
                             ((self.contrast_of, self.contrast, self.spans[0]),
                              (self.style_contrast_of, self.style_contrast, self.spans[1]))
                             if of is not None and lam != 0.0]
                    if terms and self.guidance != 0.0:
                        kw["contrasts"] = [([of(p) for p in prompts], lam, span) for of, lam, span in terms]
                with torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.bf16):
                    x = self.module.sample(len(part), int(L), steps=self.steps, generator=g, guidance=self.guidance,
                                           **kw)
                for i, xi in zip(part, x.float()):
                    m = decode(xi.double(), skel, self.fps)  # metres: the decoded rig's unit is 1
                    if self.native:
                        from mofusion.skeleton.retarget import RetargetPlan, retarget

                        self.plan = self.plan or RetargetPlan.fit(m.skeleton)
                        m = retarget(m, self.plan)
                    out[i] = m.positions().numpy()
        return out  # type: ignore[return-value]

    def __call__(self, prompts, seconds, k, seed):
        """The recognition protocol's interface: ``k`` samples per prompt of ``seconds``."""
        frames = [int(np.floor(s * self.fps + 1e-9)) + 1 for s in seconds]
        flat = self.generate([p for p in prompts for _ in range(k)], [f for f in frames for _ in range(k)], seed)
        return [flat[i * k:(i + 1) * k] for i in range(len(prompts))], self.fps

    def temos(self) -> Method:
        """The TEMOS protocol's interface: (sentences, lengths at 12.5 fps) -> one sample each; a
        generator seeded per call by ``evaluate``'s ``seed_fn``."""
        if abs(self.fps - GEN_FPS) > 1e-6:
            raise ValueError(f"the TEMOS protocol generates at {GEN_FPS} fps; the checkpoint runs at {self.fps}")
        state = {"seed": 0}

        def method(texts, lengths):
            state["seed"] += 1
            return self.generate(texts, lengths, state["seed"])

        def sample_k(texts, lengths, k):  # the k draws in one batch per length: k times fewer model calls
            flat = self.generate([t for _ in range(k) for t in texts], [n for _ in range(k) for n in lengths], 1)
            return [flat[i * len(texts):(i + 1) * len(texts)] for i in range(k)]

        method.sample_k = sample_k
        return method


class Retrieval:
    """TEMOS protocol baseline: the training clip whose sentence embedding is nearest (ties: the first),
    resampled to 12.5 fps and cut or held at its last frame to the query's length."""

    def __init__(self, train: list[TextClip], embed):
        self.train = [c for c in train if c.texts]
        sentences = [c.texts[0] for c in self.train]
        self.E = np.asarray(embed(sentences))
        self.embed = embed

    def __call__(self, texts: list[str], lengths: list[int]) -> list[np.ndarray]:
        picks = (np.asarray(self.embed(texts)) @ self.E.T).argmax(1)
        out = []
        for p, L in zip(picks, lengths):
            c = self.train[int(p)]
            x = resample_frames(c.joints, generation_length(c))
            x = np.concatenate([x, np.repeat(x[-1:], max(0, L - x.shape[0]), 0)])[:L]
            out.append(x)
        return out


def text_embedder(path: str | None = None):
    """Sentences -> (n, d) unit sentence embeddings from the frozen text encoder (default: the offline MiniLM)."""
    from mofusion.nn.encoders import TextEncoder

    enc = TextEncoder(path)
    return lambda sentences: enc.sentence_embeddings(list(sentences)).numpy()
