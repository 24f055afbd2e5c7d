"""Motion sources and their registry.

A *source* lists the clips of one dataset (:meth:`MotionSource.items`, cheap:
paths and ids) and loads one (:meth:`MotionSource.load`) as a :class:`Clip` on
its native skeleton, with its frame rate, id and optional conditions. The
prepared-corpus cache (:mod:`mofusion.data.cache`) turns a source into float32
features once; training reads only the cache.

Registry: the source named ``foo`` lives in ``mofusion/data/sources/foo.py``,
its defaults in ``conf/data/foo.yaml``, and its options in the dataclass the
module registers with :func:`register`. Variants (skeleton, fps) are options of
the data module, never new names.
"""

from __future__ import annotations

import importlib
import os
import pkgutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Optional

import numpy as np

from mofusion.errors import DataError
from mofusion.skeleton.motion import Motion
from mofusion.skeleton.aliases import DEFAULT_ALIASES, load_aliases


# ----------------------------------------------------------------------------- payloads
@dataclass(eq=False)
class Clip:
    """One clip of a source, on its native skeleton.

    Attributes:
        id: unique within the source (file stem or dataset id), e.g. ``dataset-2_walk_active_006``.
        motion: the :class:`Motion` (any fps, any unit).
        texts: sentences describing it (empty when none).
        labels: raw labels, e.g. ``{"content": "walk", "style": "happy"}``.
        music: an audio file path, or None.
        music_waveform: (S,) float32 audio instead of a file (the built-in corpus, a ``music_folder``
            segment), with ``music_sr``.
        music_offset: seconds into the audio where frame 0 sits.
        music_bpm: the music's known tempo (beats per minute: AIST++'s music names, the built-in corpus's
            songs), where its beat tracker starts (:func:`mofusion.formats.music.music_features`); None when
            unknown.
        keys: extra global keys for exclusion lists, e.g. ``("amass:KIT/4/WalkingStraightForward01_poses",)``.
        split: "train" / "val" / "test" when the source itself decides (KIT's split files,
            LaFAN1's subjects); None to leave it to the split file.
    """

    id: str
    motion: Motion
    texts: tuple[str, ...] = ()
    labels: dict[str, str] = field(default_factory=dict)
    music: str | None = None
    music_waveform: np.ndarray | None = None
    music_sr: int = 0
    music_offset: float = 0.0
    music_bpm: float | None = None
    keys: tuple[str, ...] = ()
    split: str | None = None


@dataclass(frozen=True)
class Item:
    """A clip before loading: its id, the files it reads (for the cache key) and source-specific data."""

    id: str
    files: tuple[str, ...] = ()
    data: Any = None


# ----------------------------------------------------------------------------- configs
@dataclass
class SourceConfig:
    """Options every source has.

    Attributes:
        root: the dataset folder; None picks ``<data root>/<default folder>``,
            where the data root is ``$MOFUSION_DATA`` (or ``$MOFUSION_SHARED_DATA``), else
            ``../shared/data`` beside the checkout.
        weight: relative sampling weight when sources are mixed.
        split: a split file, ``conf/splits/<name>.yaml`` or a path; None when the source decides or has none.
        aliases: a YAML file of extra joint-name conventions (see :func:`mofusion.skeleton.aliases.load_aliases`).
        unit: the file unit (m, cm, mm, inch, cmu) when it cannot be guessed; None to guess.
        max_clips: read only the first N items (quick runs); None for all.
    """

    root: Optional[str] = None
    weight: float = 1.0
    split: Optional[str] = None
    aliases: Optional[str] = None
    unit: Optional[str] = None
    max_clips: Optional[int] = None


class MotionSource:
    """Base class: subclasses set ``name``, ``config_class``, ``folder`` and implement ``items`` and ``load``."""

    name: ClassVar[str] = ""
    config_class: ClassVar[type] = SourceConfig
    #: default folder under the data root
    folder: ClassVar[str] = ""
    #: alias convention to try first (None: the best-matching one)
    convention: ClassVar[str | None] = None
    #: sources whose ``<source>:@<split>`` entries in ``data.exclude`` can name this source's clips
    #: (itself where it has split files; AMASS holds KIT-ML's motions)
    split_references_from: ClassVar[tuple[str, ...]] = ()
    #: the in-betweening benchmark's facing rule for this source's windows: "skeleton" (hips and
    #: shoulders, :meth:`Skeleton.forward`) or "lafan1" (the reference code's root +Y axis)
    benchmark_facing: ClassVar[str] = "skeleton"

    def __init__(self, cfg: SourceConfig):
        self.cfg = cfg

    @classmethod
    def split_reference_keys(cls, split: str, annotations: str | None) -> set[str]:
        """The global keys ``<name>:@<split>`` in ``data.exclude`` stands for (``annotations``: the
        folder of the source's split files, ``data.kit_annotations``). A source without split files refuses."""
        raise DataError(f"exclude entry '{cls.name}:@{split}': source {cls.name!r} has no split files to refer to")

    def exclusion_warning(self, clip_ids: list[str], matched: set[str], entries: list[str]) -> str | None:
        """A warning when ``data.exclude`` names this source's clips through split references but none
        matched (ids in another layout than the references expect); None when all is well."""
        return None

    @property
    def root(self) -> Path:
        if self.cfg.root:
            return Path(os.path.expanduser(str(self.cfg.root)))
        return default_data_root() / self.folder

    def require_root(self, expected: str) -> Path:
        """The root folder, or a :class:`DataError` naming it and the expected layout."""
        root = self.root
        if root.exists() and not root.is_dir():
            raise DataError(f"{self.name}: data.{self.name}.root={root} is a file; expected a folder holding {expected}")
        if not root.is_dir():
            raise DataError(f"{self.name}: data folder {root} does not exist; expected {expected} "
                            f"(set data.{self.name}.root=/path or $MOFUSION_DATA)")
        return root

    def find_files(self, pattern: str, expected: str, keep=None) -> tuple[Path, list[Path]]:
        """(root, sorted files under it matching ``pattern``, recursively, passing ``keep``), or a
        :class:`DataError` naming the folder and the ``expected`` layout when there are none."""
        root = self.require_root(expected)
        files = sorted(p for p in root.rglob(pattern) if keep is None or keep(p))
        if not files:
            raise DataError(f"{self.name}: no {pattern} files under {root}; expected {expected}")
        return root, files

    def items(self) -> list[Item]:
        raise NotImplementedError

    def load(self, item: Item) -> Clip:
        raise NotImplementedError

    def aliases(self) -> dict[str, dict[str, str]] | None:
        """Alias tables: the defaults plus the configured YAML, the source's convention first."""

        tables = dict(DEFAULT_ALIASES)
        if self.cfg.aliases:
            tables.update(load_aliases(self.cfg.aliases))
        if self.convention and self.convention in tables:
            return {self.convention: tables[self.convention]}
        return tables

    def fingerprint(self) -> dict:
        """Extra inputs of the cache key beyond the item files (e.g. an annotation file)."""
        return {}

    def limit(self, items: list[Item]) -> list[Item]:
        if self.cfg.max_clips is not None:
            return items[: int(self.cfg.max_clips)]
        return items


def default_data_root() -> Path:
    env = os.environ.get("MOFUSION_DATA") or os.environ.get("MOFUSION_SHARED_DATA")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2].parent / "shared" / "data"


# ----------------------------------------------------------------------------- registry
_REGISTRY: dict[str, type[MotionSource]] = {}


def register(cls: type[MotionSource]) -> type[MotionSource]:
    """Class decorator: register a source under ``cls.name`` (which must equal its module name)."""
    module = cls.__module__.rsplit(".", 1)[-1]
    if cls.name != module:
        raise DataError(f"source {cls.__name__}: name {cls.name!r} must equal its module name {module!r}")
    _REGISTRY[cls.name] = cls
    return cls


def source_names() -> list[str]:
    import mofusion.data.sources as pkg

    return sorted(m.name for m in pkgutil.iter_modules(pkg.__path__) if not m.name.startswith("_"))


def source_class(name: str) -> type[MotionSource]:
    if name not in _REGISTRY:
        if name not in source_names():
            raise DataError(f"unknown data source {name!r}; valid: {source_names()}")
        importlib.import_module(f"mofusion.data.sources.{name}")
    return _REGISTRY[name]
