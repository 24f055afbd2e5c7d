"""A folder of real songs, each danced by the built-in corpus's procedural dancer on the song's tracked beats.

The built-in corpus's dances hear only synthesised music (a click-and-kick track or a randomised band,
:mod:`mofusion.data.procedural`), so a model fine-tuned on them has never heard a real recording. This
source gives it real recordings: every song (any file libsndfile reads, directly in ``root``) is cut into
overlapping segments (``seconds`` long, one every ``hop`` s), and each segment gets a built-in dance
(:func:`mofusion.data.procedural.animate`) whose knees bend deepest and arms reach widest on the song's
beats there (:func:`mofusion.data.procedural.beat_index`).

The beats are librosa's, as the music features give them (:func:`mofusion.formats.music.beat_times` of
:func:`~mofusion.formats.music.load_music_features` at 30 fps, the tracker starting at its own tempo
estimate), which is what a dance on a real song is scored against (``Song.tracked_beats`` in
:mod:`mofusion.evaluation.music_benchmark`) and what the model's beat features read. So the training
pairs carry the tracker's errors too: where it is off the beat, the dance is off with it.

``beats="segment"`` makes each segment its own recording, as the music benchmark crops a test song (there
from the file's own rate, here from the song resampled to 22,050 Hz): the clip carries the segment's audio,
so the model hears the features of the segment alone (their beat column tracked on it,
:meth:`mofusion.data.cache.PreparedCorpus.music_features`), and the dancer dances on the beats librosa tracks
in the segment (the column a dance on a crop is scored against) and rests, upright, from half a beat outside
the first and last of them (``params["hold"]`` of :func:`mofusion.data.procedural.animate`). The corpus's
column is the dancer's beats when it keeps the audio at that rate (``data.music_sr``'s default); at another
rate it is tracked again on resampled audio and may differ.
The default, ``"song"``, tracks the whole song and dances each segment on its beats there, the pulse carried
through the segment's ends, so the column it hears never stops inside a window. A crop's tracker differs:
it trims weak beats at the crop's ends (librosa's ``trim``), and a song's last notes can decay past its last
beat, where the model would go on pausing on the beat (benchmarks/README.md, stop 50).

Segments whose beats are too few (``min_beats``), whose tempo lies outside ``tempo_bands`` (by default the
built-in dances' 90-140 bpm, so the music benchmark's held-out tempos stay outside every training draw), or
whose audio cannot be read are skipped, and the prepared cache counts and reports them. Every clip is
training data (``split`` "train"): a folder of songs for validation or test belongs to the benchmark
(``benchmarks/music2dance.py``), which refuses a test or validation song that is also in a checkpoint's
training folder.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import List

import numpy as np

from mofusion.data import procedural
from mofusion.data.source import Clip, DataError, Item, MotionSource, SourceConfig, register


@dataclass
class MusicFolderConfig(SourceConfig):
    """Options: the segments' length (``seconds``, [lo, hi] s, drawn per segment), their tempos
    (``tempo_bands``), their spacing (``hop`` s), the seconds skipped at each song's start
    (``skip_seconds``: intros without a beat), the fewest tracked beats a segment needs (``min_beats``),
    the dancer's seed and generation rate (``fps``)."""

    seconds: List[float] = field(default_factory=lambda: [6.0, 10.0])
    #: the tempos (bpm, [lo, hi] bands, increasing, not overlapping) a segment's tracked beats may have; a
    #: segment outside them is skipped, so the music benchmark's held-out tempos stay outside every training
    #: draw (the default: the built-in dances' range)
    tempo_bands: List[List[float]] = field(default_factory=lambda: [list(b) for b in procedural.TEMPO_BANDS])
    hop: float = 4.0
    skip_seconds: float = 2.0
    min_beats: int = 4
    #: where the beats come from: "song" (tracked on the whole song; the features the song's) or "segment"
    #: (tracked on the segment's own audio, which the clip carries; the dancer rests outside them)
    beats: str = "song"
    seed: int = 0
    fps: float = 30.0


#: bump when the segments or their dances change (the prepared cache keys on it)
SEGMENTS_VERSION = 2
#: :attr:`MusicFolderConfig.beats`' choices
BEATS = ("song", "segment")
#: the dancers' clip indices start here, so no segment's draws repeat a built-in dance's (same seed)
_INDEX_BASE = 1_000_000


@dataclass(frozen=True)
class _Segment:
    path: str
    start: float
    seconds: float
    index: int


@register
class MusicFolderSource(MotionSource):
    name = "music_folder"
    config_class = MusicFolderConfig
    folder = "training_music"

    def _check(self) -> tuple[float, float]:
        c = self.cfg
        if len(c.seconds) != 2 or not 0 < float(c.seconds[0]) <= float(c.seconds[1]):
            raise DataError(f"music_folder: seconds={list(c.seconds)}: give [lo, hi] with 0 < lo <= hi")
        if float(c.hop) <= 0:
            raise DataError(f"music_folder: hop={c.hop}: give a spacing > 0 s")
        if float(c.skip_seconds) < 0:
            raise DataError(f"music_folder: skip_seconds={c.skip_seconds}: give 0 or more")
        if int(c.min_beats) < 2:
            raise DataError(f"music_folder: min_beats={c.min_beats}: a dance needs 2 beats or more")
        if c.beats not in BEATS:
            raise DataError(f"music_folder: beats={c.beats!r}: give one of {', '.join(BEATS)}")
        self.tempo_draws()
        return float(c.seconds[0]), float(c.seconds[1])

    def tempo_draws(self) -> tuple[tuple[float, float], ...]:
        """The tempos (bpm) a segment may have, as closed intervals (what the music benchmark checks its
        held-out tempos against)."""
        try:
            return procedural.check_tempo_bands(self.cfg.tempo_bands)
        except ValueError as e:
            raise DataError(f"music_folder: {e}") from None

    def fingerprint(self) -> dict:
        from mofusion.formats.music import MUSIC_FEATURES_VERSION

        return {"generator": procedural.GENERATOR_VERSION, "segments": SEGMENTS_VERSION,
                "music_features": MUSIC_FEATURES_VERSION}

    def items(self) -> list[Item]:
        import soundfile

        from mofusion.formats.audio import AUDIO_SUFFIXES, audio_files

        lo, hi = self._check()
        # absolute, so the prepared cache finds the songs from any working directory
        root = self.require_root(f"audio files ({', '.join(AUDIO_SUFFIXES)}; `bash benchmarks/training_music.sh` "
                                 f"links a folder of free game music)").absolute()
        songs = audio_files(root)
        if not songs:
            raise DataError(f"music_folder: no audio files ({', '.join(AUDIO_SUFFIXES)}) in {root}")
        out = []
        for p in songs:
            try:
                length = float(soundfile.info(str(p)).duration)
            except Exception:  # unreadable: one segment, whose load names the file and is skipped
                length = float(self.cfg.skip_seconds) + hi
            # draws per song from its name, so adding a song changes no other song's dances
            base = _INDEX_BASE + 1000 * zlib.crc32(p.stem.encode())
            rng = np.random.default_rng([int(self.cfg.seed), base, procedural.GENERATOR_VERSION])
            start, k = float(self.cfg.skip_seconds), 0
            while True:
                seconds = round(float(rng.uniform(lo, hi)), 3)
                if start + seconds > length:
                    break
                out.append(Item(f"{p.stem}_{start:07.2f}s", (str(p),),
                                _Segment(str(p), round(start, 3), seconds, base + k)))
                k += 1
                start += float(self.cfg.hop)
        return self.limit(out)

    def load(self, item: Item) -> Clip:
        from mofusion.formats.audio import AudioError, read_audio
        from mofusion.formats.music import MusicFeatureOptions, beat_times, load_music_features, music_features

        seg: _Segment = item.data
        where = f"{seg.path} at {seg.start:.2f}-{seg.start + seg.seconds:.2f} s"
        own = self.cfg.beats == "segment"
        wave = None
        try:
            if own:  # the segment alone, at the built-in corpus's rate (the prepared corpus's default)
                y, _ = read_audio(seg.path, procedural.AUDIO_SR)
                a = int(round(seg.start * procedural.AUDIO_SR))
                wave = np.ascontiguousarray(y[a: a + int(round(seg.seconds * procedural.AUDIO_SR))])
                song_beats = beat_times(music_features(wave, procedural.AUDIO_SR, MusicFeatureOptions(fps=30.0),
                                                       name=where), 30.0) + seg.start
            else:
                song_beats = beat_times(load_music_features(seg.path, MusicFeatureOptions(fps=30.0)), 30.0)
        except AudioError as e:
            raise DataError(str(e)) from e
        inside = np.flatnonzero((song_beats >= seg.start) & (song_beats <= seg.start + seg.seconds))
        if inside.size < int(self.cfg.min_beats):
            raise DataError(f"{where}: {inside.size} tracked beats (< min_beats={self.cfg.min_beats})")
        # the mean period, not the median: the beats sit on a 1/30 s grid
        bpm = 60.0 * (inside.size - 1) / float(song_beats[inside[-1]] - song_beats[inside[0]])
        if not any(lo <= bpm <= hi for lo, hi in self.tempo_draws()):
            raise DataError(f"{where}: tempo {bpm:.0f} bpm "
                            f"outside tempo_bands={[list(b) for b in self.tempo_draws()]}")
        # "song": the segment's beats and one either side, so the dance's phase runs through its ends
        k = np.arange(max(0, inside[0] - 1), min(song_beats.size, inside[-1] + 2))
        beats = song_beats[k] - seg.start
        spec = procedural.clip_spec(seg.index, int(self.cfg.seed), kinds=("dance",))
        spec.duration = seg.seconds
        spec.params.update(bpm=round(bpm, 3), offset=round(float(beats[beats >= 0][0]), 4),
                           beats=tuple(float(b) for b in beats), hold=own)
        motion, _ = procedural.animate(spec, float(self.cfg.fps))
        motion.name = item.id
        inner = beats[(beats >= 0) & (beats <= seg.seconds)]
        labels = {"kind": "dance", "song": Path(seg.path).stem, "start": f"{seg.start:.3f}",
                  "bpm": f"{spec.params['bpm']:.3f}", "beats": " ".join(f"{b:.4f}" for b in inner)}
        if own:  # the clip's own recording: the prepared corpus computes its features on it alone
            return Clip(item.id, motion, texts=(procedural.describe(spec),), labels=labels, music_waveform=wave,
                        music_sr=procedural.AUDIO_SR, split="train")
        return Clip(item.id, motion, texts=(procedural.describe(spec),), labels=labels, music=seg.path,
                    music_offset=seg.start, split="train")
