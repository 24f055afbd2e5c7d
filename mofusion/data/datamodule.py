"""MotionDataModule: prepared corpora -> batches of windows, for every stage.

* ``prepare_data`` (rank 0 of each node) prepares every configured source into the
  cache; ``setup`` opens the caches (waiting on the prepare lock if another process
  holds it), assigns splits, applies exclusions and fits the normaliser on the
  training clips.
* Training batches are a pure function of ``(seed, step, rank)``: a resumed run
  draws exactly what the uninterrupted run would have, and each DDP rank draws
  from its own disjoint shard of clips.
* A batch draws one window length ``w`` (from a clip picked in proportion to its
  frames, uniform in ``[min_frames, min(max_frames, its length)]``), then picks
  sources by weight and clips of at least ``w`` frames in proportion to their
  number of windows, so every frame is about equally likely.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass, is_dataclass

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from mofusion.data.batch import Conditions, MotionBatch
from mofusion.data.cache import PreparedCorpus, PrepareOptions, prepare
from mofusion.data.config import DataConfig
from mofusion.data.source import DataError, source_class
from mofusion.data.splits import assign_split, hash_fraction, load_split_file, resolve_exclusions
from mofusion.motion.features import Normalizer

log = logging.getLogger("mofusion.data")

_STREAMS = {"train": 0, "val": 1}


@dataclass
class Pool:
    """The clips of one corpus that a split (and rank) may draw from."""

    corpus: PreparedCorpus
    clips: np.ndarray  # (C,) clip indices into corpus.clips
    lengths: np.ndarray  # (C,) frames
    weight: float

    @property
    def name(self) -> str:
        return self.corpus.name


def _music_feature_windows(pools_clips, w: int, fps: float, lengths: list[int] | None):
    """(B, w, 35) music features aligned with the picked windows' frames and their (B, w) mask; None when no
    picked clip has music. Frame k of a window starting at ``start`` reads the track's feature row
    ``round(music_offset * fps) + start + k``."""
    from mofusion.formats.music import MUSIC_DIM, music_window

    feats = torch.zeros(len(pools_clips), w, MUSIC_DIM)
    mask = torch.zeros(len(pools_clips), w, dtype=torch.bool)
    any_music = False
    for b, (pool, ci, start) in enumerate(pools_clips):
        rec = pool.corpus.clips[ci]
        if rec.music_start < 0 or pool.corpus.music is None:
            continue
        table, spans = pool.corpus.music_features()
        if rec.music_start not in spans:  # a track skipped as silent or too short
            continue
        row, rows = spans[rec.music_start]
        x, m = music_window(table[row: row + rows], int(round(rec.music_offset * fps)) + start, w)
        if lengths is not None:
            m[lengths[b]:] = False
            x[lengths[b]:] = 0.0
        feats[b], mask[b] = torch.from_numpy(x), torch.from_numpy(m)
        any_music = any_music or bool(m.any())
    return (feats, mask) if any_music else (None, None)


def _conditions(pools_clips: list[tuple[Pool, int, int]], w: int, fps: float, rng, music_sr: int,
                lengths: list[int] | None = None, music_features: bool = False) -> Conditions:
    """Sentences and music windows of the picked clips. ``lengths``: real frames per sample (clip mode);
    music beyond a sample's own frames is masked out. ``music_features``: also the AIST++ features of
    the music, frame-aligned with the motion (:func:`_music_feature_windows`)."""
    texts, any_text, waves = [], False, []
    for b, (pool, ci, start) in enumerate(pools_clips):
        rec = pool.corpus.clips[ci]
        if rec.texts:
            texts.append(rec.texts[int(rng.integers(len(rec.texts)))])
            any_text = True
        else:
            texts.append(None)
        if rec.music_start >= 0 and pool.corpus.music is not None:
            sr = pool.corpus.music_sr
            a = int(round((rec.music_offset + start / fps) * sr))
            n = int(round(w / fps * sr))
            real = n if lengths is None else int(round(lengths[b] / fps * sr))
            a0, a1 = max(0, a), min(rec.music_length, a + real)
            seg = np.zeros(n, dtype=np.float32)
            if a1 > a0:
                seg[a0 - a: a1 - a] = pool.corpus.music[rec.music_start + a0: rec.music_start + a1]
            waves.append((seg, max(0, a0 - a), max(0, a1 - a)))
        else:
            waves.append(None)
    music = mask = None
    sr = 0
    if any(x is not None for x in waves):
        n = max(len(x[0]) for x in waves if x is not None)
        music = torch.zeros(len(waves), n)
        mask = torch.zeros(len(waves), n, dtype=torch.bool)
        for b, x in enumerate(waves):
            if x is not None:
                seg, lo, hi = x
                music[b, : len(seg)] = torch.from_numpy(seg)
                mask[b, lo:hi] = True  # real audio where the track covers the window
        sr = music_sr
    mf, mfm = _music_feature_windows(pools_clips, w, fps, lengths) if music_features else (None, None)
    return Conditions(text=texts if any_text else None, music=music, music_mask=mask, sample_rate=sr,
                      music_features=mf, music_features_mask=mfm)


class WindowBatches(Dataset):
    """Batch ``i`` of a stream: random windows drawn from ``(seed, stream, i, rank)``."""

    def __init__(self, pools: list[Pool], cfg: DataConfig, normalizer: Normalizer, skeleton_id: str,
                 stream: str, rank: int, length: int):
        self.pools = [p for p in pools if len(p.clips)]
        if not self.pools:
            raise DataError(f"no {stream} clips to draw from (rank {rank})")
        self.cfg, self.norm, self.skeleton_id = cfg, normalizer, skeleton_id
        self.stream, self.rank, self.length = _STREAMS[stream], rank, length
        self.weights = np.array([p.weight for p in self.pools], dtype=np.float64)
        self.max_len = max(int(p.lengths.max()) for p in self.pools)
        if self.max_len < cfg.min_frames:
            raise DataError(f"the longest {stream} clip has {self.max_len} frames < data.min_frames={cfg.min_frames}")

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, step: int) -> MotionBatch:
        cfg = self.cfg
        rng = np.random.default_rng([cfg.seed, self.stream, int(step), self.rank])
        # window length: from a clip picked by frames, so w follows the data's lengths
        frames = np.array([p.lengths.sum() for p in self.pools], dtype=np.float64) * self.weights
        p0 = self.pools[rng.choice(len(self.pools), p=frames / frames.sum())]
        eligible = p0.lengths[p0.lengths >= cfg.min_frames]
        L0 = int(rng.choice(eligible, p=eligible / eligible.sum()))
        w = int(rng.integers(cfg.min_frames, min(cfg.max_frames, L0) + 1))
        # sources by weight (among those with a clip of >= w frames), clips by their number of windows
        counts = [np.clip(p.lengths - w + 1, 0, None).astype(np.float64) for p in self.pools]
        src_w = np.array([wt if c.sum() > 0 else 0.0 for wt, c in zip(self.weights, counts)])
        picks = []
        srcs = rng.choice(len(self.pools), size=cfg.batch_size, p=src_w / src_w.sum())
        for s in srcs:
            c = counts[s]
            k = int(rng.choice(len(c), p=c / c.sum()))
            start = int(rng.integers(0, self.pools[s].lengths[k] - w + 1))
            picks.append((self.pools[s], int(self.pools[s].clips[k]), start))
        x = np.stack([p.corpus.features[p.corpus.clips[ci].start + st: p.corpus.clips[ci].start + st + w]
                      for p, ci, st in picks])
        feats = self.norm.normalize(torch.from_numpy(x))
        cond = _conditions(picks, w, cfg.fps, rng, cfg.music_sr, music_features=cfg.music_features)
        return MotionBatch(
            features=feats, mask=torch.ones(len(picks), w, dtype=torch.bool), skeleton=self.skeleton_id, fps=cfg.fps,
            conditions=cond, source=[p.name for p, _, _ in picks],
            clip_id=[p.corpus.clips[ci].id for p, ci, _ in picks],
            start=torch.tensor([st for _, _, st in picks], dtype=torch.long))


class ClipBatches(Dataset):
    """Whole clips (cropped to ``max_frames`` from frame 0), bucketed by length and padded."""

    def __init__(self, pools: list[Pool], cfg: DataConfig, normalizer: Normalizer, skeleton_id: str):
        self.cfg, self.norm, self.skeleton_id = cfg, normalizer, skeleton_id
        entries = [(min(int(L), cfg.max_frames), p, int(ci)) for p in pools for ci, L in zip(p.clips, p.lengths)]
        entries.sort(key=lambda e: (e[0], e[1].name, e[2]))
        B = cfg.batch_size
        self.batches = [entries[i: i + B] for i in range(0, len(entries), B)]

    def __len__(self) -> int:
        return len(self.batches)

    def __getitem__(self, i: int) -> MotionBatch:
        batch = self.batches[i]
        n = max(e[0] for e in batch)
        D = batch[0][1].corpus.features.shape[1]
        x = torch.zeros(len(batch), n, D)
        mask = torch.zeros(len(batch), n, dtype=torch.bool)
        for b, (real, p, ci) in enumerate(batch):
            rec = p.corpus.clips[ci]
            x[b, :real] = self.norm.normalize(torch.from_numpy(np.array(p.corpus.features[rec.start: rec.start + real])))
            mask[b, :real] = True
        rng = np.random.default_rng([self.cfg.seed, 2, i])
        cond = _conditions([(p, ci, 0) for _, p, ci in batch], n, self.cfg.fps, rng, self.cfg.music_sr,
                           lengths=[real for real, _, _ in batch], music_features=self.cfg.music_features)
        return MotionBatch(features=x, mask=mask, skeleton=self.skeleton_id, fps=self.cfg.fps, conditions=cond,
                           source=[p.name for _, p, _ in batch], clip_id=[p.corpus.clips[ci].id for _, p, ci in batch],
                           start=torch.zeros(len(batch), dtype=torch.long))


class StepSampler(Sampler[int]):
    """Yields batch indices ``start, start + 1, ...``; ``start`` may be a callable (the trainer's step),
    read each time iteration begins, so resuming and later epochs continue the stream."""

    def __init__(self, length: int, start=0):
        self.length, self.start = length, start

    def __len__(self) -> int:
        return self.length

    def __iter__(self):
        s = int(self.start() if callable(self.start) else self.start)
        return iter(range(s, s + self.length))


class EpochShuffle(Sampler[int]):
    """A permutation of ``range(n)`` drawn from (seed, epoch), the epoch read when iteration begins."""

    def __init__(self, n: int, seed: int, epoch_fn):
        self.n, self.seed, self.epoch_fn = n, seed, epoch_fn

    def __len__(self) -> int:
        return self.n

    def __iter__(self):
        return iter(np.random.default_rng([self.seed, 3, int(self.epoch_fn())]).permutation(self.n).tolist())


def _identity(batch):
    return batch


class MotionDataModule(L.LightningDataModule):
    """Batches from the configured sources, for pretraining, adapter warm-up and fine-tuning."""

    def __init__(self, cfg: DataConfig):
        super().__init__()
        self.cfg = cfg
        self.save_hyperparameters({"data": _plain(cfg)})
        self.corpora: dict[str, PreparedCorpus] = {}
        self.pools: dict[str, list[Pool]] = {}
        self.normalizer: Normalizer | None = None
        self._normalizer_state: dict | None = None
        self.skeleton = None
        self.skeleton_id = ""
        self.start_step = 0

    def __getstate__(self):
        # spawned workers and DDP children reopen the memory-mapped caches instead of copying them
        state = self.__dict__.copy()
        state["corpora"], state["pools"] = {}, {}
        if self.normalizer is not None:
            state["_normalizer_state"] = self.normalizer.state_dict()
        return state

    # ------------------------------------------------------------------ preparing
    def _options(self) -> PrepareOptions:
        c = self.cfg
        return PrepareOptions(fps=c.fps, skeleton=c.skeleton, min_frames=c.min_frames, music_sr=c.music_sr,
                              strict=c.strict, workers=c.prepare_workers, cache_dir=c.cache_dir)

    def prepare_data(self) -> None:
        for name, scfg in self.cfg.sources.items():
            prepare(name, scfg, self._options())

    def _rank(self) -> tuple[int, int]:
        if self.trainer is not None:
            return int(self.trainer.global_rank), int(self.trainer.world_size)
        if torch.distributed.is_available() and torch.distributed.is_initialized():
            return torch.distributed.get_rank(), torch.distributed.get_world_size()
        return 0, 1

    def open(self) -> None:
        """Open (preparing under a lock if needed) every corpus and fit the normaliser; idempotent.

        Stages call this before building their module, which needs the feature width,
        skeleton and statistics; :meth:`setup` then shards the clips for the current rank.
        """
        if self.corpora:
            return
        for name, scfg in self.cfg.sources.items():
            opts = self._options()
            opts.progress = self._rank()[0] == 0
            self.corpora[name] = prepare(name, scfg, opts)  # opens the cache; prepares under a lock if missing
        ids = {c.skeleton_id for c in self.corpora.values()}
        if len(ids) > 1:
            raise DataError(f"sources are on different skeletons {sorted(ids)}; mixing needs data.skeleton=canonical")
        first = next(iter(self.corpora.values()))
        self.skeleton, self.skeleton_id = first.skeleton, first.skeleton_id
        if self._normalizer_state is not None:
            self.normalizer = Normalizer.from_state_dict(self._normalizer_state)
        else:
            self.normalizer = self._fit_normalizer()

    def _selection(self) -> dict[str, dict[str, np.ndarray]]:
        """Per source, the clip indices of each split before sharding: whole clips, test held out of
        training (unless ``holdout_test=False``), excluded keys out of training."""
        excluded = resolve_exclusions(list(self.cfg.exclude), self.cfg.kit_annotations, list(self.corpora))
        out = {}
        for name, corpus in self.corpora.items():
            scfg = self.cfg.sources[name]
            rules = load_split_file(scfg.split) if getattr(scfg, "split", None) else None
            splits = np.array([assign_split(c.id, c.split, rules) for c in corpus.clips])
            if not (splits == "val").any():
                # no validation split: hold out whole training clips by a hash of their id
                for i, c in enumerate(corpus.clips):
                    if splits[i] == "train" and hash_fraction(f"{name}:{c.id}") < self.cfg.val_fraction:
                        splits[i] = "val"
            keys = [{f"{name}:{c.id}", *c.keys} for c in corpus.clips]
            allowed = np.array([not (k & excluded) for k in keys], dtype=bool)
            train = (splits == "train") | ((splits == "test") & (not self.cfg.holdout_test))
            n_ex = int((~allowed & train).sum())
            if n_ex:
                log.info("%s: %d training clips excluded by data.exclude", name, n_ex)
            if excluded:
                warning = source_class(name)(scfg).exclusion_warning(
                    [c.id for c in corpus.clips], excluded & set().union(*keys), list(self.cfg.exclude))
                if warning:
                    log.warning("%s", warning)
            out[name] = {"train": np.flatnonzero(train & allowed), "val": np.flatnonzero(splits == "val"),
                         "test": np.flatnonzero(splits == "test")}
        return out

    def setup(self, stage: str | None = None) -> None:
        """Open the corpora, then assign splits, apply exclusions and shard for this rank (every call).

        Sharding is done here, per rank; the trainer must not add a distributed sampler
        (``use_distributed_sampler=False``, as :func:`mofusion.run.trainer.build_trainer` sets).
        """
        self.open()
        rank, world = self._rank()
        split_pools: dict[str, list[Pool]] = {"train": [], "val": [], "test": []}
        for name, sel in self._selection().items():
            corpus = self.corpora[name]
            lengths = corpus.lengths
            for split, idx in sel.items():
                if split != "test":
                    perm = np.random.default_rng([self.cfg.seed, 7]).permutation(len(idx))
                    idx = np.sort(idx[perm][rank::world])  # disjoint shard per rank
                split_pools[split].append(Pool(corpus, idx, lengths[idx], float(self.cfg.sources[name].weight)))
        self.pools = split_pools

    def _fit_normalizer(self) -> Normalizer:
        """Z-normalisation over exactly the training clips of every source (all ranks, not one shard)."""
        D = next(iter(self.corpora.values())).features.shape[1]
        norm = Normalizer(D)
        for name, sel in self._selection().items():
            corpus = self.corpora[name]
            for i in sel["train"]:
                norm.update(torch.from_numpy(np.array(corpus.clip_features(int(i)))))
        if norm.count == 0:
            raise DataError("no training frames to fit the normaliser")
        return norm

    def train_frames(self, max_frames: int = 200_000) -> torch.Tensor:
        """Normalised features (F, D) of the training clips of every source, in clip order, at most
        ``max_frames`` (clips evenly spaced over the list when there are more): statistics that must see
        the same frames as the normaliser (the skeleton adapter's canonical side)."""
        self.open()
        clips = [(self.corpora[name], int(i)) for name, sel in self._selection().items() for i in sel["train"]]
        if not clips:
            raise DataError("no training clips")
        total = sum(int(c.lengths[i]) for c, i in clips)
        stride = max(1, -(-total // max_frames))
        feats = [torch.from_numpy(np.array(c.clip_features(i))) for c, i in clips[::stride]]
        return self.normalizer.normalize(torch.cat(feats)[:max_frames])

    # ------------------------------------------------------------------ loaders
    def _loader(self, ds: Dataset, sampler: Sampler | None = None) -> DataLoader:
        nw = int(self.cfg.num_workers)
        return DataLoader(ds, batch_size=None, sampler=sampler, shuffle=False, num_workers=nw,
                          collate_fn=_identity, pin_memory=torch.cuda.is_available(),
                          persistent_workers=nw > 0)

    def train_dataset(self) -> Dataset:
        rank, _ = self._rank()
        if self.cfg.mode == "clip":
            return ClipBatches(self.pools["train"], self.cfg, self.normalizer, self.skeleton_id)
        return WindowBatches(self.pools["train"], self.cfg, self.normalizer, self.skeleton_id, "train", rank,
                             length=1 << 40)

    def _global_step(self) -> int:
        if self.trainer is not None:
            # batches consumed so far (restored on resume); with gradient accumulation this is not the optimizer step
            return max(self.start_step, int(self.trainer.fit_loop.epoch_loop.batch_progress.total.completed))
        return self.start_step

    def _epoch(self) -> int:
        return int(self.trainer.current_epoch) if self.trainer is not None else 0

    def train_dataloader(self) -> DataLoader:
        ds = self.train_dataset()
        if isinstance(ds, WindowBatches):
            # batch index = batches consumed, read when each epoch starts: resumed and later epochs continue the stream
            return self._loader(ds, StepSampler(self.cfg.steps_per_epoch, self._global_step))
        return self._loader(ds, EpochShuffle(len(ds), self.cfg.seed, self._epoch))

    def val_dataloader(self) -> DataLoader:
        rank, _ = self._rank()
        if self.cfg.mode == "clip":
            return self._loader(ClipBatches(self.pools["val"], self.cfg, self.normalizer, self.skeleton_id))
        ds = WindowBatches(self.pools["val"], self.cfg, self.normalizer, self.skeleton_id, "val", rank,
                           length=self.cfg.val_batches)
        return self._loader(ds, StepSampler(self.cfg.val_batches, 0))

    def test_dataloader(self) -> DataLoader:
        return self._loader(ClipBatches(self.pools["test"], self.cfg, self.normalizer, self.skeleton_id))

    # ------------------------------------------------------------------ checkpoint state
    def state_dict(self) -> dict:
        return {"normalizer": None if self.normalizer is None else self.normalizer.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        if state.get("normalizer") is not None:
            self._normalizer_state = state["normalizer"]
            self.normalizer = Normalizer.from_state_dict(state["normalizer"])

    def describe(self) -> str:
        lines = []
        for split, pools in self.pools.items():
            parts = [f"{p.name}: {len(p.clips)} clips / {int(p.lengths.sum())} frames" for p in pools]
            lines.append(f"{split}: " + "; ".join(parts))
        return "\n".join(lines)


def _plain(obj):
    return asdict(obj) if is_dataclass(obj) else obj
