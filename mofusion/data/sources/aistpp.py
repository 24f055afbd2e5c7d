"""AIST++ dance: SMPL motion ``.pkl`` at 60 fps (``smpl_poses`` (N, 72), ``smpl_trans`` (N, 3),
``smpl_scaling`` (1,)), Y up, plus the music each clip's name points to.

Layout: ``<root>/motions/<name>.pkl`` (or ``*.pkl`` anywhere under root) and the
music in ``music_root`` (default ``<root>/wav``). A name such as
``gBR_sBM_cAll_d04_mBR0_ch01`` names its music in the 5th field (``mBR0``), read
from ``mBR0.wav`` (or .ogg, .mp3, .flac). Translations are divided by
``smpl_scaling``; FK runs on the canonical skeleton as for AMASS.
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from mofusion.data.source import Clip, DataError, Item, MotionSource, SourceConfig, register
from mofusion.data.sources.amass import smpl_motion

AUDIO_SUFFIXES = (".wav", ".ogg", ".mp3", ".flac")


@dataclass
class AistppConfig(SourceConfig):
    """AIST++ options: ``music_root`` (default ``<root>/wav``), ``fps`` of the motion files."""

    music_root: Optional[str] = None
    fps: float = 60.0


def music_id(name: str) -> str:
    parts = name.split("_")
    if len(parts) < 5 or not parts[4].startswith("m"):
        raise DataError(f"AIST++ clip {name!r}: expected <genre>_<situation>_<camera>_<dancer>_<music>_<choreo>")
    return parts[4]


#: AIST++'s music genres at 80-170 bpm in steps of 10 (the music name's digit), and house at 110-135 in 5s
_TEMPO_TENS = ("mBR", "mPO", "mLO", "mMH", "mLH", "mWA", "mKR", "mJS", "mJB")


def music_tempo(mid: str) -> float | None:
    """The tempo (bpm) an AIST++ music name encodes, as the reference extraction reads it (AIST++ API /
    FACT ``_get_tempo``, reused by Bailando and EDGE): ``mBR0`` is 80 bpm, ``mBR9`` 170; house, ``mHO0``
    to ``mHO5``, 110 to 135. Its beat tracker starts there (:func:`mofusion.formats.music.music_features`).
    None for a name outside that scheme (a user's own music): its tracker starts at librosa's estimate."""
    if len(mid) != 4 or not mid[3].isdigit():
        return None
    if mid[:3] in _TEMPO_TENS:
        return float(int(mid[3]) * 10 + 80)
    if mid[:3] == "mHO":
        return float(int(mid[3]) * 5 + 110)
    return None


@register
class AistppSource(MotionSource):
    name = "aistpp"
    config_class = AistppConfig
    folder = "aistpp"
    convention = "smpl"

    @property
    def music_root(self) -> Path:
        return Path(self.cfg.music_root) if self.cfg.music_root else self.root / "wav"

    def _music(self, name: str) -> Path:
        mid = music_id(name)
        for s in AUDIO_SUFFIXES:
            p = self.music_root / f"{mid}{s}"
            if p.exists():
                return p
        raise DataError(f"AIST++ clip {name!r}: no music {mid}{{{','.join(AUDIO_SUFFIXES)}}} in {self.music_root}")

    def items(self) -> list[Item]:
        _, files = self.find_files("*.pkl", "motions/<name>.pkl and wav/<music>.wav")
        out = []
        for f in files:
            try:
                music = (str(self._music(f.stem)),)
            except DataError:
                music = ()  # reported when the clip loads
            out.append(Item(f.stem, (str(f),) + music, str(f)))
        return self.limit(out)

    def load(self, item: Item) -> Clip:
        path = Path(item.data)
        try:
            with open(path, "rb") as f:
                d = pickle.load(f)
            poses, trans = np.asarray(d["smpl_poses"]), np.asarray(d["smpl_trans"])
            scale = float(np.asarray(d.get("smpl_scaling", [1.0])).reshape(-1)[0])
        except (OSError, pickle.UnpicklingError, EOFError, KeyError, TypeError, ValueError) as e:
            raise DataError(f"{path}: cannot read AIST++ motion ({type(e).__name__}: {e})") from e
        if poses.ndim != 2 or poses.shape[1] < 66 or trans.shape != (poses.shape[0], 3):
            raise DataError(f"{path}: smpl_poses {poses.shape} / smpl_trans {trans.shape}: expected (N, 72) and (N, 3)")
        music = self._music(item.id)
        motion = smpl_motion(poses, trans / scale, self.cfg.fps, up="y", name=item.id)
        labels = {"genre": item.id.split("_")[0], "music": music_id(item.id)}
        return Clip(item.id, motion, labels=labels, music=str(music), music_bpm=music_tempo(music_id(item.id)))
