"""The music-to-dance benchmark and the text-and-music mixing benchmark (alternating control).

**Songs.** Held-out synthetic songs are made on the fly by the built-in corpus's beat synthesiser
(:func:`mofusion.data.procedural.synth_beats`, or its randomised band, ``synth_band``) at tempos and
first-beat offsets outside the training draws (by default 90-140 bpm, first beat at 0.2-0.6 s;
:data:`HELD_OUT_BPM`, :data:`HELD_OUT_OFFSETS`). Each checkpoint's own training tempos, and its parents',
are read from its run config (:func:`training_tempos`), stated with the tables, and a held-out or
validation tempo inside them is an error;
validation songs (for choosing gamma) use other out-of-range values (:data:`VAL_BPM`, :data:`VAL_OFFSETS`).
The real songs are the shared CC-BY / public-domain ones (``../shared/data/music``), never used in
training, cropped to the benchmark's length from ``real_start`` seconds in.

**Beats.** A synthetic song's music beats are the synthesiser's own beat times (its kicks). A real song's
are librosa's (the features' one-hot beat column, :mod:`mofusion.formats.music`, on the 30-frames-a-second
analysis grid), as AIST++ scores against extracted beats. librosa is not used for the synthetic songs
because on its own it locks onto their off-beat clicks or doubles their tempo on some of them (at 120 bpm
its beats sit half a beat late; at 80 bpm it finds 21 beats in 8 s for 11), which would score a perfect
dance low. The column the model reads is started at a synthetic song's tempo and phase-checked on the low
band (:class:`Song`; :func:`tracker_scores` scores it against the true beats).

**Motion.** Every motion is scored at 30 fps on the canonical skeleton (metres): the model's samples (and
the ground truth, generated at the model's rate) are linearly upsampled from 12.5 fps, so both pass the
same resampling. The ground truth of a synthetic song is the built-in generator's dance at that song's
tempo and offset (its other parameters drawn per sample); real songs have none.

**Rows.** ground truth (synthetic songs), the model unconditioned (w = 0: the music is ignored), the model
with shuffled music (each dance scored against another song's beats, within its song group: the partners of
:func:`shuffle_partners`, never of a related tempo where that can be avoided, and over the span the dance and
that song both cover, :func:`bas_on`), and the model. Beside the shuffled row, a diagnostic: the model's dances
on their own songs at a random phase (:func:`phase_chance`), a chance level with no other song's tempo or length
in it. Metrics: both Beat Alignment Score variants and PFC per sample; FID_k, FID_g, Div_k, Div_g over the
row's set (not for those two rows, whose dances are the model row's), against a reference set of the built-in
corpus's synthetic dances at training draws (the only dance reference this repository has; the ``aistpp`` source gives AIST++'s to
users with the release). Intervals: 95% percentile bootstrap over songs (clusters: a song's samples
move together); differences are paired by song.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch

from mofusion.evaluation.resample import upsample
from mofusion.formats.audio import audio_files
from mofusion.tasks.beats import BeatRefineConfig
from mofusion.tasks.long import DANCE_GUIDANCE, DANCE_OVERLAP_S, DANCE_STEPS, DANCE_WINDOW_S
from mofusion.metrics.dance import (DanceDiversity, DanceFID, beat_alignment, kinematic_beats,
                                    physical_foot_contact)

FPS = 30.0
#: held-out test tempos (bpm) and first-beat offsets (s): outside the training draws 90-140 bpm, 0.2-0.6 s
HELD_OUT_BPM = (75.0, 80.0, 150.0, 160.0)
HELD_OUT_OFFSETS = (0.05, 0.8)
#: validation songs (choosing gamma): other out-of-range values
VAL_BPM = (85.0, 145.0)
VAL_OFFSETS = (0.1, 0.7)
#: which signal alternating control treats as the coarse one in the mixing rows (the other is the fine one)
MIX_COARSE = ("text", "music")
#: what a real song's dances are scored against (:attr:`Song.reference_beats`)
REFERENCE_BEATS = ("trimmed", "untrimmed")
#: the feet of the canonical skeleton for PFC: L_ankle, L_foot, R_ankle, R_foot
FEET = (7, 10, 8, 11)


@dataclass
class Song:
    """A song cropped to the benchmark's length: mono waveform at ``sr`` Hz; ``group`` "synthetic",
    "validation" or "real"; ``bpm`` / ``offset`` for the synthetic ones (None for real songs).
    ``known_tempo``: the beat tracker of :meth:`features` starts at ``bpm``, as AIST++'s extraction starts
    it at each AIST++ song's tempo and the built-in corpus's training features start it at each song's
    (False: at librosa's estimate, as for a song of unknown tempo). ``reference_beats``: what a song of no
    known beats (a real song) is scored against, :meth:`beats`."""

    name: str
    group: str
    waveform: np.ndarray
    sr: int
    bpm: float | None = None
    offset: float | None = None
    #: the beat times (s) where they are known (synthetic songs)
    true_beats: np.ndarray | None = None
    known_tempo: bool = True
    #: a real song's scoring beats (:data:`REFERENCE_BEATS`): "trimmed", the beat column the model reads
    #: (:meth:`tracked_beats`; AIST++'s and Bailando's protocol); "untrimmed", a diagnostic: the same tracker
    #: without librosa's end trim (:func:`~mofusion.formats.music.untrimmed_beat_times`)
    reference_beats: str = "trimmed"
    _cache: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        if self.reference_beats not in REFERENCE_BEATS:
            raise ValueError(f"{self.name}: reference_beats={self.reference_beats!r}; valid: {list(REFERENCE_BEATS)}")

    @property
    def seconds(self) -> float:
        return self.waveform.size / float(self.sr)

    def features(self, fps: float) -> np.ndarray:
        """(N, 35) AIST++ music features at ``fps`` (:func:`mofusion.formats.music.music_features`)."""
        from mofusion.formats.music import MusicFeatureOptions, music_features

        if fps not in self._cache:
            bpm = self.bpm if self.known_tempo else None
            self._cache[fps] = music_features(self.waveform, self.sr, MusicFeatureOptions(fps=fps), name=self.name,
                                              bpm=bpm)
        return self._cache[fps]

    def beats(self) -> np.ndarray:
        """Music beat times (s) a dance is scored against: the known ones, else librosa's as
        :attr:`reference_beats` says. "untrimmed" is :meth:`tracked_beats` plus the beats librosa's end trim
        removes from the crop (benchmarks/README.md, stop 49); post-processes (best of K, beat refinement)
        read :meth:`tracked_beats` either way."""
        if self.true_beats is not None:
            return np.asarray(self.true_beats, dtype=np.float64)
        if self.reference_beats == "trimmed":
            return self.tracked_beats()
        if "untrimmed" not in self._cache:
            from mofusion.formats.music import untrimmed_beat_times

            self._cache["untrimmed"] = untrimmed_beat_times(self.waveform, self.sr, name=self.name,
                                                            bpm=self.bpm if self.known_tempo else None)
        return self._cache["untrimmed"]

    def tracked_beats(self) -> np.ndarray:
        """librosa's beat times (s) on the 30-frames-a-second analysis grid: what a user's tool knows of the
        song (beat refinement reads these, never the true beats)."""
        from mofusion.formats.music import beat_times

        return beat_times(self.features(FPS), FPS)


def synthetic_songs(bpms: Sequence[float], offsets: Sequence[float], seconds: float, group: str,
                    music: str = "clicks", known_tempo: bool = True) -> list[Song]:
    """The built-in corpus's songs at every (bpm, offset): its click-and-kick tracks, or with ``music="band"``
    its randomised band (:func:`mofusion.data.procedural.synth_band`; the k-th song's arrangement drawn
    from seed 10,000 + k, where the training clips' seeds are hashed from the corpus seed and clip index).
    ``known_tempo``: their features' beat tracker starts at their tempo, as the training songs' does
    (:class:`Song`)."""
    from mofusion.data.procedural import AUDIO_SR, MUSIC_STYLES, synth_band, synth_beats

    if music not in MUSIC_STYLES:
        raise ValueError(f"music={music!r}: valid styles are {list(MUSIC_STYLES)}")
    out = []
    for b in bpms:
        for o in offsets:
            if music == "band":
                wave, beats = synth_band(seconds, b, o, seed=10_000 + len(out))
            else:
                wave, beats = synth_beats(seconds, b, o)
            name = f"{group}_{b:g}bpm_{o:g}s" if music == "clicks" else f"{group}_{music}_{b:g}bpm_{o:g}s"
            out.append(Song(name, group, wave, AUDIO_SR, b, o, beats, known_tempo=known_tempo))
    return out


def shared_songs(root: str | Path, seconds: float, start: float = 10.0, trim_db: float | None = None,
                 group: str = "real", reference_beats: str = "trimmed") -> list[Song]:
    """The real songs of ``root`` (every audio file libsndfile reads), each cropped to ``seconds`` from
    ``start`` s (from 0 where the song is shorter). ``trim_db``: each crop's leading and trailing silence
    (quieter than ``trim_db`` dB below its loudest frame, :func:`mofusion.formats.audio.trim_silence`) is
    then cut, so no dance is scored over seconds without music (the shared solo trumpet is a 5.3 s loop
    file whose last 2.3 s are silent). ``group``: the songs' :attr:`Song.group` ("validation" for a folder
    of real songs that chooses the mixing's setting, :func:`check_disjoint_songs`); ``reference_beats``: the beats
    their dances are scored against, :attr:`Song.reference_beats`."""
    from mofusion.formats.audio import read_audio, trim_silence

    out = []
    for p in audio_files(root):
        y, sr = read_audio(p)
        a = int(start * sr) if y.size >= int((start + seconds) * sr) else 0
        y = y[a: a + int(round(seconds * sr))]
        if trim_db:
            y = trim_silence(y, sr, trim_db)[0]
        out.append(Song(p.stem, group, np.asarray(y, dtype=np.float32), sr, reference_beats=reference_beats))
    if not out:
        raise FileNotFoundError(f"{root}: no audio files")
    return out


def check_disjoint_songs(validation: str | Path, test: str | Path | None, roles: tuple[str, str] = ("validation", "test"),
                         fix: str = "give songs never tested on") -> None:
    """A folder of validation songs must share no song with the test folder: ValueError naming the folders,
    or the two files whose bytes are the same (a copy under another name counts). ``roles`` and ``fix``
    word the message for other pairs of folders (a checkpoint's training songs against the test songs)."""
    import hashlib

    if test is None:
        return
    if Path(validation).resolve() == Path(test).resolve():
        raise ValueError(f"{roles[0]} songs {validation}: the {roles[1]} songs' own folder; {fix}")

    def digests(root) -> dict[str, Path]:
        return {hashlib.sha256(p.read_bytes()).hexdigest(): p for p in audio_files(root)}

    tested = digests(test)
    for h, p in digests(validation).items():
        if h in tested:
            raise ValueError(f"{roles[0]} song {p} is the {roles[1]} song {tested[h]}: {fix}")


def training_music_folders(meta: dict) -> list[Path]:
    """The folders of real songs (the ``music_folder`` source's roots) a checkpoint and each of its parents
    whose file is still there trained on, as their run configs give them (a relative root read from the
    working directory). ``[]`` where none did."""
    from mofusion.data.config import source_config
    from mofusion.data.sources.music_folder import MusicFolderSource

    out: list[Path] = []
    for opts in _lineage_sources(meta):
        if "music_folder" in opts:
            root = MusicFolderSource(source_config("music_folder", opts["music_folder"])).root
            if root not in out:
                out.append(root)
    return out


def check_untrained_songs(meta: dict, folders: dict[str, str | Path | None], name: str = "checkpoint") -> None:
    """No song a model is scored or tuned on may be one it trained on: ValueError naming the two files where
    a song of ``folders`` (role -> folder, e.g. ``{"test": ..., "validation": ...}``; None skipped) is one of
    :func:`training_music_folders`. A training folder no longer there cannot be checked and is skipped."""
    for train in training_music_folders(meta):
        if not train.is_dir():
            continue
        for role, folder in folders.items():
            if folder is not None:
                check_disjoint_songs(train, folder, (f"{name}: training", role), f"no {role} song may train")


def _dance(bpm: float | None, offset: float | None, seconds: float, index: int, seed: int, fps: float) -> np.ndarray:
    """A built-in dance (training-draw parameters, tempo and offset replaced where given), generated at
    ``fps`` and upsampled to 30 fps: joint positions (M, 22, 3) metres."""
    from mofusion.data import procedural as P

    spec = P.clip_spec(index, seed, kinds=("dance",))
    params = dict(spec.params)
    if bpm is not None:
        params["bpm"], params["offset"] = float(bpm), float(offset)
    clip = P.generate(P.ClipSpec(index, "dance", float(seconds), params), fps=fps)
    x = clip.motion.positions().numpy().astype(np.float64)
    return x if abs(fps - FPS) < 1e-9 else upsample(x, fps, FPS)


def ground_truth(songs: Sequence[Song], k: int, fps: float = 12.5, seed: int = 7) -> list[list[np.ndarray]]:
    """``k`` built-in dances per synthetic song at its tempo and offset (other parameters drawn per sample)."""
    return [[_dance(s.bpm, s.offset, s.seconds, 10_000 * i + j, seed, fps) for j in range(k)]
            for i, s in enumerate(songs)]


def reference_dances(n: int, seconds: float, fps: float = 12.5, seed: int = 11) -> list[np.ndarray]:
    """FID's reference set: ``n`` built-in dances at training draws (tempo 90-140 bpm, offset 0.2-0.6 s)."""
    return [_dance(None, None, seconds, i, seed, fps) for i in range(n)]


def training_tempos(meta: dict, parents: bool = True) -> tuple[tuple[float, float], ...]:
    """The tempos (bpm) of the built-in dances a checkpoint trained on, as closed intervals (a grid's
    tempos as ``(b, b)``), read from its run config and, with ``parents``, from each parent checkpoint's
    whose file is still there: a fine-tuning inherits what its pretraining saw. ``()`` where none trained
    on built-in dances. A folder of real songs (``music_folder``) adds the tempo bands its segments were kept
    in. Other sources' tempos (AIST++) are not known here and are not checked."""
    from mofusion.data.config import source_config
    from mofusion.data.sources.builtin import BuiltinSource
    from mofusion.data.sources.music_folder import MusicFolderSource

    draws: set[tuple[float, float]] = set()
    for opts in _lineage_sources(meta, parents):
        if "builtin" in opts:
            src = BuiltinSource(source_config("builtin", opts["builtin"]))
            if "dance" in src.cfg.kinds:
                draws.update(src.tempo_draws())
        if "music_folder" in opts:
            draws.update(MusicFolderSource(source_config("music_folder", opts["music_folder"])).tempo_draws())
    return tuple(sorted(draws))


def _lineage_sources(meta: dict, parents: bool = True):
    """The ``data.sources`` of a checkpoint's run config, then, with ``parents``, of each parent checkpoint's
    whose file is still there (its ``init_from``, and so on up)."""
    from mofusion.stages.checkpoint import read_checkpoint

    seen: set[str] = set()
    while meta is not None:
        yield ((meta.get("run_config") or {}).get("data") or {}).get("sources") or {}
        parent = meta.get("parent") if parents else None
        path = Path(parent["path"]) if isinstance(parent, dict) and parent.get("path") else None
        if path is None or not path.is_file() or str(path) in seen:
            return
        seen.add(str(path))
        meta = read_checkpoint(path).meta


def module_tempos(module) -> tuple[tuple[float, float], ...]:
    """:func:`training_tempos` of a loaded stage module (its run config and its parent)."""
    return training_tempos({"run_config": dict(module.hparams.get("run_config") or {}), "parent": module.parent})


def tempos_text(draws: Sequence[tuple[float, float]]) -> str:
    """``draws`` for a table, their union merged: "90, 100, 170-200 bpm"."""
    merged: list[list[float]] = []
    for lo, hi in sorted(draws):
        if merged and lo <= merged[-1][1]:
            merged[-1][1] = max(merged[-1][1], hi)
        else:
            merged.append([lo, hi])
    return ", ".join(f"{lo:g}" if lo == hi else f"{lo:g}-{hi:g}" for lo, hi in merged) + " bpm" if merged else "none"


def check_held_out_tempos(draws: Sequence[tuple[float, float]], bpms: Sequence[float], what: str) -> None:
    """A ValueError if a held-out tempo lies inside the training draws: the test would not be held out."""
    inside = [b for b in bpms if any(lo <= b <= hi for lo, hi in draws)]
    if inside:
        raise ValueError(f"{what} tempos {', '.join(f'{b:g}' for b in inside)} bpm lie inside this checkpoint's "
                         f"training draws ({tempos_text(draws)}): they would not be held out")


def _music_module(ckpt):
    """A music-trained stage module, or a checkpoint path loaded as one."""
    from mofusion.stages.checkpoint import load_stage

    module = ckpt if not isinstance(ckpt, (str, Path)) else load_stage(
        ckpt, expect=("pretrain", "finetune_music2dance"), hint="the music benchmark needs a music-trained checkpoint")
    if "music" not in module.encoders:
        raise ValueError(f"{ckpt}: trained without music (music.enabled=false)")
    return module


def _prompt_module(ckpt):
    """A text-trained stage module (a pretraining, or a music-to-dance or text-to-motion fine-tuning), or a
    checkpoint path loaded as one: the prompt reader of alternating control beside a music expert."""
    from mofusion.stages.checkpoint import load_stage

    module = ckpt if not isinstance(ckpt, (str, Path)) else load_stage(
        ckpt, expect=("pretrain", "finetune_music2dance", "finetune_text2motion"),
        hint="beside a music expert, the prompts are read by a text-trained checkpoint")
    if "text" not in module.encoders:
        raise ValueError(f"{ckpt}: trained without text (text.enabled=false), so it cannot read the prompts")
    return module


def window_frames(window_s: float | None, overlap_s: float, fps: float) -> tuple[int, int] | None:
    """(frames, overlap) at ``fps`` of a sampling window of ``window_s`` seconds overlapping by ``overlap_s``;
    None for one window (``window_s`` None or 0)."""
    if not window_s:
        return None
    return int(round(window_s * fps)), int(round(overlap_s * fps))


class DanceSampler:
    """A music- (and text-) trained checkpoint or stage module as a dance method: samples at its frame rate
    with ``steps`` respaced steps and classifier-free guidance ``guidance``, decoded by FK, upsampled to 30
    fps. bf16 autocast where bf16 is fast (:func:`mofusion.utils.hardware.bf16_is_fast`).

    ``music_expert``: a music-trained checkpoint or module that reads the music wherever this one would
    (music-only dances, and the music steps of alternating control with the music coarse,
    :class:`~mofusion.tasks.alternating.ExpertAlternation`) while this one reads the prompts. With an expert,
    ``ckpt`` may be any text-trained checkpoint of the same features and normalisation, a text-to-motion
    fine-tuning included (it needs no music encoder).

    ``window``: (frames, overlap) of :meth:`~mofusion.stages.common.CanonicalSampling.sample_long`. Dances
    longer than ``frames`` that read no prompt (the music-only, shuffled and unconditioned rows) go in
    overlapping windows, each in-painted from the last, so no frame lies at positions that the training windows
    rarely reached (benchmarks/README.md, stop 39). Prompted and alternating dances stay one window each:
    alternating control has no windowed sampler. None: one window for every dance.

    ``best_of``: K candidates are sampled for each dance (:meth:`generate_variants`'s ``chosen`` entries take
    the one whose pauses lie best on its song's tracked beats, :func:`~mofusion.tasks.beats.select_on_beats`;
    the others the first candidate, a plain sample). 1: one sample a dance.

    ``fine_guidance``: in alternating control, the guidance scale at the fine signal's steps (the prompt's,
    with the music coarse); ``guidance`` stays the coarse signal's and every other row's. None: ``guidance``.

    ``coarse_anchor``: in alternating control, the weight of the coarse signal's guidance direction added at
    the fine signal's steps (:meth:`~mofusion.stages.common.CanonicalSampling.sample`'s ``coarse_anchor``;
    0: plain alternating control)."""

    def __init__(self, ckpt, guidance: float = DANCE_GUIDANCE, steps: int | None = DANCE_STEPS, bf16: bool | None = None,
                 music_expert=None, window: tuple[int, int] | None = None, best_of: int = 1,
                 fine_guidance: float | None = None, coarse_anchor: float = 0.0):
        from mofusion.stages.checkpoint import load_music_expert
        from mofusion.utils.hardware import bf16_is_fast

        # beside a music expert, which reads every song, this model reads only the prompts
        self.module = _music_module(ckpt) if music_expert is None else _prompt_module(ckpt)
        self.expert = None if music_expert is None else load_music_expert(music_expert, self.module)
        self.guidance, self.steps = float(guidance), steps
        self.fps = float(self.module.meta["fps"])
        self.bf16 = bf16_is_fast("cpu")[0] if bf16 is None else bool(bf16)
        self.window: tuple[int, int] | None = None
        self.use_window(window)
        if int(best_of) < 1:
            raise ValueError(f"best_of={best_of}: at least 1 candidate a dance")
        self.best_of = int(best_of)
        self.fine_guidance = None if fine_guidance is None else float(fine_guidance)
        self.coarse_anchor = float(coarse_anchor)
        #: each beat-refined sample's mean joint displacement (m), in the order generated
        self.displacements: list[float] = []

    def use_window(self, window: tuple[int, int] | None) -> None:
        """Sample later dances in ``window`` = (frames, overlap) (see the class), or in one window (None); a
        ValueError names a pair that is not 0 < overlap < frames."""
        if window is not None:
            from mofusion.tasks.long import check_window

            check_window(int(window[0]), int(window[1]))
        self.window = None if window is None else (int(window[0]), int(window[1]))

    def _music(self, songs: Sequence[Song], k: int) -> tuple[torch.Tensor, torch.Tensor, int]:
        """The features of songs of one length, each repeated ``k`` times: (F, mask, frames)."""
        F = torch.from_numpy(np.stack([s.features(self.fps) for s in songs for _ in range(k)]))
        return F, torch.ones(F.shape[:2], dtype=torch.bool), F.shape[1]

    def generate(self, songs: Sequence[Song], k: int, seed: int, use_music: bool = True,
                 text: Sequence[str] | None = None, gamma: float | None = None,
                 guidance: float | None = None, coarse: str = "text",
                 refine: BeatRefineConfig | None = None, best: bool = False) -> list[list[np.ndarray]]:
        """``k`` dances per song, each as long as its song, 30 fps (songs of one length share a batch).
        ``use_music=False``: unconditioned on the music (w = 0 for it). ``text`` (one prompt per song):
        text-conditioned; with ``gamma``, alternating control
        (:class:`~mofusion.tasks.alternating.AlternatingControl`) with ``coarse`` ("text" or "music") the
        coarse signal and the other one the fine signal. ``refine``: each dance beat-refined towards its
        song's tracked beats (:func:`~mofusion.tasks.beats.beat_refine`; each sample's displacement is
        appended to :attr:`displacements`, metres), whatever conditioned it. ``best``: each dance the best of
        :attr:`best_of` candidates on its song's tracked beats (before any refinement)."""
        return self.generate_variants(songs, k, seed, (refine,), use_music, text, gamma, guidance, coarse,
                                      (best,))[0][0]

    def generate_variants(self, songs: Sequence[Song], k: int, seed: int,
                          refines: Sequence[BeatRefineConfig | None], use_music: bool = True,
                          text: Sequence[str] | None = None, gamma: float | None = None,
                          guidance: float | None = None, coarse: str = "text",
                          chosen: Sequence[bool] | None = None):
        """:meth:`generate`'s dances once per entry of ``refines`` (None: as sampled), all from one sampling:
        (dances per entry, each sample's displacement (m) per entry, in song order; empty for None). The
        refined entries' displacements are also appended to :attr:`displacements`. ``chosen`` (one flag per
        entry; None: none): that entry takes each dance's best of the sampler's :attr:`best_of` candidates on
        its song's tracked beats, the others its first candidate (then the refinement, if any)."""
        chosen = [False] * len(refines) if chosen is None else [bool(c) for c in chosen]
        if len(chosen) != len(refines):
            raise ValueError(f"{len(chosen)} chosen flags for {len(refines)} entries")
        if gamma is not None and text is None:
            raise ValueError("alternating control needs a text prompt per song")
        if gamma is not None and coarse not in MIX_COARSE:
            raise ValueError(f"coarse={coarse!r}; valid: {', '.join(MIX_COARSE)}")
        g = torch.Generator().manual_seed(int(seed))
        frames = [s.features(self.fps).shape[0] for s in songs]
        out: list[list] = [[None] * len(songs) for _ in refines]
        moved: list[list] = [[None] * len(songs) for _ in refines]
        for group, n in enumerate(sorted(set(frames))):
            idx = [i for i, f in enumerate(frames) if f == n]
            # each group its own alternation draws (the first keeps ``seed``: one length is as before)
            parts = self._generate([songs[i] for i in idx], k, seed + group, g, use_music,
                                   None if text is None else [text[i] for i in idx], gamma, guidance, coarse, refines,
                                   chosen)
            for v, (part, disp) in enumerate(parts):
                for j, i in enumerate(idx):
                    out[v][i], moved[v][i] = part[j], disp[j * k:(j + 1) * k]
        disps = [[d for song in m for d in song] if r is not None else [] for r, m in zip(refines, moved)]
        for d in disps:
            self.displacements += d
        return out, disps

    def _generate(self, songs, k, seed, g, use_music, text, gamma, guidance, coarse,
                  refines, chosen) -> list[tuple[list[list[np.ndarray]], list[float]]]:
        """:meth:`generate_variants` for songs of one length, each entry (dances, displacements); ``seed`` seeds
        the alternation draws, ``g`` the noise."""
        from mofusion.motion.features import decode

        K = self.best_of if any(chosen) else 1
        F, M, n = self._music(songs, k * K)  # candidate c of dance j of song i: row (i k + j) K + c
        w = self.guidance if guidance is None else float(guidance)
        prompts = None if text is None else [t for t in text for _ in range(k * K)]
        kw: dict = {"text": prompts, "guidance": w}
        module = self.module
        if gamma is not None:
            if coarse == "text":
                if self.expert is not None:
                    raise ValueError("a music expert reads the coarse signal: use coarse='music'")
                kw.update(fine_music=(F, M))
            else:  # the music coarse, the prompt fine
                kw.update(text=None, music=(F, M), fine_text=prompts)
                if self.expert is not None:
                    kw["coarse_expert"] = self.expert
            kw.update(gamma=float(gamma), alternation_seed=int(seed))
            if self.fine_guidance is not None:
                kw["fine_guidance"] = self.fine_guidance
            if self.coarse_anchor != 0.0:
                kw["coarse_anchor"] = self.coarse_anchor
        elif use_music:
            kw["music"] = (F, M)
            if self.expert is not None and prompts is None:
                module = self.expert  # music-only: the expert's own dance
        elif prompts is None:
            kw["guidance"] = 1.0  # nothing to guide: the unconditional model
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=self.bf16):
            if self.window is not None and n > self.window[0] and gamma is None and prompts is None:
                x = module.sample_long(len(songs) * k * K, n, *self.window, steps=self.steps, generator=g,
                                       guidance=kw["guidance"], music=kw.get("music"))
            else:
                x = module.sample(len(songs) * k * K, n, steps=self.steps, generator=g, **kw)
        skel = module.skeleton
        x = x.reshape(len(songs) * k, K, *x.shape[1:])
        first, best = x[:, 0], x[:, 0]
        if K > 1:
            from mofusion.tasks.beats import select_on_beats

            best = select_on_beats(x.float(), skel, self.fps, [s.tracked_beats() for s in songs for _ in range(k)]).take(x)
        outs = []
        for refine, pick in zip(refines, chosen):
            x = best if pick else first
            y, disp = x, [0.0] * x.shape[0]
            if refine is not None:
                from mofusion.tasks.beats import beat_refine

                r = beat_refine(x.float(), skel, self.fps, [s.tracked_beats() for s in songs for _ in range(k)], refine)
                y, disp = r.features, [float(d) for d in r.displacement]
            flat = [upsample(decode(yi.double(), skel, self.fps).positions().numpy(), self.fps, FPS) for yi in y.float()]
            outs.append(([flat[i * k:(i + 1) * k] for i in range(len(songs))], disp))
        return outs


# --------------------------------------------------------------------------------------------- scoring
@dataclass
class DanceScores:
    """Per sample: its song's index, both BAS variants (against ``beats_of``'s song) and PFC."""

    song: np.ndarray
    bas_kinematic: np.ndarray
    bas_music: np.ndarray
    pfc: np.ndarray
    positions: list[np.ndarray]


def beats_within(beats, x: np.ndarray) -> np.ndarray:
    """The music beat times (s) inside the span of a dance ``x`` (M frames at 30 fps)."""
    b = np.asarray(beats, dtype=np.float64)
    return b[b <= (x.shape[0] - 1) / FPS + 1e-9]


def bas_on(x: np.ndarray, beats, end_s: float | None = None, sigma: float = 0.1,
           kb: np.ndarray | None = None) -> dict[str, float]:
    """Both Beat Alignment Score variants of a dance ``x`` (M frames at 30 fps) on a song's beat times (s), over
    the span both cover: the song's beats up to the dance's end, and the dance's kinematic beats (``kb``, s;
    computed when None) up to the song's end ``end_s`` (s; None: the song lasts at least as long as the dance).
    A dance scored on a shorter song (shuffled music) is so not scored on its motion after that song ends,
    where no beat is left to meet: there the kinematic variant would score the songs' lengths, not the
    alignment. A dance on its own song covers the same span, and nothing is cut."""
    if kb is None:
        kb = kinematic_beats(x, FPS)
    if end_s is not None:
        kb = kb[kb <= end_s + 1e-9]
    b = beats_within(beats, x)
    return {v: beat_alignment(kb, b, sigma, v) for v in ("kinematic", "music")}


def phase_chance(x: np.ndarray, beats, end_s: float | None = None, sigma: float = 0.1,
                 kb: np.ndarray | None = None, shifts: int = 50) -> dict[str, float]:
    """:func:`bas_on` of a dance on a song's beats, averaged over ``shifts`` circular shifts of the dance's
    kinematic beats by (k + 1/2) / ``shifts`` of the scored span, k = 0 .. shifts - 1. It is the score the dance's
    own beat train gets on those beats at a uniformly random phase: a chance level. For the kinematic variant
    each shifted beat is near-uniform over the span, so this is nearly the song's Gaussian-weighted beat
    coverage, whatever the dance; the music variant's depends on the dance's beat density too. A dance minus
    this on its own song is its alignment above chance, with no other song's tempo or length in it (as scoring
    on another song's beats has)."""
    if kb is None:
        kb = kinematic_beats(x, FPS)
    span = (x.shape[0] - 1) / FPS if end_s is None else min((x.shape[0] - 1) / FPS, end_s)
    kb = kb[kb <= span + 1e-9]
    b = beats_within(beats, x)
    b = b[b <= span + 1e-9]
    out = {"kinematic": 0.0, "music": 0.0}
    if span <= 0:
        return out
    for k in range(shifts):
        moved = np.sort((kb + (k + 0.5) / shifts * span) % span)
        for v in out:
            out[v] += beat_alignment(moved, b, sigma, v) / shifts
    return out


def score_dances(samples: list[list[np.ndarray]], beats: Sequence[np.ndarray],
                 beats_of: Sequence[int] | None = None, sigma: float = 0.1,
                 ends: Sequence[float] | None = None, phase: bool = False) -> DanceScores:
    """Score song i's samples against the beats of song ``beats_of[i]`` (default: its own), over the span the
    dance and that song both cover (:func:`bas_on`; ``ends``: each song's length in s, None: no dance outlasts
    the song it is scored on). ``phase``: each dance at a random phase instead, :func:`phase_chance`."""
    song, bk, bm, pfc, pos = [], [], [], [], []
    score = phase_chance if phase else bas_on
    for i, group in enumerate(samples):
        j = i if beats_of is None else beats_of[i]
        for x in group:
            s = score(x, beats[j], None if ends is None else ends[j], sigma)
            song.append(i)
            bk.append(s["kinematic"])
            bm.append(s["music"])
            pfc.append(physical_foot_contact(x, FPS, FEET))
            pos.append(x)
    return DanceScores(np.array(song), np.array(bk), np.array(bm), np.array(pfc), pos)


def tracker_scores(songs: Sequence[Song], fps: float, sigma: float = 0.1) -> dict:
    """The beat column the model reads (librosa's beats, :mod:`mofusion.formats.music`, at the model's ``fps``)
    scored as if it were a dance's kinematic beats, against each song's true beats (synthetic songs): what a
    model that put a pose exactly on every beat of its input would score. ``{"bas_kinematic",
    "bas_music"}``: means over songs, each with ``_per_song`` values in the songs' order."""
    from mofusion.formats.music import beat_times

    per: dict[str, list[float]] = {"bas_kinematic": [], "bas_music": []}
    for s in songs:
        if s.true_beats is None:
            raise ValueError(f"{s.name}: no true beats to score the tracker against")
        tracked = beat_times(s.features(fps), fps)
        true = np.asarray(s.true_beats, dtype=np.float64)
        true = true[true <= s.seconds + 1e-9]
        for variant in ("kinematic", "music"):
            per[f"bas_{variant}"].append(beat_alignment(tracked, true, sigma, variant))
    out = {k: float(np.mean(v)) for k, v in per.items()}
    out.update({f"{k}_per_song": [float(x) for x in v] for k, v in per.items()})
    return out


def shuffled(n: int, shift: int = 1) -> list[int]:
    """A derangement of n songs: each scored against the beats of the song ``shift`` places after it (cyclic),
    n >= 2."""
    if n < 2:
        raise ValueError("shuffled music needs at least 2 songs")
    if shift % n == 0:
        raise ValueError(f"shift {shift} maps each of {n} songs onto itself")
    return [(i + shift) % n for i in range(n)]


def related_tempos(a: float | None, b: float | None, tol: float = 0.02) -> bool:
    """Whether two known tempos (bpm) are equal or one an integer multiple of the other, within ``tol``
    (relative): at a common offset their beat grids then coincide or one holds the other (75 and 150 bpm).
    Unknown tempos (None) are never related."""
    if a is None or b is None:
        return False
    r = max(a, b) / min(a, b)
    return abs(r - round(r)) <= tol * r


def shuffle_partners(songs: Sequence[Song]) -> list[int]:
    """The shuffled-music derangement of ``songs``: each song's partner, never a song of a related tempo
    (:func:`related_tempos`). Songs of one tempo at other offsets can share the beat grid up to whole beats
    (the held-out songs at 0.05 and 0.8 s: 0.75 s is one beat at 80 bpm, two at 160, and within 0.05 s of whole
    beats at 75 and 150), which would make the control a second matched score. The smallest cyclic shift that
    avoids related pairs is taken (real songs, whose tempo is unknown: the next song); failing that, a derangement
    that avoids them, found as an assignment; failing that (e.g. every song at one tempo), the next song, with a
    warning that the control pairs related songs."""
    n = len(songs)
    if n < 2:
        raise ValueError("shuffled music needs at least 2 songs")
    bpm = [s.bpm for s in songs]
    ok = [[i != j and not related_tempos(bpm[i], bpm[j]) for j in range(n)] for i in range(n)]
    for shift in range(1, n):
        if all(ok[i][(i + shift) % n] for i in range(n)):
            return shuffled(n, shift)
    # else a pairing by assignment (polynomial, where a search over derangements could run for ever): cost 1 on
    # every forbidden pair (a song with itself or a related tempo), so a cost of 0 is a valid derangement
    from scipy.optimize import linear_sum_assignment

    rows, cols = linear_sum_assignment(1.0 - np.array(ok, dtype=float))
    if all(ok[i][j] for i, j in zip(rows, cols)):
        return [int(j) for j in cols]
    import warnings

    warnings.warn(f"shuffled music: no pairing of these {n} songs avoids related tempos "
                  f"({', '.join(f'{b:g}' if b else '?' for b in bpm)} bpm); each is scored against the next song",
                  stacklevel=2)
    return shuffled(n)


METRICS = ("bas_kinematic", "bas_music", "pfc")
#: the name endings of the rows that rescore a model row's dances (no FID or diversity of their own)
CONTROLS = (", shuffled music", ", random phase")
#: the tag of a beat-refined row (:mod:`mofusion.tasks.beats`)
REFINED = "beat-refined"


def best_of_tag(k: int) -> str:
    """The tag of a row whose dances are each the best of ``k`` samples on their song's beats."""
    return f"best of {k}"


def _per_song(s: DanceScores, key: str, n: int) -> np.ndarray:
    v = getattr(s, key)
    return np.array([v[s.song == i].mean() for i in range(n)])


def summarize_dances(s: DanceScores, reference: Sequence[np.ndarray] | None, boots: int = 1000,
                     seed: int = 0) -> dict:
    """Means with song-clustered bootstrap intervals, and each song's mean (``<metric>_per_song``, in song
    order); FID_k / FID_g / Div_k / Div_g against ``reference``."""
    n = int(s.song.max()) + 1
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, n, (boots, n))
    out: dict = {"samples": int(len(s.song)), "songs": n}
    for key in METRICS:
        per = _per_song(s, key, n)
        out[key] = float(per.mean())
        out[f"{key}_per_song"] = [float(v) for v in per]
        out[f"{key}_ci"] = [float(np.percentile(per[draws].mean(1), q)) for q in (2.5, 97.5)]
    if reference is not None and len(s.positions) >= 2:
        for kind, tag in (("kinetic", "k"), ("geometric", "g")):
            fid, div = DanceFID(kind), DanceDiversity(kind)
            for m in (fid, div):
                m.update(list(reference), FPS, real=True)
                m.update(s.positions, FPS)
            out[f"fid_{tag}"] = float(fid.compute())
            out[f"div_{tag}"] = float(div.compute())
    return out


def diff_text(d: dict) -> str:
    """A paired difference ``{"diff", "ci"}`` as text: ``+0.080 [-0.076, +0.176]``."""
    return f"{d['diff']:+.3f} [{d['ci'][0]:+.3f}, {d['ci'][1]:+.3f}]"


def paired_song_difference(a: DanceScores, b: DanceScores, key: str, boots: int = 1000, seed: int = 0) -> dict:
    """Mean of ``a`` minus ``b`` in ``key`` with a bootstrap interval over songs (paired: the same songs)."""
    n = int(a.song.max()) + 1
    d = _per_song(a, key, n) - _per_song(b, key, n)
    rng = np.random.default_rng(seed)
    bs = d[rng.integers(0, n, (boots, n))].mean(1)
    return {"diff": float(d.mean()), "ci": [float(np.percentile(bs, q)) for q in (2.5, 97.5)]}


# --------------------------------------------------------------------------------------------- the benchmark
@dataclass
class MusicBenchmarkOptions:
    """``seconds``: dance length; ``k``: samples per song; ``guidance``: the model rows' scales; ``steps``:
    respaced sampling steps; ``reference``: size of FID's reference set; ``real_root``: the shared songs
    (None: skipped); ``real_start``: where their crops begin (s); ``real_trim_db``: see :func:`shared_songs`."""

    seconds: float = 8.0
    k: int = 4
    guidance: tuple[float, ...] = (1.0, 2.5)
    steps: int | None = 20
    reference: int = 48
    real_root: str | None = None
    real_start: float = 10.0
    #: the real songs' leading and trailing silence cut at this many dB below their loudest frame (None: kept)
    real_trim_db: float | None = 60.0
    #: the beats the real songs' dances are scored against (:attr:`Song.reference_beats`)
    real_beats: str = "trimmed"
    seed: int = 0
    boots: int = 1000
    #: the held-out synthetic songs' styles (procedural.MUSIC_STYLES), one group each: "synthetic" for the
    #: click tracks, "synthetic band" for the band
    synthetic_music: tuple[str, ...] = ("clicks",)
    #: also each model row and the unconditioned row beat-refined (:mod:`mofusion.tasks.beats`), as rows of
    #: their own beside the model's own (None: not)
    beat_refine: BeatRefineConfig | None = None
    #: the synthetic songs' features start the beat tracker at their tempo (:class:`Song`); False: at
    #: librosa's estimate, as for a song of unknown tempo (the phase check on the low band still applies)
    known_tempo: bool = True
    #: the dances' sampling window (s) and its in-painted overlap (:class:`DanceSampler`'s ``window``), chosen on
    #: validation songs (:data:`~mofusion.tasks.long.DANCE_WINDOW_S`); None or 0: one window for the whole dance
    window_s: float | None = DANCE_WINDOW_S
    overlap_s: float = DANCE_OVERLAP_S
    #: also each model row and the unconditioned row with every dance the best of this many samples on its
    #: song's tracked beats (:func:`~mofusion.tasks.beats.select_on_beats`), as rows of their own, from the
    #: same sampling (the plain rows take each dance's first candidate), and with ``beat_refine`` the chosen
    #: dances refined too; 1: not
    best_of: int = 1

    def __post_init__(self):
        if self.real_beats not in REFERENCE_BEATS:
            raise ValueError(f"real_beats={self.real_beats!r}; valid: {list(REFERENCE_BEATS)}")
        if int(self.best_of) < 1:
            raise ValueError(f"best_of={self.best_of}: at least 1 sample a dance")


def benchmark_songs(opts: MusicBenchmarkOptions) -> dict[str, list[Song]]:
    """The benchmark's test songs by group: the held-out synthetic songs of each style, then (with
    ``opts.real_root``) the real songs, cropped, trimmed and scored as the options say."""
    groups = {synthetic_group(m): synthetic_songs(HELD_OUT_BPM, HELD_OUT_OFFSETS, opts.seconds, "synthetic", m,
                                                  known_tempo=opts.known_tempo)
              for m in opts.synthetic_music}
    if opts.real_root:
        groups["real"] = shared_songs(opts.real_root, opts.seconds, opts.real_start, opts.real_trim_db,
                                      reference_beats=opts.real_beats)
    return groups


def music_benchmark(ckpt, opts: MusicBenchmarkOptions, log: Callable[[str], None] = print) -> dict:
    """Every row on the held-out synthetic songs and (with ``real_root``) the shared real songs:
    ``{group: {"rows": {row: summary}, "diffs": {...}}}``, plus the wall time."""
    import time

    t0 = time.perf_counter()
    sampler = DanceSampler(ckpt, steps=opts.steps, best_of=opts.best_of)
    sampler.use_window(window_frames(opts.window_s, opts.overlap_s, sampler.fps))
    draws = module_tempos(sampler.module)
    check_held_out_tempos(draws, HELD_OUT_BPM, "held-out")
    groups = benchmark_songs(opts)
    reference = reference_dances(opts.reference, opts.seconds, sampler.fps)
    out: dict = {"options": {**opts.__dict__, "guidance": list(opts.guidance),
                             "beat_refine": None if opts.beat_refine is None else asdict(opts.beat_refine)},
                 "training_tempos": [list(d) for d in draws], "held_out_bpm": list(HELD_OUT_BPM)}
    for gname, songs in groups.items():
        beats = [s.beats() for s in songs]
        rows: dict[str, DanceScores] = {}
        if songs[0].true_beats is not None:  # synthetic songs have the generator's dances as ground truth
            rows["ground truth"] = score_dances(ground_truth(songs, opts.k, sampler.fps), beats)
        refine, moved = opts.beat_refine, {}
        # the rows' post-processes, one sampling for all: (tag, refinement, best of K)
        posts = [("", None, False)]
        if refine is not None:
            posts.append((f", {REFINED}", refine, False))
        if opts.best_of > 1:
            posts.append((f", {best_of_tag(opts.best_of)}", None, True))
            if refine is not None:  # the chosen dances retimed: refinement from a dance nearer the beats
                posts.append((f", {best_of_tag(opts.best_of)}, {REFINED}", refine, True))
        tags = [t for t, _, _ in posts]

        def sampled(name: str, shuffle: bool = False, **kw) -> None:
            # the row's dances, and the same dances refined to their own songs or chosen among candidates
            dances, disps = sampler.generate_variants(songs, opts.k, opts.seed, [r for _, r, _ in posts],
                                                      chosen=[c for _, _, c in posts], **kw)
            for (tag, r, _), d, disp in zip(posts, dances, disps):
                if r is not None:
                    moved[f"{name}{tag}"] = 100 * float(np.mean(disp))
                rows[f"{name}{tag}"] = score_dances(d, beats)
                if shuffle:
                    rows[f"{name}{tag}, shuffled music"] = score_dances(d, beats, shuffle_partners(songs),
                                                                        ends=[sg.seconds for sg in songs])
                    # a diagnostic beside it with no other song's tempo or length: the own song, random phase
                    rows[f"{name}{tag}, random phase"] = score_dances(d, beats, phase=True)

        sampled("unconditioned (w=0)", use_music=False)
        for w in opts.guidance:
            sampled(f"model w={w:g}", shuffle=True, guidance=w)
        # the control rows rescore the model row's dances (other beats, or shifted): their FID would be its own
        summary = {name: summarize_dances(s, None if name.endswith(CONTROLS) else reference, opts.boots, opts.seed)
                   for name, s in rows.items()}
        diffs = {}
        for w in opts.guidance:
            for tag in tags:
                m = rows[f"model w={w:g}{tag}"]
                for key in ("bas_kinematic", "bas_music"):
                    diffs[f"w={w:g}{tag} minus shuffled, {key}"] = paired_song_difference(
                        m, rows[f"model w={w:g}{tag}, shuffled music"], key, opts.boots, opts.seed)
                    diffs[f"w={w:g}{tag} minus random phase, {key}"] = paired_song_difference(
                        m, rows[f"model w={w:g}{tag}, random phase"], key, opts.boots, opts.seed)
                    diffs[f"w={w:g}{tag} minus unconditioned{tag}, {key}"] = paired_song_difference(
                        m, rows[f"unconditioned (w=0){tag}"], key, opts.boots, opts.seed)
                    if tag:  # model and post-process together, against the unconditioned model as sampled
                        diffs[f"w={w:g}{tag} minus unconditioned, {key}"] = paired_song_difference(
                            m, rows["unconditioned (w=0)"], key, opts.boots, opts.seed)
        out[gname] = {"songs": [s.name for s in songs], "rows": summary, "diffs": diffs}
        if moved:
            out[gname]["displacement_cm"] = moved
        if songs[0].true_beats is not None:
            out[gname]["tracker"] = tracker_scores(songs, sampler.fps)
        log(f"{gname}: {len(songs)} songs x {opts.k} samples scored ({time.perf_counter() - t0:.0f} s so far)")
    out["wall_s"] = time.perf_counter() - t0
    return out


def song_groups(results: dict) -> list[str]:
    """The song groups of :func:`music_benchmark`'s results, synthetic ones first, then the real songs."""
    return [*(g for g in results if g.startswith("synthetic")), *(["real"] if "real" in results else [])]


def synthetic_group(music: str) -> str:
    """The result group of the held-out synthetic songs of style ``music``."""
    return "synthetic" if music == "clicks" else f"synthetic {music}"


def long_sequence_joins(ckpt, song: Song, window_seconds: float, overlap_seconds: float, k: int = 4,
                        steps: int | None = 20, seed: int = 0) -> dict:
    """In-painted windows against independent ones on one long song: the joint acceleration at the joins
    and inside the windows (m/s^2, at the model's rate), and the ratio (1 = no visible join)."""
    from mofusion.motion.features import decode
    from mofusion.tasks.long import join_discontinuity, joins, window_starts

    sampler = DanceSampler(ckpt, steps=steps)
    mod, fps = sampler.module, sampler.fps
    F = torch.from_numpy(np.repeat(song.features(fps)[None], k, 0))
    M = torch.ones(F.shape[:2], dtype=torch.bool)
    N, W, O = F.shape[1], int(round(window_seconds * fps)), int(round(overlap_seconds * fps))
    # each kind's seam: in-painted windows begin their own frames where the previous window ends (the
    # overlap before it is the previous window's, copied); an independent window overwrites from its start
    seams = {"inpainted": joins(N, W, O), "independent": window_starts(N, W, O)[1:]}
    out = {"song": song.name, "seconds": song.seconds, "window_s": window_seconds, "overlap_s": overlap_seconds,
           "joins": len(seams["inpainted"])}
    for name, indep in (("inpainted", False), ("independent", True)):
        at = seams[name]
        g = torch.Generator().manual_seed(seed)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=sampler.bf16):
            x = mod.sample_long(k, N, W, O, steps=steps, generator=g, music=(F, M), independent=indep)
        res = [join_discontinuity(decode(xi.double(), mod.skeleton, fps).positions().numpy(), fps, at)
               for xi in x.float()]
        a, b = float(np.mean([r[0] for r in res])), float(np.mean([r[1] for r in res]))
        out[name] = {"at_joins": a, "inside": b, "ratio": a / b}
    return out


def markdown(results: dict) -> str:
    """The tables of :func:`music_benchmark`."""
    lines = []
    if "training_tempos" in results:
        lines += [f"Held-out synthetic tempos: {tempos_text([(b, b) for b in results['held_out_bpm']])}; this "
                  f"checkpoint's training dances (with its parents'): "
                  f"{tempos_text([tuple(d) for d in results['training_tempos']])}.", ""]
    o = results["options"]
    sampled = (f"in {o['window_s']:g} s windows overlapping by {o['overlap_s']:g} s" if o.get("window_s")
               else "in one window")
    for gname in song_groups(results):
        g = results[gname]
        scored = ""
        if gname == "real":  # absent from tables before stop 49: those scored on the trimmed column
            scored = (", scored on librosa's beats without its end trim" if o.get("real_beats") == "untrimmed"
                      else ", scored on the beat column the model reads (librosa's, end-trimmed)")
        lines += [f"**{gname} songs** ({len(g['songs'])}: {', '.join(g['songs'])}); "
                  f"{o['k']} samples each, {o['seconds']:g} s, sampled {sampled}{scored}:", "",
                  "| row | BAS (kinematic) | BAS (music) | PFC | FID_k | FID_g | Div_k | Div_g |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- |"]
        for name, r in g["rows"].items():
            def ci(key):
                return f"{r[key]:.3f} [{r[key + '_ci'][0]:.3f}, {r[key + '_ci'][1]:.3f}]"
            def num(key):
                return f"{r[key]:.2f}" if key in r else "-"  # a control row: the model row's dances
            lines.append(f"| {name} | {ci('bas_kinematic')} | {ci('bas_music')} | {r['pfc']:.4f} | "
                         f"{num('fid_k')} | {num('fid_g')} | {num('div_k')} | {num('div_g')} |")
        lines.append("")
        for name, d in g["diffs"].items():
            lines.append(f"* {name}: {diff_text(d)}")
        for name, cm in g.get("displacement_cm", {}).items():
            lines.append(f"* {name}: joints moved {cm:.1f} cm on average by the refinement")
        if "tracker" in g:
            t = g["tracker"]
            lines.append(f"* the beat column the model reads (librosa's beats), scored as a dance's beats against the "
                         f"true beats: {t['bas_kinematic']:.3f} (kinematic) / {t['bas_music']:.3f} (music)")
        lines.append("")
    return "\n".join(lines)


def flat_metrics(results: dict) -> dict[str, float]:
    """``{group/row/metric: value}`` for the loggers: each song group's rows, its paired differences
    (``group/diffs/name/diff`` and ``.../ci_low``, ``.../ci_high``) and beat tracker, and the mixing's
    validation and test rows (``mixing/test/row/metric``, differences likewise)."""
    out = {}

    def rows(prefix: str, rs: dict) -> None:
        for row, r in rs.items():
            for k, v in r.items():
                if isinstance(v, float):
                    out[f"{prefix}/{row}/{k}"] = v
                elif isinstance(v, dict) and set(v) == {"diff", "ci"}:
                    diff(f"{prefix}/{row}/{k}", v)

    def diff(name: str, d: dict) -> None:
        out[f"{name}/diff"], out[f"{name}/ci_low"], out[f"{name}/ci_high"] = d["diff"], *d["ci"]

    for gname in song_groups(results):
        rows(gname, results[gname]["rows"])
        for name, d in results[gname].get("diffs", {}).items():
            diff(f"{gname}/diffs/{name}", d)
        for k, v in results[gname].get("tracker", {}).items():
            if isinstance(v, float):
                out[f"{gname}/beat tracker/{k}"] = v
    for split in ("validation", "test"):
        if split in results.get("mixing", {}):
            rows(f"mixing/{split}", results["mixing"][split]["rows"])
    return out


# --------------------------------------------------------------------------------------------- mixing
def mixing_prompts(contents: Sequence[str], styles: Sequence[str], shift: int = 0) -> list[tuple[str, str]]:
    """(sentence, content) per content, its style cycling through ``styles`` from ``shift`` (Bandai-Namco's
    sentence template, :func:`mofusion.data.sources.bandai.sentence`): the test prompts use shift 0, the
    validation prompts the style after it."""
    from mofusion.data.sources.bandai import sentence

    return [(sentence(c, styles[(i + shift) % len(styles)]), c) for i, c in enumerate(contents)]


@dataclass
class MixScores:
    """Per (prompt, song) pair: prompt and song indices, the recognised content, and both BAS variants of each
    pair's dance against every song's beats (``against[v][i, j]``: pair i's dance scored on song j's beats,
    :func:`bas_on`). The pair's own song's column is its matched score, its song's partner's
    (:func:`shuffle_partners`) its shuffled one."""

    prompt: np.ndarray
    song: np.ndarray
    content_ok: np.ndarray
    against: dict[str, np.ndarray]
    #: per variant, each pair's dance on its own song at a random phase (:func:`phase_chance`): (pairs,)
    chance: dict[str, np.ndarray]
    #: each song's shuffled partner (:func:`shuffle_partners`): (songs,)
    partner: np.ndarray

    @property
    def bas(self) -> dict[str, np.ndarray]:
        """Each pair's dance scored against its own song, per variant: (pairs,)."""
        return {v: a[np.arange(len(a)), self.song] for v, a in self.against.items()}

    @property
    def bas_shuffled(self) -> dict[str, np.ndarray]:
        """Each pair's dance scored against its song's partner's beats (the benchmark's shuffled music): (pairs,)."""
        return {v: a[np.arange(len(a)), self.partner[self.song]] for v, a in self.against.items()}

    @property
    def bas_others(self) -> dict[str, np.ndarray]:
        """Each pair's dance scored against every other song's beats, averaged: (pairs,). Its expectation is the
        shuffled score's over a random other song, without the draw of one song."""
        own = self.bas
        return {v: (a.sum(1) - own[v]) / (a.shape[1] - 1) for v, a in self.against.items()}


def _score_mix(samples: list[np.ndarray], pairs: list[tuple[int, int]], prompts, songs, recognizer,
               max_seconds: float) -> MixScores:
    if len(songs) < 2:
        raise ValueError("the mixing rows score against shuffled music: they need at least 2 songs")
    beats = [s.beats() for s in songs]
    n30 = int(np.floor(max_seconds * FPS + 1e-9)) + 1
    _, content, _ = recognizer([x[:n30] for x in samples])
    ok = np.array([content[i] == prompts[p][1] for i, (p, _) in enumerate(pairs)])
    against = {v: np.zeros((len(pairs), len(songs))) for v in ("kinematic", "music")}
    chance = {v: np.zeros(len(pairs)) for v in against}
    for i, (x, (_, own)) in enumerate(zip(samples, pairs)):
        kb = kinematic_beats(x, FPS)
        for j, (b, sg) in enumerate(zip(beats, songs)):
            for v, score in bas_on(x, b, sg.seconds, 0.1, kb).items():
                against[v][i, j] = score
        for v, score in phase_chance(x, beats[own], songs[own].seconds, 0.1, kb).items():
            chance[v][i] = score
    return MixScores(np.array([p for p, _ in pairs]), np.array([j for _, j in pairs]), ok, against, chance,
                     np.array(shuffle_partners(songs)))


def by_song(s: MixScores, names: Sequence[str]) -> dict:
    """One :func:`mixing_rows` row's scores per song (a diagnostic of the song-clustered intervals): pairs and
    content accuracy per song; per BAS variant the matched, shuffled and other-songs means per song, and the
    (dance's song x beats' song) matrix of mean scores. Lists follow ``names``."""
    def per(vals: np.ndarray) -> list:  # each song's mean over its pairs (rows of a matrix: per column too)
        return [np.asarray(vals[s.song == j], dtype=float).mean(0).tolist() for j in range(len(names))]

    out: dict = {"songs": list(names), "shuffled_against": [names[k] for k in s.partner],
                 "pairs": [int((s.song == j).sum()) for j in range(len(names))], "content_acc": per(s.content_ok)}
    matched, shuffled_, others = s.bas, s.bas_shuffled, s.bas_others
    for v, a in s.against.items():
        out.update({f"bas_{v}": per(matched[v]), f"bas_{v}_shuffled": per(shuffled_[v]),
                    f"bas_{v}_others": per(others[v]), f"bas_{v}_chance": per(s.chance[v]), f"against_{v}": per(a)})
    return out


def _boot(values: np.ndarray, cluster: np.ndarray, boots: int, seed: int) -> tuple[float, list[float]]:
    """Mean over clusters (each cluster's mean) with a cluster-bootstrap 95% interval."""
    ids = np.unique(cluster)
    per = np.array([values[cluster == c].mean() for c in ids])
    rng = np.random.default_rng(seed)
    bs = per[rng.integers(0, len(ids), (boots, len(ids)))].mean(1)
    return float(per.mean()), [float(np.percentile(bs, q)) for q in (2.5, 97.5)]


def mixing_rows(sampler: DanceSampler, recognizer, prompts: list[tuple[str, str]], songs: Sequence[Song],
                gammas: Sequence[float], seed: int = 0, boots: int = 1000, max_seconds: float = 5.12,
                coarse: str = "text", refine: BeatRefineConfig | None = None, best: bool = False,
                singles: dict | None = None) -> dict:
    """Text-only, music-only and alternating control (``coarse`` the coarse signal: "text" or "music") at each
    gamma on every
    (prompt, song) pair, one sample each: content recognition (clustered by prompt), BAS against the
    pair's song and against a shuffled one (clustered by song), and the bars' ratios and differences. Each row
    also has two diagnostics beside the shuffled control, ``matched_minus_others_*`` (every other song's beats,
    averaged) and ``matched_minus_chance_*`` (the own song's beats at a random phase, :func:`phase_chance`),
    and its scores per song (``by_song``, :func:`by_song`); the bars read neither.

    ``refine``: the music-only and alternating-control dances are beat-refined towards their songs
    (:mod:`mofusion.tasks.beats`); text-only, the bars' reference, is not, and a row more, "text only,
    beat-refined", shows what the retiming alone makes of it. ``best``: likewise each of those dances the best of
    the sampler's :attr:`~DanceSampler.best_of` candidates on its song's beats (before any refinement), and a
    row "text only, best of K" shows what the choice alone makes of the text-only dances. With the sampler's
    :attr:`~DanceSampler.fine_guidance` (the prompt's scale at the fine steps) set and unlike its guidance, a row
    "text only, w=W" gives the text-only dances at that scale, as sampled: the content the prompt alone reaches
    there (the bars' reference stays text-only at the sampler's own guidance).

    ``singles``: a dict shared by calls that differ only in the sampler's alternation settings
    (:attr:`~DanceSampler.fine_guidance`, :attr:`~DanceSampler.coarse_anchor`): the single-signal rows (text-only,
    music-only, and the text-only rows at a fine scale), which those settings do not touch, are sampled by the
    first call and reused by the others, keyed by everything that does make them (prompts, songs, seed, the
    sampler's guidance, steps and K, the post-processing)."""
    post = ", ".join([*([best_of_tag(sampler.best_of)] if best else []), *([REFINED] if refine is not None else [])])
    pairs = [(p, j) for p in range(len(prompts)) for j in range(len(songs))]
    pair_songs = [songs[j] for _, j in pairs]
    texts = [prompts[p][0] for p, _ in pairs]

    def score(dances) -> MixScores:
        return _score_mix([g[0] for g in dances], pairs, prompts, songs, recognizer, max_seconds)

    def run(**kw) -> MixScores:
        return score(sampler.generate(pair_songs, 1, seed, best=best, **kw))

    key = (tuple(prompts), tuple(s.name for s in songs), seed, max_seconds, sampler.guidance, sampler.steps,
           sampler.best_of, best, None if refine is None else repr(refine), id(recognizer))
    cache = {} if singles is None else singles.setdefault(key, {})

    def single(name: str, make) -> MixScores:
        if name not in cache:
            cache.update(make())
        return cache[name]

    def text_rows() -> dict:
        if not post:
            return {"text only": run(text=texts, use_music=False)}
        # the text-only dances as sampled (the bars' reference) and post-processed, from one sampling
        (plain, ref), _ = sampler.generate_variants(pair_songs, 1, seed, (None, refine), text=texts, use_music=False,
                                                    chosen=(False, best))
        return {"text only": score(plain), f"text only, {post}": score(ref)}

    scores = {"text only": single("text only", text_rows)}
    if post:
        scores[f"text only, {post}"] = single(f"text only, {post}", text_rows)
    wf = sampler.fine_guidance
    if wf is not None and wf != sampler.guidance:
        scores[fine_tag(wf)] = single(fine_tag(wf), lambda: {fine_tag(wf): score(sampler.generate(
            pair_songs, 1, seed, text=texts, use_music=False, guidance=wf))})
    scores["music only"] = single("music only", lambda: {"music only": run(refine=refine)})
    for g in gammas:
        scores[f"gamma={g:g}"] = run(text=texts, gamma=g, coarse=coarse, refine=refine)
    rows = {}
    text_acc = scores["text only"].content_ok.mean()
    music_bas = {v: scores["music only"].bas[v].mean() for v in ("kinematic", "music")}
    for name, s in scores.items():
        r: dict = {}
        r["content_acc"], r["content_acc_ci"] = _boot(s.content_ok.astype(float), s.prompt, boots, seed)
        for v in ("kinematic", "music"):
            r[f"bas_{v}"], r[f"bas_{v}_ci"] = _boot(s.bas[v], s.song, boots, seed)
            r[f"bas_{v}_shuffled"] = float(s.bas_shuffled[v].mean())
            r[f"matched_minus_shuffled_{v}"] = dict(zip(("diff", "ci"), _boot(s.bas[v] - s.bas_shuffled[v], s.song,
                                                                              boots, seed)))
            # a diagnostic beside the bar's shuffled control: every other song's beats, not the next one's alone
            r[f"matched_minus_others_{v}"] = dict(zip(("diff", "ci"), _boot(s.bas[v] - s.bas_others[v], s.song,
                                                                            boots, seed)))
            # and one with no other song in it: the own song's beats, the dance at a random phase
            r[f"matched_minus_chance_{v}"] = dict(zip(("diff", "ci"), _boot(s.bas[v] - s.chance[v], s.song,
                                                                            boots, seed)))
            r[f"minus_text_only_{v}"] = dict(zip(("diff", "ci"), _boot(s.bas[v] - scores["text only"].bas[v], s.song,
                                                                       boots, seed)))
            r[f"bas_{v}_of_music_only"] = float(s.bas[v].mean() / max(music_bas[v], 1e-9))
        r["content_of_text_only"] = float(s.content_ok.mean() / max(text_acc, 1e-9))
        r["by_song"] = by_song(s, [sg.name for sg in songs])
        rows[name] = r
    return {"pairs": len(pairs), "prompts": [p for p, _ in prompts], "songs": [s.name for s in songs], "rows": rows,
            "coarse": coarse, "beat_refine": None if refine is None else asdict(refine),
            "best_of": sampler.best_of if best else 1, "post": post, "guidance": sampler.guidance,
            "fine_guidance": wf, "coarse_anchor": sampler.coarse_anchor}


def fine_tag(w: float) -> str:
    """The name of :func:`mixing_rows`' row of text-only dances at the fine steps' guidance scale ``w``."""
    return f"text only, w={w:g}"


def mixing_failures(r: dict) -> list[str]:
    """The issue's bars that one gamma row misses, each with its value: content >= 70% of text-only's, both BAS
    variants >= 80% of music-only's, and both above text-only's and above shuffled (95% intervals excluding 0).
    A NaN misses its bar."""
    out = []
    if not r["content_of_text_only"] >= 0.7:
        out.append(f"content {r['content_of_text_only']:.0%} of text-only's (bar 70%)")
    for v in ("kinematic", "music"):
        if not r[f"bas_{v}_of_music_only"] >= 0.8:
            out.append(f"{v} BAS {r[f'bas_{v}_of_music_only']:.0%} of music-only's (bar 80%)")
    for v in ("kinematic", "music"):
        for key, what in (("minus_text_only", "above text-only"), ("matched_minus_shuffled", "matched above shuffled")):
            d = r[f"{key}_{v}"]
            if not d["ci"][0] > 0:
                out.append(f"{v} BAS {what}: {diff_text(d)}")
    return out


def mixing_passes(r: dict) -> bool:
    """Whether one gamma row meets every bar of :func:`mixing_failures`."""
    return not mixing_failures(r)


def judge_mixing(test: dict, gamma: float) -> list[str]:
    """The bars at the chosen ``gamma`` on :func:`mixing_rows`' test results: sets ``test["passes"]`` and, where
    the dances were beat-refined, ``test["refined_text_only_passes"]`` (the same bars for the refined text-only
    dances, which no mixing made: if they pass too, the retiming passes them, not the mixing); the lines to
    print."""
    missed = mixing_failures(test["rows"][f"gamma={gamma:g}"])
    test["passes"] = not missed
    lines = [f"At gamma = {gamma:g} the bars hold." if not missed else
             f"At gamma = {gamma:g} the bars do not all hold; missed: {'; '.join(missed)}."]
    post = test.get("post") or REFINED
    refined = test["rows"].get(f"text only, {post}")
    if refined is not None:
        what = "retiming" if post == REFINED else ("choice among samples" if REFINED not in post else
                                                   "choice and the retiming")
        name = "refined text-only dances" if post == REFINED else f"text-only dances ({post})"
        test["refined_text_only_passes"] = mixing_passes(refined)
        lines.append(f"The {name} meet the same bars: the {what} alone passes them, so this does "
                     "not show the mixing at work." if test["refined_text_only_passes"] else
                     f"The {name} miss the same bars.")
    wf = test.get("fine_guidance")
    at_wf = test["rows"].get(fine_tag(wf)) if wf is not None else None
    if at_wf is not None:
        r = test["rows"][f"gamma={gamma:g}"]
        share = r["content_acc"] / max(at_wf["content_acc"], 1e-9)
        lines.append(f"The prompt's steps were guided at w = {wf:g}: text-only dances at that scale are recognised "
                     f"{at_wf['content_acc']:.2f} of the time, and gamma = {gamma:g} keeps {share:.0%} of that "
                     f"({'at or above' if share >= 0.7 else 'under'} the 70% bar against this reference too).")
    return lines


def mixing_margin(r: dict) -> float:
    """A gamma row's worse margin over the two ratio bars: min(content / 0.7, the weaker BAS variant / 0.8)."""
    return min(r["content_of_text_only"] / 0.7, min(r[f"bas_{v}_of_music_only"] for v in ("kinematic", "music")) / 0.8)


def choose_gamma(rows: dict, gammas: Sequence[float]) -> float:
    """The gamma whose :func:`mixing_margin` is largest, on validation (ties: the first)."""
    return max(gammas, key=lambda g: mixing_margin(rows[f"gamma={g:g}"]))


def choose_mixing(validations: dict, gammas: Sequence[float]):
    """Of several :func:`mixing_rows` validation results, keyed by their alternation setting (the fine steps'
    guidance scale, or a (scale, anchor) pair), the (setting, gamma) whose :func:`mixing_margin` is largest
    (ties: the first setting, then the first gamma)."""
    best = {w: choose_gamma(v["rows"], gammas) for w, v in validations.items()}
    w = max(best, key=lambda k: mixing_margin(validations[k]["rows"][f"gamma={best[k]:g}"]))
    return w, best[w]


def margin_agreement(validations: dict, tests: dict, gammas: Sequence[float]) -> dict:
    """How far validation's ranking of the alternation cells carries to test: for every (setting, gamma) cell
    of :func:`mixing_rows` results on both (``validations`` and ``tests`` keyed alike by setting), the two
    :func:`mixing_margin` values; their Spearman rank correlation over the cells (None under 3 cells or with a
    constant side); the cell best on test; the chosen (validation-best, :func:`choose_mixing`) cell and its
    rank on test (1 = best)."""
    from scipy.stats import spearmanr

    cells = [(k, g) for k in tests for g in gammas]
    val = [mixing_margin(validations[k]["rows"][f"gamma={g:g}"]) for k, g in cells]
    test = [mixing_margin(tests[k]["rows"][f"gamma={g:g}"]) for k, g in cells]
    rho = None
    if len(cells) >= 3 and len(set(val)) > 1 and len(set(test)) > 1:
        rho = float(spearmanr(val, test).statistic)
    chosen = choose_mixing(validations, gammas)
    order = sorted(range(len(cells)), key=lambda i: -test[i])
    best = cells[order[0]]
    return {"cells": [{"setting": k, "gamma": g, "validation_margin": v, "test_margin": t}
                      for (k, g), v, t in zip(cells, val, test)],
            "spearman": rho, "test_best": {"setting": best[0], "gamma": best[1], "test_margin": test[order[0]]},
            "chosen": {"setting": chosen[0], "gamma": chosen[1]},
            "chosen_test_rank": (order.index(cells.index(chosen)) + 1) if chosen in cells else None}


def agreement_summary(agree: dict) -> str:
    """One sentence on :func:`margin_agreement`'s result (its settings as printable names)."""
    rho, best, chosen, n = agree["spearman"], agree["test_best"], agree["chosen"], len(agree["cells"])
    return (f"Spearman rank correlation of the validation and test margins over {n} cells: "
            + ("undefined" if rho is None else f"{rho:+.2f}") + f". Best on test: {best['setting']}, gamma "
            f"{best['gamma']:g} (margin {best['test_margin']:.2f}); validation's choice, {chosen['setting']}, gamma "
            f"{chosen['gamma']:g}, ranks {agree['chosen_test_rank']} of {n} on test.")


def mixing_markdown(res: dict) -> str:
    lines = [f"{res['pairs']} (prompt, song) pairs, one sample each; songs: {', '.join(res['songs'])}", "",
             "| row | content acc | of text-only | BAS kin | of music-only | BAS music | of music-only | "
             "kin minus text-only | kin matched minus shuffled | music minus text-only | music matched minus shuffled |",
             "| --- |" + " --- |" * 10]
    for name, r in res["rows"].items():
        def ci(k):
            return f"{r[k]:.3f} [{r[k + '_ci'][0]:.3f}, {r[k + '_ci'][1]:.3f}]"

        def d(k):
            return diff_text(r[k])
        lines.append(f"| {name} | {ci('content_acc')} | {r['content_of_text_only']:.0%} | {ci('bas_kinematic')} | "
                     f"{r['bas_kinematic_of_music_only']:.0%} | {ci('bas_music')} | {r['bas_music_of_music_only']:.0%} | "
                     f"{d('minus_text_only_kinematic')} | {d('matched_minus_shuffled_kinematic')} | "
                     f"{d('minus_text_only_music')} | {d('matched_minus_shuffled_music')} |")
    return "\n".join(lines)


def by_song_markdown(rows: dict, names: Sequence[str]) -> str:
    """Per-song tables of :func:`mixing_rows` rows (``names``: which rows): for each row and song the content
    accuracy, then per BAS variant the matched score, the shuffled one (against its partner song, the bar's
    control), the mean against every other song, and the own song at a random phase (:func:`phase_chance`);
    then each row's kinematic (dance's song x beats' song) matrix. A diagnostic: with few songs, one song moves
    a song-clustered interval."""
    kinds = ("", "_shuffled", "_others", "_chance")
    lines = ["| row | song | pairs | content | kin matched | kin shuffled | kin other songs | kin random phase | "
             "music matched | music shuffled | music other songs | music random phase |",
             "| --- |" + " --- |" * 11]
    for name in names:
        b = rows[name]["by_song"]
        for j, song in enumerate(b["songs"]):
            lines.append(f"| {name} | {song} | {b['pairs'][j]} | {b['content_acc'][j]:.2f} | "
                         + " | ".join(f"{b[f'bas_{v}{k}'][j]:.3f}" for v in ("kinematic", "music") for k in kinds)
                         + " |")
    for name in names:
        b = rows[name]["by_song"]
        lines += ["", f"{name}: kinematic BAS, the dance's song (row) scored on each song's beats (column); "
                  "the diagonal is matched; shuffled pairs each row with "
                  + ", ".join(f"{own} -> {other}" for own, other in zip(b["songs"], b["shuffled_against"])) + ":", "",
                  "| dance \\ beats | " + " | ".join(b["songs"]) + " |", "| --- |" + " --- |" * len(b["songs"])]
        for song, vals in zip(b["songs"], b["against_kinematic"]):
            lines.append(f"| {song} | " + " | ".join(f"{x:.3f}" for x in vals) + " |")
    return "\n".join(lines)
