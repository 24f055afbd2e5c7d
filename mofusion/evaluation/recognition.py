"""The recognition protocol (ACTOR, Petrovich et al. 2021; MDM, Tevet et al. 2023): an independent
motion classifier scores generated motion for labelled data.

* **Classifier.** A GRU over rotation-invariant joint positions (root-relative, heading-free, metres)
  plus the root's planar velocity and yaw rate in the facing frame (m/s, rad/s), on the canonical
  skeleton at 30 fps. Mean-pooled over time, a small bottleneck (``emb_dim``, the "penultimate"
  features of FID, diversity and multimodality) feeds two heads, content and style, so the two are
  recognised separately. It trains on the real training clips with a fixed seed, on random crops of
  1-5.3 s, and is cached in ``$MOFUSION_CLASSIFIER_CACHE`` (default ``~/.cache/mofusion/classifiers``), keyed by
  its configuration and the training clips.
* **Label space.** The classifier's vocabulary is every label of its training clips (Bandai-Namco's
  dataset-1's 20 contents x 15 styles train it too); scores are the argmax among the *scored* labels
  (dataset-2's 10 contents x 7 styles), so chance is 1/10 and 1/7.
* **Metrics** on the bottleneck features: accuracy (content, style), FID against the real test clips'
  crops, diversity (mean distance over all pairs of samples) and multimodality (mean distance over
  pairs of samples of the same prompt); intervals are a cluster bootstrap over prompts: the test clips
  that share a prompt (the takes of one held-out content-style pair) are resampled together, since their
  samples are draws from one conditional distribution and the pairs, not the takes, are what a split
  samples. Where every clip has its own prompt (the standard split) that is the bootstrap over clips.

Methods return joint positions (L, J, 3) in metres at any frame rate; they are resampled linearly to
30 fps (:func:`mofusion.evaluation.resample.upsample`) before the classifier reads them.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence

from mofusion.evaluation.resample import upsample
from mofusion.metrics.distributions import frechet_distance, mean_pairwise_distance  # noqa: F401 (re-exported)
from mofusion.motion.features import invariant_positions
from mofusion.skeleton.skeleton import Skeleton
from mofusion.utils.io import atomic_torch_save

log = logging.getLogger("mofusion.evaluation")

#: bump when the classifier's inputs, architecture or training change: cached classifiers go stale
CLASSIFIER_VERSION = 1
FPS = 30.0


# ----------------------------------------------------------------------------- inputs
def classifier_inputs(joints: np.ndarray | torch.Tensor, skeleton: Skeleton, fps: float = FPS) -> torch.Tensor:
    """Joint positions (N, J, 3) metres at ``fps`` -> (N, 3 J + 3) float32: heading-free root-relative
    positions (root height kept), then the root's velocity in the facing frame (x, z; m/s) and the yaw
    rate (rad/s), the last frame repeating the one before."""
    P = torch.as_tensor(np.asarray(joints), dtype=torch.float64)
    N, J = P.shape[0], P.shape[1]
    inv, yaw = invariant_positions(P, skeleton)
    vel = torch.zeros(N, 3, dtype=torch.float64)
    if N > 1:
        d = P[1:, 0] - P[:-1, 0]
        c, s = torch.cos(-yaw[:-1]), torch.sin(-yaw[:-1])
        vel[:-1, 0] = c * d[:, 0] + s * d[:, 2]
        vel[:-1, 1] = -s * d[:, 0] + c * d[:, 2]
        vel[:-1, 2] = torch.remainder(yaw[1:] - yaw[:-1] + np.pi, 2 * np.pi) - np.pi
        vel[:-1] *= fps
        vel[-1] = vel[-2]
    return torch.cat([inv.reshape(N, 3 * J), vel], -1).float()


# ----------------------------------------------------------------------------- model
@dataclass
class ClassifierConfig:
    """The classifier's architecture and training (defaults fixed: a change re-trains the cache)."""

    hidden: int = 128
    layers: int = 1
    emb_dim: int = 16
    dropout: float = 0.1
    steps: int = 800
    batch_size: int = 64
    lr: float = 2e-3
    min_crop: int = 30  # frames at 30 fps
    max_crop: int = 160
    seed: int = 0


class MotionClassifier(nn.Module):
    """(B, N, F) inputs and lengths (B,) -> (features (B, emb_dim), content logits, style logits)."""

    def __init__(self, in_dim: int, n_content: int, n_style: int, cfg: ClassifierConfig):
        super().__init__()
        self.register_buffer("mean", torch.zeros(in_dim))
        self.register_buffer("std", torch.ones(in_dim))
        # two stride-2 convolutions (30 -> 7.5 frames a second) before the GRU: a quarter of its
        # sequential steps, which dominate its cost on a CPU
        self.inp = nn.Sequential(nn.Conv1d(in_dim, cfg.hidden, 5, stride=2, padding=2), nn.ReLU(),
                                 nn.Conv1d(cfg.hidden, cfg.hidden, 5, stride=2, padding=2), nn.ReLU())
        self.gru = nn.GRU(cfg.hidden, cfg.hidden, cfg.layers, batch_first=True, bidirectional=True,
                          dropout=cfg.dropout if cfg.layers > 1 else 0.0)
        self.emb = nn.Sequential(nn.Dropout(cfg.dropout), nn.Linear(2 * cfg.hidden, cfg.emb_dim))
        self.content = nn.Linear(cfg.emb_dim, n_content)
        self.style = nn.Linear(cfg.emb_dim, n_style)

    def features(self, x: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        m = (torch.arange(x.shape[1])[None] < lengths[:, None]).to(x.dtype)[..., None]
        h = self.inp((((x - self.mean) / self.std) * m).transpose(1, 2)).transpose(1, 2)
        lengths = (lengths - 1) // 4 + 1  # two stride-2 convolutions, padding 2, kernel 5
        packed = pack_padded_sequence(h, lengths.cpu(), batch_first=True, enforce_sorted=False)
        out, _ = self.gru(packed)
        out, _ = nn.utils.rnn.pad_packed_sequence(out, batch_first=True, total_length=h.shape[1])
        m = (torch.arange(h.shape[1])[None] < lengths[:, None]).to(out.dtype)[..., None]
        return self.emb((out * m).sum(1) / lengths[:, None].to(out.dtype))

    def forward(self, x: torch.Tensor, lengths: torch.Tensor):
        f = self.features(x, lengths)
        return f, self.content(torch.relu(f)), self.style(torch.relu(f))


def _pad(seqs: Sequence[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    lengths = torch.tensor([s.shape[0] for s in seqs])
    x = torch.zeros(len(seqs), int(lengths.max()), seqs[0].shape[-1])
    for i, s in enumerate(seqs):
        x[i, : s.shape[0]] = s
    return x, lengths


@dataclass
class LabelledClip:
    """A real clip: joint positions (N, J, 3) metres at 30 fps on the canonical skeleton, its labels
    and sentence; ``scored`` marks the clips whose labels are in the scored label space."""

    id: str
    joints: np.ndarray
    content: str
    style: str
    text: str
    scored: bool


@dataclass
class Recognizer:
    """A trained classifier with its label space: ``contents``/``styles`` its vocabulary,
    ``scored_contents``/``scored_styles`` the labels an argmax is taken among."""

    model: MotionClassifier
    skeleton: Skeleton
    contents: list[str]
    styles: list[str]
    scored_contents: list[str]
    scored_styles: list[str]
    meta: dict = field(default_factory=dict)

    @torch.no_grad()
    def __call__(self, motions: Sequence[np.ndarray], batch: int = 256) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Joint positions at 30 fps -> (features (n, emb_dim), content (n,), style (n,) predicted labels)."""
        self.model.eval()
        cmask = torch.tensor([c not in self.scored_contents for c in self.contents])
        smask = torch.tensor([s not in self.scored_styles for s in self.styles])
        feats, cs, ss = [], [], []
        inputs = [classifier_inputs(m, self.skeleton) for m in motions]
        for i in range(0, len(inputs), batch):
            x, L = _pad(inputs[i: i + batch])
            f, c, s = self.model(x, L)
            feats.append(f.numpy())
            cs += [self.contents[k] for k in c.masked_fill(cmask, -torch.inf).argmax(-1).tolist()]
            ss += [self.styles[k] for k in s.masked_fill(smask, -torch.inf).argmax(-1).tolist()]
        return np.concatenate(feats).astype(np.float64), np.array(cs), np.array(ss)


def _crop(rng: np.random.Generator, x: torch.Tensor, lo: int, hi: int) -> torch.Tensor:
    N = x.shape[0]
    w = int(rng.integers(min(lo, N), min(hi, N) + 1))
    s = int(rng.integers(0, N - w + 1))
    return x[s: s + w]


def classifier_key(train: Sequence[LabelledClip], cfg: ClassifierConfig) -> str:
    """The cache key: the version, the configuration, and every training clip's id, labels and data."""
    h = hashlib.sha256(json.dumps([CLASSIFIER_VERSION, asdict(cfg)]).encode())
    for c in sorted(train, key=lambda c: c.id):
        h.update(f"{c.id}|{c.content}|{c.style}|{c.joints.shape}".encode())
        h.update(np.ascontiguousarray(c.joints, dtype=np.float32).tobytes())
    return h.hexdigest()[:16]


def default_cache_dir() -> Path:
    """``$MOFUSION_CLASSIFIER_CACHE``, else ``~/.cache/mofusion/classifiers`` (beside the prepared corpora,
    never inside their folder, which ``mofusion data cache`` manages)."""
    return Path(os.environ.get("MOFUSION_CLASSIFIER_CACHE", Path.home() / ".cache" / "mofusion" / "classifiers"))


def train_classifier(train: Sequence[LabelledClip], skeleton: Skeleton, cfg: ClassifierConfig | None = None,
                     cache_dir: str | Path | None = None, progress: bool = True) -> Recognizer:
    """Train (or load from the cache) the classifier on ``train``; the scored labels are those of the
    ``scored`` training clips."""
    cfg = cfg or ClassifierConfig()
    if not train:
        raise ValueError("the classifier needs training clips")
    contents = sorted({c.content for c in train})
    styles = sorted({c.style for c in train})
    scored_c = sorted({c.content for c in train if c.scored})
    scored_s = sorted({c.style for c in train if c.scored})
    key = classifier_key(train, cfg)
    path = Path(cache_dir or default_cache_dir()) / f"classifier-{key}.pt"
    in_dim = classifier_inputs(train[0].joints[:2], skeleton).shape[-1]  # the clips' inputs only if it trains
    model = MotionClassifier(in_dim, len(contents), len(styles), cfg)
    meta = {"key": key, "version": CLASSIFIER_VERSION, "config": asdict(cfg), "train_clips": len(train)}
    if path.exists():
        try:
            saved = torch.load(path, map_location="cpu", weights_only=True)
            model.load_state_dict(saved["state_dict"])
            log.info("classifier: cached %s", path)
            return Recognizer(model.eval(), skeleton, contents, styles, scored_c, scored_s, {**meta, "path": str(path)})
        except (RuntimeError, KeyError, OSError) as e:  # a stale or damaged cache entry: retrain over it
            log.warning("classifier cache %s unreadable (%s): training again", path, e)
    inputs = [classifier_inputs(c.joints, skeleton) for c in train]
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    cat = torch.cat(inputs)
    model.mean.copy_(cat.mean(0))
    model.std.copy_(cat.std(0).clamp_min(1e-3))
    ci = torch.tensor([contents.index(c.content) for c in train])
    si = torch.tensor([styles.index(c.style) for c in train])
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=1e-2)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, cfg.lr, total_steps=cfg.steps, pct_start=0.1)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=cfg.steps, desc="classifier", unit="step", dynamic_ncols=True)
    model.train()
    for step in range(cfg.steps):
        idx = rng.integers(0, len(train), cfg.batch_size)
        x, L = _pad([_crop(rng, inputs[i], cfg.min_crop, cfg.max_crop) for i in idx])
        _, c, s = model(x, L)
        loss = nn.functional.cross_entropy(c, ci[idx]) + nn.functional.cross_entropy(s, si[idx])
        opt.zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        sched.step()
        if bar is not None:
            bar.update(1)
            if step % 50 == 0:
                bar.set_postfix(loss=f"{loss.item():.3f}")
    if bar is not None:
        bar.close()
    model.eval()
    atomic_torch_save({"state_dict": model.state_dict(), "meta": meta, "contents": contents, "styles": styles}, path)
    return Recognizer(model, skeleton, contents, styles, scored_c, scored_s, {**meta, "path": str(path)})


# ----------------------------------------------------------------------------- metrics
@dataclass
class Scored:
    """A row's samples as the classifier saw them: per sample its query (test clip) index, prompt,
    features and predicted labels; ``truth`` the queries' labels."""

    query: np.ndarray
    prompt: np.ndarray
    features: np.ndarray
    content: np.ndarray
    style: np.ndarray


def prompt_clusters(prompts: Sequence[str]) -> np.ndarray:
    """One cluster id per query (test clip): clips with the same prompt share one, numbered in order of
    first appearance, so that distinct prompts give ``arange(len(prompts))``."""
    ids: dict[str, int] = {}
    return np.array([ids.setdefault(p, len(ids)) for p in prompts], dtype=np.int64)


def bootstrap_draws(rng: np.random.Generator, clusters: np.ndarray, boots: int) -> list[np.ndarray]:
    """``boots`` cluster-bootstrap draws of query indices: each draws as many clusters as there are, with
    replacement, each contributing all its queries. With one query per cluster (``clusters = arange(n)``)
    every draw is exactly ``rng.integers(0, n, n)``."""
    n = int(clusters.max()) + 1
    members = [np.flatnonzero(clusters == c) for c in range(n)]
    return [np.concatenate([members[c] for c in rng.integers(0, n, n)]) for _ in range(boots)]


def _clusters(clusters: np.ndarray | None, nq: int) -> np.ndarray:
    if clusters is None:
        return np.arange(nq)
    clusters = np.asarray(clusters)
    if clusters.shape != (nq,):
        raise ValueError(f"clusters: one id per test clip expected ({nq}), got shape {clusters.shape}")
    return clusters


def _stats(s: Scored, ref: Scored, truth_c: np.ndarray, truth_s: np.ndarray, clips: np.ndarray) -> dict:
    """The row's numbers on the queries ``clips`` (indices, repeats allowed: a bootstrap draw)."""
    sel = np.concatenate([np.flatnonzero(s.query == q) for q in clips])
    rsel = np.concatenate([np.flatnonzero(ref.query == q) for q in clips])
    tc, ts = truth_c[s.query[sel]], truth_s[s.query[sel]]
    return {"content_acc": float((s.content[sel] == tc).mean()), "style_acc": float((s.style[sel] == ts).mean()),
            "fid": frechet_distance(s.features[sel], ref.features[rsel])}


def summarize(s: Scored, ref: Scored, truth_c: np.ndarray, truth_s: np.ndarray, boots: int = 200,
              seed: int = 0, clusters: np.ndarray | None = None) -> dict:
    """Accuracy (content, style), FID against ``ref``, diversity and multimodality, with cluster-bootstrap
    95% intervals: ``clusters`` (one id per test clip, :func:`prompt_clusters`; None: each clip its own) are
    resampled, the same draws for every row given the same ``seed``."""
    nq = len(truth_c)
    clusters = _clusters(clusters, nq)
    out = _stats(s, ref, truth_c, truth_s, np.arange(nq))
    rng = np.random.default_rng(seed)
    draws = [_stats(s, ref, truth_c, truth_s, d) for d in bootstrap_draws(rng, clusters, boots)]
    for k in ("content_acc", "style_acc", "fid"):
        out[f"{k}_ci"] = ([float(np.percentile([d[k] for d in draws], q)) for q in (2.5, 97.5)] if draws
                          else [float("nan")] * 2)
    out["diversity"] = mean_pairwise_distance(s.features)
    groups = [s.features[s.prompt == p] for p in np.unique(s.prompt)]
    out["multimodality"] = float(np.nanmean([mean_pairwise_distance(g) for g in groups]))
    out["samples"] = int(len(s.query))
    return out


def paired_difference(a: Scored, b: Scored, truth_c: np.ndarray, truth_s: np.ndarray, boots: int = 1000,
                      seed: int = 0, clusters: np.ndarray | None = None) -> dict:
    """Accuracy of ``a`` minus that of ``b`` (content, style) with a paired cluster-bootstrap 95% interval
    (``clusters`` as in :func:`summarize`)."""
    nq = len(truth_c)
    clusters = _clusters(clusters, nq)

    def per_query(s: Scored, truth, pred):
        return np.array([(pred[s.query == q] == truth[q]).mean() for q in range(nq)])

    out = {}
    for name, truth in (("content", truth_c), ("style", truth_s)):
        da = per_query(a, truth, getattr(a, name)) - per_query(b, truth, getattr(b, name))
        rng = np.random.default_rng(seed)
        boots_ = [da[d].mean() for d in bootstrap_draws(rng, clusters, boots)]
        out[name] = {"diff": float(da.mean()), "ci": [float(np.percentile(boots_, q)) for q in (2.5, 97.5)]}
    return out


# ----------------------------------------------------------------------------- protocol
#: a method: (prompts, durations in seconds, samples per prompt, seed) -> per prompt, ``k`` joint arrays
#: (L, J, 3) metres, and their frame rate
Method = Callable[[list[str], list[float], int, int], tuple[list[list[np.ndarray]], float]]


def window_frames(clip_frames: int, max_seconds: float, gen_fps: float = 12.5) -> tuple[int, int]:
    """(frames at ``gen_fps``, frames at 30 fps) of a query: the clip's span capped at ``max_seconds``,
    generated at ``gen_fps`` and upsampled to 30 fps (``floor((n - 1) 30 / gen_fps) + 1``)."""
    span = min((clip_frames - 1) / FPS, max_seconds)
    n = int(np.floor(span * gen_fps + 1e-9)) + 1
    return n, int(np.floor((n - 1) * FPS / gen_fps + 1e-9)) + 1


def score_samples(recognizer: Recognizer, samples: list[list[np.ndarray]], fps: float, prompts: list[str],
                  frames30: list[int]) -> Scored:
    """Resample every sample to 30 fps (cut to its query's window) and run the classifier."""
    flat, q = [], []
    for i, group in enumerate(samples):
        for m in group:
            x = np.asarray(m, dtype=np.float64)
            x = x if abs(fps - FPS) < 1e-9 else upsample(x, fps, FPS)
            flat.append(x[: frames30[i]])
            q.append(i)
    f, c, s = recognizer(flat)
    q = np.array(q)
    return Scored(q, np.array(prompts)[q], f, c, s)


def real_crops(test: Sequence[LabelledClip], frames30: list[int], k: int, seed: int) -> list[list[np.ndarray]]:
    """``k`` random crops of each test clip, of its query's window length (the "real" row and FID's reference)."""
    rng = np.random.default_rng(seed)
    out = []
    for c, w in zip(test, frames30):
        N = c.joints.shape[0]
        out.append([c.joints[s: s + w] for s in rng.integers(0, N - min(w, N) + 1, k)])
    return out


class RetrievalMethod:
    """Nearest-text retrieval: the training clips whose sentence embedding (``embed``: sentences ->
    (n, d) unit vectors) is nearest the prompt's; sample j is one of them at random, a random crop of the
    query's duration."""

    def __init__(self, train: Sequence[LabelledClip], embed: Callable[[list[str]], np.ndarray]):
        self.train = list(train)
        self.sentences = sorted({c.text for c in self.train})
        self.embed = embed
        self.E = np.asarray(embed(self.sentences))
        self.by_text = {t: [c for c in self.train if c.text == t] for t in self.sentences}

    def nearest(self, prompts: list[str]) -> list[str]:
        sims = np.asarray(self.embed(prompts)) @ self.E.T
        return [self.sentences[i] for i in sims.argmax(1)]

    def __call__(self, prompts, seconds, k, seed):
        rng = np.random.default_rng(seed)
        out = []
        for t, sec in zip(self.nearest(prompts), seconds):
            w = int(np.floor(sec * FPS + 1e-9)) + 1
            group = []
            for _ in range(k):
                c = self.by_text[t][int(rng.integers(len(self.by_text[t])))]
                N = c.joints.shape[0]
                s = int(rng.integers(0, N - min(w, N) + 1))
                group.append(c.joints[s: s + w])
            out.append(group)
        return out, FPS


def evaluate_rows(recognizer: Recognizer, test: Sequence[LabelledClip], methods: dict[str, Method], k: int = 10,
                  max_seconds: float = 5.12, gen_fps: float = 12.5, seed: int = 0,
                  boots: int = 200) -> tuple[dict[str, dict], dict[str, Scored]]:
    """Every method's row (``summarize``) on the test clips, plus the "real" row (a second set of crops of
    the real test clips); FID's reference is one fixed set of real crops. Returns (rows, scored samples)."""
    truth_c = np.array([c.content for c in test])
    truth_s = np.array([c.style for c in test])
    prompts = [c.text for c in test]
    wins = [window_frames(c.joints.shape[0], max_seconds, gen_fps) for c in test]
    frames30 = [w[1] for w in wins]
    seconds = [(w[0] - 1) / gen_fps for w in wins]
    ref = score_samples(recognizer, real_crops(test, frames30, k, seed + 1000), FPS, prompts, frames30)
    scored = {"real": score_samples(recognizer, real_crops(test, frames30, k, seed), FPS, prompts, frames30)}
    for name, method in methods.items():
        samples, fps = method(prompts, seconds, k, seed)
        scored[name] = score_samples(recognizer, samples, fps, prompts, frames30)
    clusters = prompt_clusters(prompts)
    rows = {name: summarize(s, ref, truth_c, truth_s, boots, seed, clusters) for name, s in scored.items()}
    return rows, scored


def markdown(rows: dict[str, dict], chance: tuple[float, float] | None = None) -> str:
    """The rows as a markdown table (accuracy and FID with their 95% intervals)."""
    head = "| row | content acc | style acc | FID | diversity | multimodality |"
    lines = [head, "| --- | --- | --- | --- | --- | --- |"]
    for name, r in rows.items():
        def ci(k, fmt="{:.1%}"):
            lo, hi = r[f"{k}_ci"]
            return f"{fmt.format(r[k])} [{fmt.format(lo)}, {fmt.format(hi)}]"

        lines.append(f"| {name} | {ci('content_acc')} | {ci('style_acc')} | {ci('fid', '{:.2f}')} | "
                     f"{r['diversity']:.2f} | {r['multimodality']:.2f} |")
    if chance:
        lines.append(f"\nChance: content {chance[0]:.0%}, style {chance[1]:.0%}.")
    return "\n".join(lines)
