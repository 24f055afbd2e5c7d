"""The prepared-corpus cache: a source read, resampled, retargeted and encoded once.

Layout of one prepared corpus, ``<cache dir>/<source>-<key>/``:

* ``features.npy``: (F, D) float32, every clip's frames back to back (metres; not normalised);
* ``music.npy``: (S,) float32 audio of the clips that have music, back to back (optional);
* ``audio/<id>.wav``: the built-in corpus's synthesised beat tracks;
* ``index.json``: the clips (id, start, length, texts, labels, keys, split, music span), the
  skeleton, fps, codec version, the configuration and the summary.

The key hashes the source's file list (path, size, mtime), its options, the
target fps and skeleton, the codec version and :data:`PREPARE_VERSION`. A
changed input gives a new key, so a stale cache is never read. The corpus is
built in a temporary folder and renamed into place, so an interrupted prepare
leaves nothing that a later run trusts. A lock file serialises concurrent
prepares of the same key (under DDP, rank 0 prepares while the others wait).

The default cache location is ``$MOFUSION_CACHE`` or ``~/.cache/mofusion/prepared``.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import logging
import os
import shutil
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from mofusion.data.source import Clip, DataError, Item, MotionSource, source_class
from mofusion.formats.audio import read_audio, write_wav
from mofusion.formats.music import check_bpm
from mofusion.motion.features import CODEC_VERSION, FeatureSpec, encode, resample
from mofusion.skeleton.canonical import canonical_skeleton
from mofusion.skeleton.skeleton import Skeleton
from mofusion.formats.audio import resample_audio
from mofusion.skeleton.retarget import RetargetPlan, retarget

log = logging.getLogger("mofusion.data")

#: bump when what prepare writes changes
PREPARE_VERSION = 2  # 2: clips keep their music's known tempo (music_bpm)
#: clips loaded to fit a retargeting plan per native skeleton
FIT_CLIPS = 12


def default_cache_dir() -> Path:
    env = os.environ.get("MOFUSION_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "mofusion" / "prepared"


@dataclass
class PrepareOptions:
    """What a prepared corpus depends on besides the source.

    Attributes:
        fps: target frame rate.
        skeleton: "canonical" (retargeted) or "native".
        min_frames: clips shorter than this (after resampling) are skipped.
        music_sr: sample rate of stored audio (Hz).
        strict: turn skipped clips into an error.
        workers: processes for the main pass (0 or 1: in-process).
        cache_dir: None for :func:`default_cache_dir`.
        progress: show a progress bar.
    """

    fps: float = 12.5
    skeleton: str = "canonical"
    min_frames: int = 8
    music_sr: int = 22050
    strict: bool = False
    workers: int = 2
    cache_dir: str | None = None
    progress: bool = True


@dataclass
class ClipRecord:
    """One clip of a prepared corpus (``features[start:start + length]``)."""

    id: str
    start: int
    length: int
    texts: list[str] = field(default_factory=list)
    labels: dict = field(default_factory=dict)
    keys: list[str] = field(default_factory=list)
    split: str | None = None
    music_start: int = -1  # sample index into music.npy, -1 when none
    music_length: int = 0
    music_offset: float = 0.0  # seconds into the clip's audio where frame 0 sits
    music_bpm: float = 0.0  # the music's known tempo (bpm), 0 when unknown


class PreparedCorpus:
    """A prepared corpus opened read-only (features memory-mapped)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        try:
            self.index = json.loads((self.path / "index.json").read_text())
        except (OSError, ValueError) as e:
            raise DataError(f"{self.path}: not a prepared corpus ({e})") from e
        self.name: str = self.index["source"]
        self.fps: float = float(self.index["fps"])
        self.skeleton = Skeleton.from_dict(self.index["skeleton"])
        self.skeleton_id: str = self.index["skeleton_id"]
        self.spec = FeatureSpec(self.skeleton.num_joints)
        self.clips = [ClipRecord(**c) for c in self.index["clips"]]
        self.features = np.load(self.path / "features.npy", mmap_mode="r")
        mp = self.path / "music.npy"
        self.music = np.load(mp, mmap_mode="r") if mp.exists() else None
        self.music_sr: int = int(self.index.get("music_sr", 0))
        self.summary: dict = self.index["summary"]
        #: True when :func:`prepare` opened an existing cache rather than building it
        self.reused = True

    @property
    def key(self) -> str:
        """The cache key (the folder name's suffix)."""
        return self.path.name.rsplit("-", 1)[-1]

    def describe(self) -> str:
        """One line: reused or built, the key, the size."""
        how = "cache reused" if self.reused else "cache built"
        return (f"{self.name}: {how} (key {self.key}): {len(self)} clips, {self.features.shape[0]} frames at "
                f"{self.fps:g} fps in {self.path}")

    def __len__(self) -> int:
        return len(self.clips)

    def __reduce__(self):
        # loader workers and DDP children reopen the memory map instead of receiving a copy
        return (PreparedCorpus, (str(self.path),))

    def clip_features(self, i: int) -> np.ndarray:
        c = self.clips[i]
        return self.features[c.start: c.start + c.length]

    def music_features(self) -> tuple[np.ndarray, dict[int, tuple[int, int]]]:
        """AIST++'s 35-d music features (:mod:`mofusion.formats.music`) at the corpus's frame rate for every
        stored track, back to back, and ``music_start -> (first row, rows)`` per track. Computed from
        ``music.npy`` on first use, then kept in the corpus folder (written atomically), so only music runs
        pay for them. A silent or too-short track is skipped (logged and counted in ``music_skipped``)."""
        if getattr(self, "_music_features", None) is not None:
            return self._music_features
        from mofusion.formats.audio import AudioError
        from mofusion.formats.music import MUSIC_DIM, MUSIC_FEATURES_VERSION, MusicFeatureOptions, music_features
        from mofusion.utils.io import atomic_np_savez

        if self.music is None:
            raise DataError(f"{self.name}: this corpus has no music")
        path = self.path / f"music_features-v{MUSIC_FEATURES_VERSION}.npz"
        if path.exists():
            z = np.load(path)
            feats, table = z["features"], z["table"]
        else:
            spans = sorted({(c.music_start, c.music_length) for c in self.clips if c.music_start >= 0})
            parts, rows, table, skipped = [], 0, [], 0
            for start, length in spans:
                owner = next(c for c in self.clips if c.music_start == start)  # clips sharing a song share its tempo
                try:
                    f = music_features(np.asarray(self.music[start: start + length]), self.music_sr,
                                       MusicFeatureOptions(fps=self.fps), name=f"{self.name}:{owner.id} (its music)",
                                       bpm=owner.music_bpm or None)
                except AudioError as e:
                    log.warning("%s: music skipped", e)
                    skipped += 1
                    continue
                parts.append(f)
                table.append((start, rows, f.shape[0]))
                rows += f.shape[0]
            feats = np.concatenate(parts) if parts else np.zeros((0, MUSIC_DIM), np.float32)
            table = np.asarray(table, dtype=np.int64).reshape(-1, 3)
            atomic_np_savez(path, features=feats, table=table)
            if skipped:
                log.warning("%s: %d music tracks skipped", self.name, skipped)
        self._music_features = (feats, {int(a): (int(b), int(c)) for a, b, c in table})
        return self._music_features

    @property
    def lengths(self) -> np.ndarray:
        return np.array([c.length for c in self.clips], dtype=np.int64)

    def __repr__(self) -> str:
        return f"PreparedCorpus({self.name!r}, clips={len(self)}, frames={self.features.shape[0]}, fps={self.fps})"


# ----------------------------------------------------------------------------- keys and locks
def _file_entries(items: list[Item]) -> list[tuple[str, int, int]]:
    out = []
    for it in items:
        for f in it.files:
            try:
                st = os.stat(f)
                out.append((f, st.st_size, st.st_mtime_ns))
            except OSError:
                out.append((f, -1, -1))
    return out


def _config_files(cfg: dict) -> list[tuple[str, int, int]]:
    """Files that options name (labels CSV, alias YAML, ...): their contents change the corpus too."""
    out = []
    for v in cfg.values():
        if isinstance(v, str) and v and os.path.isfile(v):
            st = os.stat(v)
            out.append((v, st.st_size, st.st_mtime_ns))
    return out


def cache_key(name: str, source: MotionSource, items: list[Item], opts: PrepareOptions) -> str:
    cfg = {k: v for k, v in asdict(source.cfg).items() if k not in ("weight",)}
    payload = {
        "source": name, "config": cfg, "fps": float(opts.fps), "skeleton": opts.skeleton,
        "min_frames": opts.min_frames, "music_sr": opts.music_sr, "codec": CODEC_VERSION,
        "prepare": PREPARE_VERSION, "extra": source.fingerprint(), "files": _file_entries(items),
        "config_files": _config_files(cfg),
        "items": [it.id for it in items],
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:16]


#: seconds between "still waiting" messages while another live prepare holds the lock
LOCK_REPORT_EVERY = 30.0


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def lock_holder(path: Path) -> int | None:
    """The PID of the live process holding the lock file ``path``, or None when it is free.

    POSIX record locks (``fcntl.lockf``) belong to one process: forked workers do not inherit them,
    and the kernel drops them when their holder dies, however it dies (SIGKILL included), so a
    lock whose holder is gone never blocks. (``flock`` locks were shared with the forked prepare
    workers, which outlived a killed parent and held the lock forever.)
    """
    if not path.exists():
        return None
    with open(path, "a+") as f:
        try:
            fcntl.lockf(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.seek(0)
            try:
                return int(f.read().split()[0])
            except (ValueError, IndexError):
                return -1  # held, by a process that has not written its PID yet
        fcntl.lockf(f, fcntl.LOCK_UN)
    return None


@contextmanager
def _lock(path: Path):
    """Hold ``path`` exclusively; while another live process holds it, say which, every
    :data:`LOCK_REPORT_EVERY` seconds."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as f:
        t0 = time.monotonic()
        next_report = 0.0
        while True:
            try:
                fcntl.lockf(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError:
                waited = time.monotonic() - t0
                if waited >= next_report:
                    f.seek(0)
                    holder = (f.read().split() or ["?"])[0]
                    log.warning("waiting for the prepare lock %s, held by live process %s (waited %.0f s); "
                                "it is released when that process ends", path, holder, waited)
                    next_report = waited + LOCK_REPORT_EVERY
                time.sleep(0.2)
        try:
            f.seek(0)
            f.truncate()
            f.write(f"{os.getpid()}\n")
            f.flush()
            yield
        finally:
            f.seek(0)
            f.truncate()
            f.flush()
            fcntl.lockf(f, fcntl.LOCK_UN)


def _clean_stale(root: Path, name: str, key: str) -> list[str]:
    """Remove temporary build folders of this corpus left by prepares that died (their PID is in the
    folder name); return what was removed."""
    removed = []
    for tmp in root.glob(f".tmp-{name}-{key}-*"):
        if _builder_gone(tmp):
            shutil.rmtree(tmp, ignore_errors=True)
            removed.append(tmp.name)
    return removed


def _builder_gone(tmp: Path) -> bool:
    """Whether the prepare that owns build folder ``tmp`` (its PID ends the name) is gone; a folder of
    this process, or one whose name carries no PID, is never judged gone."""
    pid = tmp.name.rsplit("-", 1)[-1]
    return pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid))


def _die_with_parent() -> None:
    """Linux: the kernel sends this process SIGKILL when its parent dies, so pool workers never outlive
    a killed prepare (PR_SET_PDEATHSIG)."""
    try:
        import ctypes
        import signal

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass  # not Linux: the POSIX lock above still never blocks on a dead holder


# ----------------------------------------------------------------------------- workers
_W: dict = {}


def _init_worker(source: MotionSource, plans: dict, opts: PrepareOptions, pool: bool = False):
    if pool:  # one thread per worker process; never change the main process's threads
        torch.set_num_threads(1)
        _die_with_parent()
    _W.update(source=source, plans=dict(plans), opts=opts)


def _plan_for(motion, plans: dict, source: MotionSource, fit_on: list | None = None):
    """The retargeting plan of this motion's rig (None when it is the canonical skeleton)."""

    sig = motion.skeleton.signature()
    if sig == canonical_skeleton().signature():
        return None
    if sig not in plans:
        if fit_on is None:
            raise _NeedsPlan(sig)
        plans[sig] = RetargetPlan.fit(motion.skeleton, fit_on, aliases=source.aliases(), unit=source.cfg.unit)
    return plans[sig]


class _NeedsPlan(Exception):
    """A clip on a rig without a fitted plan: deferred until plans are fitted from that rig's clips,
    so the result does not depend on how items were spread over workers."""

    def __init__(self, signature: str):
        self.signature = signature


def _process(item: Item):
    """Load, resample, retarget and encode one item: ("ok", payload) or ("skip", id, reason)."""

    source, plans, opts = _W["source"], _W["plans"], _W["opts"]
    try:
        clip: Clip = source.load(item)
        motion = clip.motion
        rig = motion.skeleton.signature()
        if opts.skeleton == "canonical":
            plan = _plan_for(motion, plans, source)
            motion = resample(motion, opts.fps)
            if plan is not None:
                motion = retarget(motion, plan)
        elif opts.skeleton == "native":
            motion = resample(motion, opts.fps)
        else:
            raise DataError(f"skeleton must be 'canonical' or 'native', got {opts.skeleton!r}")
        if motion.num_frames < opts.min_frames:
            raise DataError(f"too short: {motion.num_frames} frames at {opts.fps:g} fps (< {opts.min_frames})")
        x = encode(motion).numpy().astype(np.float32)
        if not np.isfinite(x).all():
            raise DataError("non-finite features (NaN or inf in the motion)")
        wave = None
        if clip.music_waveform is not None:
            wave = np.asarray(clip.music_waveform, dtype=np.float32)
            if clip.music_sr != opts.music_sr:

                wave = resample_audio(wave, clip.music_sr, opts.music_sr)
        skel = motion.skeleton
        return ("ok", dict(id=clip.id, x=x, texts=list(clip.texts), labels=dict(clip.labels), keys=list(clip.keys),
                           split=clip.split, music=clip.music, wave=wave, music_offset=clip.music_offset,
                           music_bpm=float(check_bpm(clip.music_bpm, clip.id) or 0.0),
                           skeleton=skel.to_dict(), signature=skel.signature(), rig=rig))
    except _NeedsPlan as e:
        return ("defer", item.id, e.signature)
    except DataError as e:
        return ("skip", item.id, str(e), _reason(type(e).__name__, str(e), item))
    except Exception as e:  # a bad file must not stop the corpus: count it and say why
        return ("skip", item.id, f"{type(e).__name__}: {e}", _reason(type(e).__name__, str(e), item))


def fit_plans(source: MotionSource, items: list[Item], opts: PrepareOptions) -> dict:
    """Fit one retargeting plan per native rig on clips spread over the source."""
    if opts.skeleton != "canonical" or not items:
        return {}
    step = max(1, len(items) // FIT_CLIPS)
    by_sig: dict[str, list] = {}
    for it in items[::step][:FIT_CLIPS]:
        try:
            m = source.load(it).motion
        except Exception:  # reported by the main pass
            continue
        by_sig.setdefault(m.skeleton.signature(), []).append(m)
    plans: dict = {}
    _fit_groups(source, by_sig, plans)
    return plans


def _fit_groups(source, by_sig: dict, plans: dict) -> None:
    for sig, motions in by_sig.items():
        try:
            _plan_for(motions[0], plans, source, fit_on=motions)
        except Exception as e:
            log.warning("%s: cannot fit a retargeting plan for rig %s: %s", source.name, sig, e)


# ----------------------------------------------------------------------------- prepare
def prepare(name: str, source_cfg, opts: PrepareOptions | None = None, force: bool = False) -> PreparedCorpus:
    """Prepare source ``name`` (options ``source_cfg``) into the cache, or open it if it is current.

    Raises :class:`DataError` for a missing or empty data folder, and, with
    ``opts.strict``, for the first clip that cannot be read.
    """
    opts = opts or PrepareOptions()
    source = source_class(name)(source_cfg)
    items = source.items()
    key = cache_key(name, source, items, opts)
    root = Path(opts.cache_dir) if opts.cache_dir else default_cache_dir()
    final = root / f"{name}-{key}"
    if not force and (final / "index.json").exists():
        return _checked(PreparedCorpus(final), opts)
    with _lock(root / f".{name}-{key}.lock"):
        if (final / "index.json").exists() and not force:
            return _checked(PreparedCorpus(final), opts)
        stale = [p.name for p in root.glob(f"{name}-*") if p.is_dir() and p != final]
        if stale:
            log.info("%s: inputs changed; not using older caches %s", name, stale)
        cleaned = _clean_stale(root, name, key)
        if cleaned:
            log.warning("%s: removed %d unfinished build folder(s) of prepares that died: %s", name, len(cleaned),
                        ", ".join(cleaned))
        corpus = _build(name, source, items, opts, key, root, final)
    return corpus


def _checked(corpus: PreparedCorpus, opts: PrepareOptions) -> PreparedCorpus:
    """A current cache that skipped clips does not satisfy ``strict``."""
    s = corpus.summary
    if opts.strict and s["skipped"]:
        cid, why = s["skipped_clips"][0]
        raise DataError(f"{corpus.name}: the prepared cache {corpus.path} skipped {s['skipped']} clips "
                        f"(first: {cid!r}: {why}); strict=true needs every clip readable")
    return corpus


def _reason(kind: str, message: str, item: Item) -> str:
    """A short, path-free reason for counting skips: 'BvhError: line 12: expected 6 values, got 3' ->
    'BvhError: expected 6 values, got 3'."""
    import re

    text = message
    for f in item.files:
        text = text.replace(f, "")
    text = re.sub(r"^[:\s]*(line \d+:|\d+:)?\s*", "", text)
    text = re.sub(r"\d+(\.\d+)?", "N", text)
    return f"{kind}: {text[:70]}"


def _run_pass(source, plans, opts, items: list[Item], bar) -> list:
    workers = int(opts.workers) if len(items) >= 16 else 0
    results = []
    if workers > 1:
        with ProcessPoolExecutor(workers, initializer=_init_worker, initargs=(source, plans, opts, True)) as ex:
            for r in ex.map(_process, items, chunksize=max(1, min(16, len(items) // (4 * workers) or 1))):
                results.append(r)
                bar.update(1)
                if opts.strict and r[0] == "skip":
                    ex.shutdown(cancel_futures=True)
                    break
    else:
        _init_worker(source, plans, opts)
        for it in items:
            r = _process(it)
            results.append(r)
            bar.update(1)
            if opts.strict and r[0] == "skip":
                break
    return results


def _build(name, source, items, opts, key, root: Path, final: Path) -> PreparedCorpus:
    from tqdm import tqdm

    t0 = time.perf_counter()
    plans = fit_plans(source, items, opts)
    by_id = {it.id: it for it in items}
    bar = tqdm(total=len(items), desc=f"prepare {name}", unit="clip", disable=not opts.progress, dynamic_ncols=True)
    try:
        results = _run_pass(source, plans, opts, items, bar)
        deferred = [r for r in results if r[0] == "defer"]
        if deferred and not (opts.strict and any(r[0] == "skip" for r in results)):
            # rigs the first sample missed: fit their plans on clips spread over each rig, then process them
            groups: dict[str, list[Item]] = {}
            for _, cid, sig in deferred:
                groups.setdefault(sig, []).append(by_id[cid])
            by_sig = {}
            for sig, its in groups.items():
                step = max(1, len(its) // FIT_CLIPS)
                by_sig[sig] = [source.load(it).motion for it in its[::step][:FIT_CLIPS]]
            _fit_groups(source, by_sig, plans)
            bar.reset(total=len(deferred))
            bar.set_description(f"prepare {name} (rigs fitted late: {len(groups)})")
            rid = lambda r: r[1]["id"] if r[0] == "ok" else r[1]  # noqa: E731
            again = {rid(r): r for r in _run_pass(source, plans, opts, [by_id[d[1]] for d in deferred], bar)}
            results = [again.get(r[1], r) if r[0] == "defer" else r for r in results]
        results = [("skip", r[1], f"no retargeting plan for rig {r[2]}", "RetargetError: no plan for the rig")
                   if r[0] == "defer" else r for r in results]
    finally:
        bar.close()
    skipped = [r for r in results if r[0] == "skip"]
    if skipped and opts.strict:
        _, cid, reason, _ = skipped[0]
        raise DataError(f"{name}: clip {cid!r} cannot be read: {reason} (strict=true; nothing was written)")
    for _, cid, reason, _ in skipped:
        log.warning("%s: skipped %s: %s", name, cid, reason)
    ok = [r[1] for r in results if r[0] == "ok"]
    if not ok:
        raise DataError(f"{name}: none of the {len(items)} clips could be read"
                        + (f"; first error: {skipped[0][2]}" if skipped else ""))
    sigs = Counter(r["signature"] for r in ok)
    if opts.skeleton == "native":
        # one topology (joint names and parents) per source; bone lengths may differ per clip (performers),
        # the features carry each clip's own positions, and the corpus skeleton is the most common rig
        topo = Counter((tuple(r["skeleton"]["joint_names"]), tuple(r["skeleton"]["parents"])) for r in ok)
        if len(topo) > 1:
            raise DataError(f"{name}: skeleton=native needs one joint hierarchy per source, found {len(topo)}; "
                            "use skeleton=canonical or split the folder")
    common = sigs.most_common(1)[0][0]
    first = next(r for r in ok if r["signature"] == common)
    skeleton = first["skeleton"]
    sig = common
    skeleton_id = "canonical" if opts.skeleton == "canonical" else f"{name}-{sig}"

    tmp = root / f".tmp-{name}-{key}-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        feats = np.concatenate([r["x"] for r in ok], 0)
        np.save(tmp / "features.npy", feats)
        clips, waves, music_pos, audio_cache = [], [], 0, {}
        start = 0
        for r in ok:
            rec = ClipRecord(r["id"], start, int(r["x"].shape[0]), r["texts"], r["labels"], r["keys"], r["split"],
                             music_offset=float(r["music_offset"]), music_bpm=float(r["music_bpm"]))
            start += rec.length
            wave = r["wave"]
            if wave is not None:  # the clip's own track (built-in beats): written as WAV, stored once
                write_wav(tmp / "audio" / f"{r['id']}.wav", wave, opts.music_sr)
                rec.music_start, rec.music_length = music_pos, int(len(wave))
                waves.append(wave)
                music_pos += len(wave)
                rec.labels = dict(rec.labels, music=f"audio/{r['id']}.wav")
            elif r["music"]:  # a file many clips may share (AIST++ songs): stored once, clips point into it
                if r["music"] not in audio_cache:
                    w = read_audio(r["music"], opts.music_sr)[0]
                    audio_cache[r["music"]] = (music_pos, int(len(w)))
                    waves.append(w)
                    music_pos += len(w)
                rec.music_start, rec.music_length = audio_cache[r["music"]]
                rec.labels = dict(rec.labels, music=str(r["music"]))
            clips.append(rec)
        if waves:
            np.save(tmp / "music.npy", np.concatenate(waves).astype(np.float32))
        reasons = Counter(r[3] for r in skipped)
        frames = int(feats.shape[0])
        summary = {
            "source": name, "items": len(items), "clips": len(ok), "skipped": len(skipped),
            "skipped_by_reason": dict(reasons), "skipped_clips": [[r[1], r[2]] for r in skipped],
            "frames": frames, "hours": frames / opts.fps / 3600.0, "fps": opts.fps, "skeleton": skeleton_id,
            "rigs": len({r["rig"] for r in ok}), "plans": [p.summary().splitlines()[0] for p in plans.values()],
            "wall_s": round(time.perf_counter() - t0, 2), "key": key,
        }
        index = {
            "source": name, "key": key, "fps": opts.fps, "codec": CODEC_VERSION, "prepare": PREPARE_VERSION,
            "skeleton": skeleton, "skeleton_id": skeleton_id, "music_sr": opts.music_sr if waves else 0,
            "config": {k: v for k, v in asdict(source.cfg).items()}, "options": asdict(opts),
            "clips": [asdict(c) for c in clips], "summary": summary,
        }
        (tmp / "index.json").write_text(json.dumps(index, default=str))
        old = None
        if final.exists():  # a forced rebuild: swap, so the old corpus is never lost before the new one is whole
            old = root / f".old-{name}-{key}-{os.getpid()}"
            os.rename(final, old)
        os.rename(tmp, final)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    built = PreparedCorpus(final)
    built.reused = False
    return built


def format_summary(s: dict) -> str:
    """A few human lines for a prepare summary."""
    lines = [f"{s['source']}: {s['clips']} clips read, {s['skipped']} skipped, {s['frames']} frames "
             f"({s['hours'] * 60:.1f} min at {s['fps']:g} fps), skeleton {s['skeleton']}, {s['wall_s']} s"]
    for reason, n in sorted(s["skipped_by_reason"].items()):
        lines.append(f"  skipped ({reason}): {n}")
    for cid, why in s["skipped_clips"][:20]:
        lines.append(f"    {cid}: {why}")
    if len(s["skipped_clips"]) > 20:
        lines.append(f"    ... and {len(s['skipped_clips']) - 20} more")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- housekeeping
@dataclass
class CacheEntry:
    """One thing in a cache folder: a prepared ``corpus``, an unfinished ``build`` of a prepare (its PID
    in the name), a ``lock`` file, or an ``orphan`` folder (no index.json)."""

    kind: str
    path: Path
    size: int
    age_days: float
    detail: str


def _size(p: Path) -> int:
    if p.is_file():
        return p.stat().st_size
    return sum(q.stat().st_size for q in p.rglob("*") if q.is_file())


def cache_entries(root: Path | None = None) -> list[CacheEntry]:
    """What a cache folder holds (default: :func:`default_cache_dir`), oldest first."""
    root = Path(root) if root else default_cache_dir()
    if not root.is_dir():
        return []
    now = time.time()
    out = []
    for p in sorted(root.iterdir()):
        age = (now - p.stat().st_mtime) / 86400.0
        if p.name.endswith(".lock") and p.is_file():
            holder = lock_holder(p)
            out.append(CacheEntry("lock", p, _size(p), age, f"held by live process {holder}" if holder else "free"))
        elif p.name.startswith(".tmp-") and p.is_dir():
            pid = p.name.rsplit("-", 1)[-1]
            out.append(CacheEntry("build", p, _size(p), age, f"process {pid} {'gone' if _builder_gone(p) else 'running'}"))
        elif p.is_dir() and (p / "index.json").exists():
            idx_age = (now - (p / "index.json").stat().st_mtime) / 86400.0
            try:
                s = json.loads((p / "index.json").read_text())["summary"]
                detail = f"{s.get('clips', '?')} clips, {s.get('frames', '?')} frames"
            except (OSError, ValueError, KeyError):
                detail = "unreadable index.json"
            out.append(CacheEntry("corpus", p, _size(p), idx_age, detail))
        elif p.is_dir():
            out.append(CacheEntry("orphan", p, _size(p), age, "no index.json"))
    return sorted(out, key=lambda e: -e.age_days)


def clean_cache(root: Path | None = None, everything: bool = False, older_than: float | None = None,
                dry_run: bool = False) -> list[tuple[CacheEntry, str]]:
    """Remove what no live prepare needs; return (entry, why) for each removal (or would-be removal).

    Always: unfinished builds whose process is gone, orphan folders, lock files nobody holds. Prepared
    corpora only with ``everything`` or when older than ``older_than`` days. A corpus whose lock is held
    by a live process, and a build whose process runs, are never touched.
    """
    root = Path(root) if root else default_cache_dir()
    entries = cache_entries(root)
    held = {e.path.name[1:-len(".lock")] for e in entries if e.kind == "lock" and e.detail.startswith("held")}
    out = []
    for e in entries:
        if e.kind == "build" and e.detail.endswith("gone"):
            why = "unfinished build of a prepare that is gone"
        elif e.kind == "orphan":
            why = "folder without index.json"
        elif e.kind == "lock" and e.detail == "free":
            why = "lock file nobody holds"
        elif e.kind == "corpus" and e.path.name not in held and (
                everything or (older_than is not None and e.age_days > older_than)):
            why = "prepared corpus" + ("" if everything else f" older than {older_than:g} days")
        else:
            continue
        if not dry_run:
            if e.kind == "lock":
                with open(e.path, "a+") as f:  # unlink only while holding it ourselves
                    try:
                        fcntl.lockf(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    except OSError:
                        continue
                    e.path.unlink(missing_ok=True)
            elif e.path.is_dir():
                shutil.rmtree(e.path, ignore_errors=True)
        out.append((e, why))
    return out
