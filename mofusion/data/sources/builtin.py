"""The built-in procedural corpus (:mod:`mofusion.data.procedural`): the default when no data is configured.

Clips are generated on the canonical skeleton at ``fps`` from ``(seed, index)``,
so the corpus needs no files and is identical on every machine; the cache key
covers the generator version and these options. Dance clips carry their
synthesised beat track, which the cache writes as WAV.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional

from mofusion.data import procedural
from mofusion.data.source import Clip, DataError, Item, MotionSource, SourceConfig, register


@dataclass
class BuiltinConfig(SourceConfig):
    """Built-in corpus options: how many clips, the seed, the generation rate, which kinds."""

    num_clips: int = 1400
    seed: int = 0
    fps: float = 30.0
    kinds: List[str] = field(default_factory=lambda: list(procedural.KINDS))
    #: the dances' music (procedural.CORPUS_MUSIC): a click-and-kick track, a randomised band ("band"), or
    #: either, drawn per dance ("mixed")
    music: str = "clicks"
    #: the dances' tempos (procedural.DANCE_TEMPOS): one of ``tempo_grid`` ("grid"), or uniform over the
    #: union of ``tempo_bands`` ("uniform")
    dance_tempo: str = "grid"
    #: the grid's tempos (bpm), read by dance_tempo=grid
    tempo_grid: List[float] = field(default_factory=lambda: [float(b) for b in procedural.TEMPO_GRID])
    #: the bands ([lo, hi] bpm, increasing, not overlapping), read by dance_tempo=uniform
    tempo_bands: List[List[float]] = field(default_factory=lambda: [list(b) for b in procedural.TEMPO_BANDS])
    #: every 10th round through the kinds is test, the next one validation (the source decides)
    split: Optional[str] = None


@register
class BuiltinSource(MotionSource):
    name = "builtin"
    config_class = BuiltinConfig
    folder = ""

    def fingerprint(self) -> dict:
        return {"generator": procedural.GENERATOR_VERSION}

    def items(self) -> list[Item]:
        bad = [k for k in self.cfg.kinds if k not in procedural.KINDS]
        if bad:
            raise DataError(f"builtin: unknown kinds {bad}; valid: {list(procedural.KINDS)}")
        if self.cfg.music not in procedural.CORPUS_MUSIC:
            raise DataError(f"builtin: music={self.cfg.music!r}; valid: {list(procedural.CORPUS_MUSIC)}")
        if self.cfg.dance_tempo not in procedural.DANCE_TEMPOS:
            raise DataError(f"builtin: dance_tempo={self.cfg.dance_tempo!r}; valid: {list(procedural.DANCE_TEMPOS)}")
        self._check_tempos()
        if self.cfg.num_clips < 1:
            raise DataError(f"builtin: num_clips must be >= 1, got {self.cfg.num_clips}")
        kinds = tuple(self.cfg.kinds)
        out = []
        for i in range(int(self.cfg.num_clips)):
            spec = procedural.clip_spec(i, int(self.cfg.seed), kinds, self.cfg.dance_tempo,
                                        tuple(self.cfg.tempo_grid), tuple(map(tuple, self.cfg.tempo_bands)))
            out.append(Item(f"{spec.kind}_{i:05d}", (), spec))
        return self.limit(out)

    def _check_tempos(self) -> None:
        """Each tempo option is read by one mode: setting the other mode's is an error, not a no-op."""
        c = self.cfg
        if c.dance_tempo == "grid" and [list(map(float, b)) for b in c.tempo_bands] != [list(b) for b in procedural.TEMPO_BANDS]:
            raise DataError("builtin: tempo_bands is read by dance_tempo=uniform; this source has dance_tempo=grid")
        if c.dance_tempo == "uniform" and [float(b) for b in c.tempo_grid] != [float(b) for b in procedural.TEMPO_GRID]:
            raise DataError("builtin: tempo_grid is read by dance_tempo=grid; this source has dance_tempo=uniform")
        if not c.tempo_grid or min(float(b) for b in c.tempo_grid) <= 0:
            raise DataError(f"builtin: tempo_grid={list(c.tempo_grid)}: give one or more tempos > 0 bpm")
        try:
            procedural.check_tempo_bands(c.tempo_bands)
        except ValueError as e:
            raise DataError(f"builtin: {e}") from None

    def tempo_draws(self) -> tuple[tuple[float, float], ...]:
        """The dances' tempos (bpm) as closed intervals (:func:`procedural.tempo_draws`)."""
        self._check_tempos()
        return procedural.tempo_draws(self.cfg.dance_tempo, tuple(self.cfg.tempo_grid),
                                      tuple(map(tuple, self.cfg.tempo_bands)))

    def load(self, item: Item) -> Clip:
        g = procedural.generate(item.data, fps=float(self.cfg.fps), music=self.cfg.music, seed=int(self.cfg.seed))
        rnd = (item.data.index // len(self.cfg.kinds)) % 10
        split = "test" if rnd == 0 else ("val" if rnd == 1 else "train")
        return Clip(item.id, g.motion, texts=(g.text,), labels=g.labels, music_waveform=g.audio,
                    music_sr=g.audio_sr if g.audio is not None else 0, split=split,
                    music_bpm=float(item.data.params["bpm"]) if g.audio is not None else None)
