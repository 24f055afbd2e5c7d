"""Splits (whole clips, never windows) and exclusion lists.

A split file, ``conf/splits/<name>.yaml`` or any path, maps ``test`` and ``val``
to shell globs on clip ids (test is checked first); the rest is ``train``. A
source may decide a clip's split itself (KIT's split files, LaFAN1's subjects);
that wins over the file.
"""

from __future__ import annotations

import fnmatch
import hashlib
from pathlib import Path

from omegaconf import OmegaConf

from mofusion.data.source import DataError, source_class, source_names
from mofusion.data.config import conf_dir

SPLITS = ("train", "val", "test")


def load_split_file(name_or_path: str) -> dict[str, list[str]]:
    p = Path(name_or_path)
    if not p.suffix:
        p = conf_dir() / "splits" / f"{name_or_path}.yaml"
    if not p.exists():
        raise DataError(f"split file {p} does not exist")
    d = OmegaConf.to_container(OmegaConf.load(p))
    if not isinstance(d, dict) or set(d) - {"test", "val", "train"}:
        raise DataError(f"{p}: a split file maps test / val (/ train) to lists of globs; got keys {list(d or {})}")
    return {k: [str(x) for x in (d.get(k) or [])] for k in ("test", "val", "train")}


def assign_split(clip_id: str, source_split: str | None, rules: dict[str, list[str]] | None) -> str:
    if source_split is not None:
        if source_split not in SPLITS:
            raise DataError(f"clip {clip_id!r}: split {source_split!r} is not one of {SPLITS}")
        return source_split
    if rules:
        for s in ("test", "val"):
            if any(fnmatch.fnmatchcase(clip_id, g) for g in rules[s]):
                return s
    return "train"


def hash_fraction(text: str) -> float:
    """A stable number in [0, 1) from a string (for hash-based hold-outs)."""
    return int(hashlib.sha1(text.encode()).hexdigest()[:8], 16) / 2**32


def resolve_exclusions(entries: list[str], annotations: str | None, sources: list[str]) -> set[str]:
    """Global keys to keep out of training from ``<source>:<id>`` and ``<source>:@<split>`` entries.

    ``<source>:@<split>`` is resolved by that source's ``split_reference_keys`` (KIT-ML's split files,
    which also name the same motions in AMASS), only when one of ``sources`` (the corpora in the mix)
    can hold such clips (its ``split_references_from``); otherwise they cannot match.
    """
    out: set[str] = set()
    for e in entries:
        if ":" not in e:
            raise DataError(f"exclude entry {e!r}: expected <source>:<clip id> or <source>:@<split>")
        src, what = e.split(":", 1)
        if not what.startswith("@"):
            out.add(e)
            continue
        if src not in source_names():
            raise DataError(f"exclude entry {e!r}: unknown source {src!r}; valid: {source_names()}")
        keys = source_class(src).split_reference_keys  # refuses sources without split files
        if any(src in source_class(n).split_references_from for n in sources):
            out |= keys(what[1:], annotations)
        elif not source_class(src).split_references_from:
            keys(what[1:], annotations)
    return out
