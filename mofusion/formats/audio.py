"""Audio files: read any format libsndfile knows (WAV, Ogg Vorbis, FLAC) as mono float32; write WAV.

Waveforms are 1-D float32 arrays in [-1, 1] at a stated sample rate (Hz).
"""

from __future__ import annotations

import os
import wave
from pathlib import Path

import numpy as np

from mofusion.errors import MoFusionError
from mofusion.utils.io import atomic_path


class AudioError(MoFusionError):
    """An unreadable audio file; the message names it."""

#: the audio a folder of songs is read for (any case): what libsndfile decodes
AUDIO_SUFFIXES = (".ogg", ".wav", ".flac", ".mp3")


def audio_files(root: str | os.PathLike) -> list[Path]:
    """The audio files directly in ``root`` (:data:`AUDIO_SUFFIXES`, any case), sorted by name."""
    return [p for p in sorted(Path(root).iterdir()) if p.suffix.lower() in AUDIO_SUFFIXES]


def read_audio(path: str | os.PathLike, sample_rate: int | None = None) -> tuple[np.ndarray, int]:
    """(waveform (S,) float32 mono, sample rate). Resamples (linear) when ``sample_rate`` differs."""
    import soundfile

    path = Path(path)
    try:
        data, sr = soundfile.read(str(path), dtype="float32", always_2d=True)
    except Exception as e:  # soundfile raises LibsndfileError, RuntimeError or TypeError
        raise AudioError(f"{path}: cannot read audio: {e}") from e
    mono = data.mean(axis=1)
    if sample_rate and sample_rate != sr:
        mono = resample_audio(mono, sr, sample_rate)
        sr = sample_rate
    return np.ascontiguousarray(mono, dtype=np.float32), int(sr)

def resample_audio(x: np.ndarray, sr_in: int, sr_out: int) -> np.ndarray:
    """Linear-interpolation resampling (enough for beat and onset features, not for listening)."""
    n_out = int(round(len(x) * sr_out / sr_in))
    t = np.arange(n_out) * (sr_in / sr_out)
    return np.interp(t, np.arange(len(x)), x).astype(np.float32)


def trim_silence(x: np.ndarray, sr: int, top_db: float = 60.0) -> tuple[np.ndarray, tuple[int, int]]:
    """``x`` without its leading and trailing silence: the frames (2,048 samples, hop 512) quieter than
    ``top_db`` dB below the loudest frame's RMS (``librosa.effects.trim``). Returns (trimmed, (start, end))
    in samples; silent audio is returned unchanged, since there is nothing to keep."""
    import librosa

    x = np.asarray(x, dtype=np.float32)
    if not x.size or float(np.abs(x).max()) == 0.0:
        return x, (0, int(x.size))
    y, (a, b) = librosa.effects.trim(x, top_db=float(top_db), frame_length=2048, hop_length=512)
    return np.ascontiguousarray(y), (int(a), int(b))


def write_wav(path: str | os.PathLike, waveform: np.ndarray, sample_rate: int) -> None:
    """Write 16-bit PCM mono WAV atomically (temporary file, then rename)."""
    pcm = (np.clip(waveform, -1.0, 1.0) * 32767.0).astype("<i2")
    with atomic_path(path) as tmp, wave.open(str(tmp), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(int(sample_rate))
        w.writeframes(pcm.tobytes())
