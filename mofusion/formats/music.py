"""Per-frame music features at the motion's frame rate: AIST++'s 35-d set, cached per song.

The definition follows the AIST++ API's extractor (Li et al. 2021, ``aist_plusplus/features``), as
Bailando (Siyao et al. 2022) and EDGE (Tseng et al. 2023, ``audio_extraction/baseline_features.py``)
reuse it: audio at ``sr = 30 * 512`` Hz, hop 512 (one analysis frame per 1/30 s), and per frame

====  =============================================================  =====
cols  feature                                                        width
====  =============================================================  =====
0     onset-strength envelope (``librosa.onset.onset_strength``)     1
1-20  MFCCs (``librosa.feature.mfcc``, 20 coefficients)               20
21-32 chroma CENS (``librosa.feature.chroma_cens``, 12 bins)          12
33    one-hot onset peaks (``librosa.onset.onset_detect`` on col 0)   1
34    one-hot beats (``librosa.beat.beat_track``, tightness 100,      1
      started at the tempo estimate)
====  =============================================================  =====

Two departures, both stated: the reference code passes ``sr=22050`` to librosa for audio loaded at
15,360 Hz (which only mislabels the mel and chroma frequencies); we pass the true rate. And the motion
need not run at 30 fps: features are analysed at 30 frames a second (or at the motion's rate when that
is higher, ``fps * 512`` Hz) and mapped to the motion's frames, the continuous columns by linear
interpolation at the frame times, each onset and beat to its nearest frame (so a beat stays within half
a frame of where the analysis found it).

Files are read by :func:`mofusion.formats.audio.read_audio` (anything libsndfile reads: WAV, Ogg, FLAC),
at any sample rate. Features are cached per song, keyed by the file's content hash and the options.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from mofusion.formats.audio import AudioError, read_audio
from mofusion.utils.io import atomic_np_save

MUSIC_DIM = 35
#: bump when the extraction changes: cached features go stale
MUSIC_FEATURES_VERSION = 1
#: the column slices of the 35-d features
ENVELOPE, MFCC, CHROMA, PEAKS, BEATS = slice(0, 1), slice(1, 21), slice(21, 33), 33, 34


@dataclass(frozen=True)
class MusicFeatureOptions:
    """``fps``: the motion's frame rate (features per second); ``hop_length`` and ``analysis_fps``: the
    analysis grid (AIST++: 512 samples at 30 frames a second); ``tightness``: librosa's beat tracker's."""

    fps: float = 30.0
    hop_length: int = 512
    analysis_fps: float = 30.0
    tightness: float = 100.0
    #: quieter than this peak amplitude is silence, an error
    silence: float = 1e-4


def _librosa():
    """librosa, with numba's cache outside site-packages (which may be read-only)."""
    os.environ.setdefault("NUMBA_CACHE_DIR", str(Path.home() / ".cache" / "mofusion" / "numba"))
    import librosa

    return librosa


def _analysis(y: np.ndarray, sr: int, hop: int, tightness: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(continuous (n, 33), onset frames, beat frames) on the analysis grid."""
    librosa = _librosa()

    env = librosa.onset.onset_strength(y=y, sr=sr, hop_length=hop)
    mfcc = librosa.feature.mfcc(y=y, sr=sr, n_mfcc=20, hop_length=hop).T
    chroma = librosa.feature.chroma_cens(y=y, sr=sr, hop_length=hop, n_chroma=12).T
    peaks = librosa.onset.onset_detect(onset_envelope=env, sr=sr, hop_length=hop)
    start_bpm = float(np.atleast_1d(librosa.feature.tempo(onset_envelope=env, sr=sr, hop_length=hop))[0])
    _, beats = librosa.beat.beat_track(onset_envelope=env, sr=sr, hop_length=hop, start_bpm=start_bpm,
                                       tightness=tightness)
    n = min(len(env), len(mfcc), len(chroma))
    cont = np.concatenate([env[:n, None], mfcc[:n], chroma[:n]], axis=1)
    return cont, np.asarray(peaks), np.asarray(beats)


def music_features(waveform: np.ndarray, sample_rate: int, opts: MusicFeatureOptions = MusicFeatureOptions(),
                   name: str = "audio") -> np.ndarray:
    """(N, 35) float32 features at ``opts.fps`` for a mono waveform; N = floor(duration * fps) + 1 (the
    frames whose time lies inside the audio). ``name`` goes into the errors (a file's path)."""
    librosa = _librosa()

    y = np.asarray(waveform, dtype=np.float32).reshape(-1)
    if y.size == 0 or not np.isfinite(y).all():
        raise AudioError(f"{name}: {'no samples' if y.size == 0 else 'non-finite samples'}")
    afps = max(float(opts.analysis_fps), float(opts.fps))
    sr = int(round(afps * opts.hop_length))
    if abs(sr - afps * opts.hop_length) > 1e-6:
        raise ValueError(f"analysis rate {afps} x hop {opts.hop_length} is not a whole number of Hz")
    duration = y.size / float(sample_rate)
    if duration < 4.0 / afps:
        raise AudioError(f"{name}: {duration * 1000:.0f} ms of audio is too short for music features (at least "
                         f"{4000 / afps:.0f} ms)")
    if float(np.abs(y).max()) < opts.silence:
        raise AudioError(f"{name}: silent (peak amplitude {float(np.abs(y).max()):.1e})")
    if sample_rate != sr:
        y = librosa.resample(y, orig_sr=sample_rate, target_sr=sr, res_type="soxr_hq")
    cont, peaks, beats = _analysis(y, sr, opts.hop_length, opts.tightness)
    n_out = int(np.floor(duration * opts.fps + 1e-9)) + 1
    t_out = np.arange(n_out) / opts.fps
    t_in = np.arange(cont.shape[0]) / afps
    out = np.zeros((n_out, MUSIC_DIM), dtype=np.float32)
    for k in range(cont.shape[1]):
        out[:, k] = np.interp(t_out, t_in, cont[:, k])
    for col, frames in ((PEAKS, peaks), (BEATS, beats)):
        idx = np.rint(frames / afps * opts.fps).astype(int)
        out[idx[(idx >= 0) & (idx < n_out)], col] = 1.0
    return out


def beat_times(features: np.ndarray, fps: float) -> np.ndarray:
    """Times (s) of the beats of (N, 35) features at ``fps``: their one-hot beat column (librosa's beats; at
    the analysis rate, 30 fps, exactly where the tracker put them)."""
    return np.flatnonzero(np.asarray(features)[:, BEATS] > 0.5) / float(fps)


def default_music_cache() -> Path:
    """``$MOFUSION_MUSIC_CACHE``, else ``~/.cache/mofusion/music``."""
    return Path(os.environ.get("MOFUSION_MUSIC_CACHE", Path.home() / ".cache" / "mofusion" / "music"))


def music_cache_key(path: str | os.PathLike, opts: MusicFeatureOptions) -> str:
    """sha256 of the file's bytes, the options and the extraction version (a renamed song hits the cache)."""
    h = hashlib.sha256(json.dumps([MUSIC_FEATURES_VERSION, asdict(opts)], sort_keys=True).encode())
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:20]


def load_music_features(path: str | os.PathLike, opts: MusicFeatureOptions = MusicFeatureOptions(),
                        cache_dir: str | os.PathLike | None = None) -> np.ndarray:
    """(N, 35) features of an audio file at ``opts.fps``, computed once and cached (atomically)."""
    path = Path(path)
    if not path.is_file():
        raise AudioError(f"{path}: no such audio file")
    cache = Path(cache_dir) if cache_dir else default_music_cache()
    entry = cache / f"{music_cache_key(path, opts)}.npy"
    if entry.exists():
        try:
            return np.load(entry)
        except (OSError, ValueError):
            pass  # a damaged entry: computed again over it
    wave, sr = read_audio(path)
    feats = music_features(wave, sr, opts, name=str(path))
    cache.mkdir(parents=True, exist_ok=True)
    atomic_np_save(entry, feats)
    return feats


def music_window(features: np.ndarray, start: int, frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Frames ``start .. start + frames`` of (N, 35) features, zero-padded where the song has ended (or
    not begun: negative ``start``), with the mask (frames,) bool of real frames."""
    out = np.zeros((frames, features.shape[1]), dtype=np.float32)
    mask = np.zeros(frames, dtype=bool)
    a, b = max(0, start), min(features.shape[0], start + frames)
    if b > a:
        out[a - start: b - start] = features[a:b]
        mask[a - start: b - start] = True
    return out, mask
