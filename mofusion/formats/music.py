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
      started at the song's known tempo, else at the estimate;
      phase checked on the low band, see below)
====  =============================================================  =====

The beat tracker starts at the song's tempo, as the reference does: AIST++'s code gives
``beat_track`` the ``start_bpm`` that each AIST++ music name encodes (``_get_tempo``: ``mBR0`` is 80 bpm;
:func:`mofusion.data.sources.aistpp.music_tempo`). Where a song's tempo is known (AIST++, the built-in
corpus's synthesised songs, ``mofusion generate --bpm``) it is passed as ``bpm``; elsewhere (any other file)
the tracker starts at ``librosa.feature.tempo``'s estimate. ``start_bpm`` is the centre of the tempo
estimate's prior, so a known tempo keeps librosa off the double or half tempo it often picks, but not off
an off-beat phase.

Three departures, all stated. The beats' phase (:func:`beat_phase`, ``MusicFeatureOptions.beat_phase``):
the tracker's beats are moved by half a period where that puts them on more kick and bass (onset strength
under 200 Hz), because librosa follows the loudest onsets and a sharp off-beat (the built-in click tracks'
clicks) can outweigh the beat; ``beat_phase="tracker"`` gives the reference's column. The reference code
passes ``sr=22050`` to librosa for audio loaded at 15,360 Hz (which only mislabels the mel and chroma
frequencies); we pass the true rate. And the motion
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
MUSIC_FEATURES_VERSION = 2  # 2: the beats' phase from the low band (MusicFeatureOptions.beat_phase)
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
    #: the beats' phase: "low_band" moves the tracker's beats by half their period where the moved beats
    #: carry more onset strength under ``low_hz`` (kick and bass) than the tracker's (:func:`beat_phase`);
    #: "tracker" keeps librosa's beats as they are (the reference's column)
    beat_phase: str = "low_band"
    low_hz: float = 200.0
    #: quieter than this peak amplitude is silence, an error
    silence: float = 1e-4


def _librosa():
    """librosa, with numba's cache outside site-packages (which may be read-only)."""
    os.environ.setdefault("NUMBA_CACHE_DIR", str(Path.home() / ".cache" / "mofusion" / "numba"))
    import librosa

    return librosa


BEAT_PHASES = ("low_band", "tracker")


def low_band_onsets(y: np.ndarray, sr: int, hop: int, low_hz: float = 200.0) -> np.ndarray:
    """(n,) onset strength of the mel bands (of 64) under ``low_hz`` Hz, on the analysis grid of ``hop``."""
    librosa = _librosa()

    mel = librosa.feature.melspectrogram(y=y, sr=sr, hop_length=hop, n_mels=64)
    low = librosa.mel_frequencies(n_mels=64, fmax=sr / 2) < low_hz
    return librosa.onset.onset_strength(S=librosa.power_to_db(mel[low]), sr=sr, hop_length=hop)


def onset_strength_at(env: np.ndarray, frames: np.ndarray) -> float:
    """Mean over ``frames`` of ``env``'s maximum within one frame of each; 0 for none inside."""
    vals = [env[max(i - 1, 0): i + 2].max() for i in np.asarray(frames, dtype=int) if 0 <= i < len(env)]
    return float(np.mean(vals)) if vals else 0.0


def beat_phase(beats: np.ndarray, low_env: np.ndarray) -> np.ndarray:
    """The tracker's beat frames, or the same moved by half their median period, whichever carries more
    low-band onset strength (``low_env``, :func:`low_band_onsets`) at its beats.

    Why: librosa's tracker follows the loudest onsets, and where a track's off-beats are sharper than its
    beats (the built-in corpus's click tracks: a kick on the beat, a click between) it runs at the right
    tempo on the wrong phase. Kick drums and bass notes mark the beat in those and in much popular music.
    With no rule to tune, it moves none of the five shared real songs (their moved beats carry 0.05-0.75 of
    the tracked beats' low-band strength; benchmarks/README.md, stop 38). Fewer than two beats: unchanged."""
    beats = np.asarray(beats)
    if beats.size < 2:
        return beats
    half = float(np.median(np.diff(beats))) / 2.0
    moved = np.rint(beats + half).astype(beats.dtype)
    moved = moved[moved < len(low_env)]
    if onset_strength_at(low_env, moved) > onset_strength_at(low_env, beats):
        return moved
    return beats


def _track(env: np.ndarray, y: np.ndarray, sr: int, hop: int, tightness: float, bpm: float | None,
           phase: str, low_hz: float, trim: bool = True) -> np.ndarray:
    """Beat frames on the analysis grid from the onset envelope ``env`` of ``y``: librosa's tracker, started at
    ``bpm`` (else at librosa's estimate), then :func:`beat_phase` where ``phase`` is "low_band". ``trim``:
    librosa's removal of the leading and trailing beats whose onsets are weak (the reference's default). Without
    it the phase is still decided on the trimmed beats, and the same shift applied, so the beats inside stay the
    trimmed ones whatever the ends hold."""
    librosa = _librosa()

    if bpm is None:
        start_bpm = float(np.atleast_1d(librosa.feature.tempo(onset_envelope=env, sr=sr, hop_length=hop))[0])
    else:
        start_bpm = float(bpm)

    def track(trimmed: bool) -> np.ndarray:
        return np.asarray(librosa.beat.beat_track(onset_envelope=env, sr=sr, hop_length=hop, start_bpm=start_bpm,
                                                  tightness=tightness, trim=trimmed)[1])

    beats = track(True)
    out = beats if trim else track(False)
    if phase == "low_band":
        moved = beat_phase(beats, low_band_onsets(y, sr, hop, low_hz))
        if trim:
            return np.asarray(moved)
        if moved.shape != beats.shape or not np.array_equal(moved, beats):  # moved: the same half period
            out = np.rint(out + float(np.median(np.diff(beats))) / 2.0).astype(out.dtype)
            out = out[out < len(env)]
    return out


def _analysis(y: np.ndarray, sr: int, hop: int, tightness: float, bpm: float | None = None,
              phase: str = "low_band", low_hz: float = 200.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(continuous (n, 33), onset frames, beat frames) on the analysis grid; ``bpm``: the song's known tempo,
    where the beat tracker starts (else at librosa's estimate); ``phase``: :attr:`MusicFeatureOptions.beat_phase`."""
    librosa = _librosa()

    env = librosa.onset.onset_strength(y=y, sr=sr, hop_length=hop)
    mfcc = librosa.feature.mfcc(y=y, sr=sr, n_mfcc=20, hop_length=hop).T
    chroma = librosa.feature.chroma_cens(y=y, sr=sr, hop_length=hop, n_chroma=12).T
    peaks = librosa.onset.onset_detect(onset_envelope=env, sr=sr, hop_length=hop)
    beats = _track(env, y, sr, hop, tightness, bpm, phase, low_hz)
    n = min(len(env), len(mfcc), len(chroma))
    cont = np.concatenate([env[:n, None], mfcc[:n], chroma[:n]], axis=1)
    return cont, np.asarray(peaks), beats


def check_bpm(bpm: float | None, name: str = "audio") -> float | None:
    """``bpm`` as a float, or None; a ValueError naming ``name`` unless it is a finite tempo in (0, 400]."""
    if bpm is None:
        return None
    b = float(bpm)
    if not (np.isfinite(b) and 0.0 < b <= 400.0):
        raise ValueError(f"{name}: tempo {bpm!r} bpm is not a tempo (give 0 < bpm <= 400)")
    return b


def _prepared(waveform: np.ndarray, sample_rate: int, opts: MusicFeatureOptions,
              name: str) -> tuple[np.ndarray, int, float, float]:
    """A mono waveform checked and resampled to the analysis rate: (y, its rate (Hz), the analysis frames
    a second, the duration (s)); an AudioError naming ``name`` for empty, non-finite, too short or silent
    audio."""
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
    return y, sr, afps, duration


def music_features(waveform: np.ndarray, sample_rate: int, opts: MusicFeatureOptions = MusicFeatureOptions(),
                   name: str = "audio", bpm: float | None = None) -> np.ndarray:
    """(N, 35) float32 features at ``opts.fps`` for a mono waveform; N = floor(duration * fps) + 1 (the
    frames whose time lies inside the audio). ``name`` goes into the errors (a file's path). ``bpm``: the
    song's known tempo (beats per minute), where the beat tracker starts, as AIST++'s code starts it; None
    for a song of unknown tempo (the tracker starts at librosa's estimate)."""
    bpm = check_bpm(bpm, name)
    y, sr, afps, duration = _prepared(waveform, sample_rate, opts, name)
    if opts.beat_phase not in BEAT_PHASES:
        raise ValueError(f"MusicFeatureOptions.beat_phase={opts.beat_phase!r}: valid phases are {list(BEAT_PHASES)}")
    cont, peaks, beats = _analysis(y, sr, opts.hop_length, opts.tightness, bpm, opts.beat_phase, opts.low_hz)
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


def untrimmed_beat_times(waveform: np.ndarray, sample_rate: int,
                         opts: MusicFeatureOptions = MusicFeatureOptions(), name: str = "audio",
                         bpm: float | None = None) -> np.ndarray:
    """Beat times (s) of a waveform: the tracker of :func:`music_features`'s beat column with librosa's end trim
    off (``beat_track(trim=False)``; the low-band phase decided on the column's beats, :func:`_track`), less any
    beat on the first or last analysis frame. The column's beats inside the audio, plus those the trim drops.

    What the trim does: librosa clears beats from each end until the smoothed onset score at a beat exceeds half
    its RMS over the beats. Over a whole song that removes beats in silent intros and outros, as the AIST++
    protocol intends. In a few seconds cut from a song it can also drop beats that carry clear onsets: on the
    shared songs' 8 s benchmark crops, one at the start of the Sugar Plum Fairy and of Vibe Ace, each on an
    onset peak. It also drops the solo trumpet's last two, which are the tracker's grid continued into the
    clip's decay, with no onset near them (benchmarks/README.md, stop 49). A diagnostic scoring beside the
    reference's, not a replacement for it. Without the trim, librosa's dynamic programme usually puts a beat
    on the last frame (and on the first where the envelope starts high): those are dropped, since neither is a
    found beat and no speed minimum (a kinematic beat) can lie on a sequence's first or last frame."""
    bpm = check_bpm(bpm, name)
    y, sr, afps, _ = _prepared(waveform, sample_rate, opts, name)
    if opts.beat_phase not in BEAT_PHASES:
        raise ValueError(f"MusicFeatureOptions.beat_phase={opts.beat_phase!r}: valid phases are {list(BEAT_PHASES)}")
    env = _librosa().onset.onset_strength(y=y, sr=sr, hop_length=opts.hop_length)
    beats = _track(env, y, sr, opts.hop_length, opts.tightness, bpm, opts.beat_phase, opts.low_hz, trim=False)
    beats = beats[(beats > 0) & (beats < len(env) - 1)]
    return beats / afps


def default_music_cache() -> Path:
    """``$MOFUSION_MUSIC_CACHE``, else ``~/.cache/mofusion/music``."""
    return Path(os.environ.get("MOFUSION_MUSIC_CACHE", Path.home() / ".cache" / "mofusion" / "music"))


def music_cache_key(path: str | os.PathLike, opts: MusicFeatureOptions, bpm: float | None = None) -> str:
    """sha256 of the file's bytes, the options, the known tempo and the extraction version (a renamed song
    hits the cache)."""
    key = [MUSIC_FEATURES_VERSION, asdict(opts)] + ([] if bpm is None else [float(bpm)])
    h = hashlib.sha256(json.dumps(key, sort_keys=True).encode())
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:20]


def load_music_features(path: str | os.PathLike, opts: MusicFeatureOptions = MusicFeatureOptions(),
                        cache_dir: str | os.PathLike | None = None, bpm: float | None = None) -> np.ndarray:
    """(N, 35) features of an audio file at ``opts.fps``, computed once and cached (atomically); ``bpm``:
    the song's known tempo (:func:`music_features`)."""
    path = Path(path)
    bpm = check_bpm(bpm, str(path))
    if not path.is_file():
        raise AudioError(f"{path}: no such audio file")
    cache = Path(cache_dir) if cache_dir else default_music_cache()
    entry = cache / f"{music_cache_key(path, opts, bpm)}.npy"
    if entry.exists():
        try:
            return np.load(entry)
        except (OSError, ValueError):
            pass  # a damaged entry: computed again over it
    wave, sr = read_audio(path)
    feats = music_features(wave, sr, opts, name=str(path), bpm=bpm)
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
