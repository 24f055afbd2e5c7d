"""Any folder of BVH files, searched recursively.

Labels, all optional, per clip ``path/to/clip.bvh``:

* ``path/to/clip.txt``: one sentence per line;
* ``path/to/clip.json``: ``{"text": "..." or [...], "labels": {...}}`` (other keys become labels);
* one CSV for the folder (``labels_csv``), with a header holding ``file`` (path relative to
  the root, or stem) and ``text`` columns; other columns become labels.

Files with another extension are counted and reported as skipped, never read as BVH.
The skeleton is mapped to the canonical one through the alias tables (``aliases``, ``convention``).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from mofusion.data.source import Clip, DataError, Item, MotionSource, SourceConfig, register
from mofusion.formats.bvh_motion import load_bvh

#: sidecar and note files that sit beside clips and are not clips
SIDECAR_SUFFIXES = {".txt", ".json", ".csv", ".md", ".yml", ".yaml"}
#: notes that sit in data folders (any extension, any case); neither clips nor skipped clips
NOTE_STEMS = {"license", "licence", "readme", "copying", "notice", "authors", "changelog", "citation"}
BVH_SUFFIXES = (".bvh", ".bvh.gz")


@dataclass
class BvhFolderConfig(SourceConfig):
    """Options of a BVH folder. ``convention`` forces an alias table (e.g. "cmu"); ``fps`` overrides
    the file's Frame Time when it is wrong; ``labels_csv`` is relative to the root or absolute."""

    labels_csv: Optional[str] = None
    convention: Optional[str] = None
    collapse_root: Optional[bool] = None


def is_bvh(path: Path) -> bool:
    return path.name.lower().endswith(BVH_SUFFIXES)


@register
class BvhFolderSource(MotionSource):
    name = "bvh_folder"
    config_class = BvhFolderConfig
    folder = "cmu-xia"

    def aliases(self):
        tables = super().aliases()
        conv = self.cfg.convention
        if conv:
            if conv not in tables:
                raise DataError(f"{self.name}: unknown convention {conv!r}; valid: {sorted(tables)}")
            return {conv: tables[conv]}
        return tables

    def _csv_labels(self) -> dict[str, dict]:
        if not self.cfg.labels_csv:
            return {}
        path = Path(self.cfg.labels_csv)
        if not path.is_absolute():
            path = self.root / path
        try:
            with open(path, newline="") as f:
                rows = list(csv.DictReader(f))
        except OSError as e:
            raise DataError(f"{path}: cannot read the labels CSV: {e}") from e
        if rows and not {"file", "text"} <= set(rows[0]):
            raise DataError(f"{path}: the labels CSV needs 'file' and 'text' columns; it has {list(rows[0])}")
        out: dict[str, dict] = {}
        for line, r in enumerate(rows, start=2):
            key = (r.get("file") or "").strip()
            if not key:
                raise DataError(f"{path}:{line}: empty 'file'")
            entry = out.setdefault(key, {"texts": [], "labels": {}})
            if r.get("text"):
                entry["texts"].append(r["text"].strip())
            entry["labels"].update({k: v for k, v in r.items() if k not in ("file", "text") and v})
        return out

    def items(self) -> list[Item]:
        root = self.require_root("a folder of .bvh files (searched recursively)")
        csv_labels = self._csv_labels()
        files = sorted(p for p in root.rglob("*") if p.is_file() and p.suffix.lower() not in SIDECAR_SUFFIXES
                       and not p.name.startswith(".") and p.name.split(".")[0].lower() not in NOTE_STEMS)
        if not any(is_bvh(p) for p in files):
            raise DataError(f"{self.name}: no .bvh files under {root}; expected a folder of .bvh files "
                            "(searched recursively), with optional .txt/.json sidecars")
        out = []
        for p in files:
            rel = p.relative_to(root).as_posix()
            stem = rel[: -len(".gz")] if rel.endswith(".gz") else rel
            stem = stem.rsplit(".", 1)[0]
            sides = tuple(str(s) for s in (root / f"{stem}.txt", root / f"{stem}.json") if s.exists())
            lab = csv_labels.get(rel) or csv_labels.get(stem) or csv_labels.get(Path(stem).name)
            out.append(Item(stem, (str(p),) + sides, (str(p), lab)))
        return self.limit(out)

    def load(self, item: Item) -> Clip:
        path, csv_entry = item.data
        path = Path(path)
        if not is_bvh(path):
            raise DataError(f"{path}: not a BVH file (extension {''.join(path.suffixes) or 'none'})")
        texts: list[str] = []
        labels: dict[str, str] = {}
        base = path.with_name(path.name[: -len(".gz")] if path.name.endswith(".gz") else path.name).with_suffix("")
        txt, js = base.with_suffix(".txt"), base.with_suffix(".json")
        if txt.exists():
            texts += [line.strip() for line in txt.read_text().splitlines() if line.strip()]
        if js.exists():
            try:
                meta = json.loads(js.read_text())
            except ValueError as e:
                raise DataError(f"{js}: bad JSON sidecar: {e}") from e
            t = meta.pop("text", [])
            texts += [t] if isinstance(t, str) else list(t)
            labels.update({k: str(v) for k, v in meta.pop("labels", {}).items()})
            labels.update({k: str(v) for k, v in meta.items()})
        if csv_entry:
            texts += csv_entry["texts"]
            labels.update(csv_entry["labels"])
        motion = load_bvh(path, unit=self.cfg.unit, collapse_root=self.cfg.collapse_root)
        return Clip(item.id, motion, texts=tuple(texts), labels=labels)
