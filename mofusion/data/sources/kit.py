"""KIT Motion-Language: MMM XML motions at 100 Hz (Z up, millimetres) with crowd-sourced sentences.

Layout under ``root``: ``<id>_mmm.xml`` motion files (searched recursively) and the
MMM reference model (``mmm_model.xml`` or ``mmm.xml``, or ``model=``). Sentences
and splits come from the TMR-style annotations folder (``annotations=``, default
``<data root>/kit-ml/annotations``): ``annotations.json`` maps each id to its AMASS
path, duration and sentences; ``splits/{train,val,test}.txt`` list ids. The
original release's ``<id>_annotations.json`` (a JSON list of sentences) beside a
motion is read too. Each clip carries the key ``amass:<path>``, so excluding a
KIT id also excludes the same motion when it comes from AMASS.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Optional

from mofusion.data.source import Clip, DataError, Item, MotionSource, SourceConfig, default_data_root, register
from mofusion.formats.mmm import mmm_motion, read_mmm_model, read_mmm_motion

SPLITS = ("train", "val", "test")


@dataclass
class KitConfig(SourceConfig):
    """KIT-ML options: ``annotations`` folder (annotations.json + splits/), MMM ``model`` file."""

    annotations: Optional[str] = None
    model: Optional[str] = None


def annotations_dir(path: str | None) -> Path:
    return Path(path) if path else default_data_root() / "kit-ml" / "annotations"


def load_annotations(folder: Path) -> dict:
    path = folder / "annotations.json"
    try:
        return json.loads(path.read_text())
    except OSError as e:
        raise DataError(f"{path}: cannot read KIT-ML annotations: {e}") from e
    except ValueError as e:
        raise DataError(f"{path}: bad JSON: {e}") from e


def load_splits(folder: Path) -> dict[str, set[str]]:
    """{split: ids} from ``splits/<split>.txt`` (missing files give empty sets)."""
    out = {}
    for s in SPLITS:
        f = folder / "splits" / f"{s}.txt"
        out[s] = set(f.read_text().split()) if f.exists() else set()
    return out


@register
class KitSource(MotionSource):
    name = "kit"
    config_class = KitConfig
    folder = "kit-ml/mmm-sample"
    convention = "kit"
    split_references_from = ("kit",)

    @classmethod
    def split_reference_keys(cls, split: str, annotations: str | None) -> set[str]:
        """``kit:@<split>``: KIT-ML's split file, as ``kit:<id>`` and, through ``annotations.json``,
        ``amass:<path>`` (the same motion in AMASS)."""
        folder = annotations_dir(annotations)
        splits = load_splits(folder)
        if split not in splits or not splits[split]:
            raise DataError(f"exclude entry 'kit:@{split}': no KIT split {split!r} in {folder / 'splits'}")
        ann = load_annotations(folder)
        out = set()
        for kid in splits[split]:
            out.add(f"kit:{kid}")
            if kid in ann and "path" in ann[kid]:
                out.add(f"amass:{ann[kid]['path']}")
        return out

    @cached_property
    def _annotations(self) -> tuple[dict, dict[str, set[str]]]:
        folder = annotations_dir(self.cfg.annotations)
        return load_annotations(folder), load_splits(folder)

    def _model_path(self) -> Path:
        if self.cfg.model:
            return Path(self.cfg.model)
        for name in ("mmm_model.xml", "mmm.xml"):
            if (self.root / name).exists():
                return self.root / name
        raise DataError(f"kit: no MMM model (mmm_model.xml or mmm.xml) in {self.root}; set data.kit.model=/path")

    @cached_property
    def _model(self):
        return read_mmm_model(self._model_path())

    def fingerprint(self) -> dict:
        folder = annotations_dir(self.cfg.annotations)
        files = [folder / "annotations.json", *(folder / "splits" / f"{s}.txt" for s in SPLITS), self._model_path()]
        return {"files": [(str(f), f.stat().st_size, f.stat().st_mtime_ns) for f in files if f.exists()]}

    def items(self) -> list[Item]:
        _, files = self.find_files("*_mmm.xml", "<id>_mmm.xml motions and the MMM model")
        out = []
        for f in files:
            kid = f.name[: -len("_mmm.xml")]
            side = f.with_name(f"{kid}_annotations.json")
            out.append(Item(kid, (str(f),) + ((str(side),) if side.exists() else ()), str(f)))
        return self.limit(out)

    def load(self, item: Item) -> Clip:
        path = Path(item.data)
        ann, splits = self._annotations
        entry = ann.get(item.id, {})
        texts = [a["text"] for a in entry.get("annotations", [])]
        side = path.with_name(f"{item.id}_annotations.json")
        if side.exists():
            try:
                texts += [t for t in json.loads(side.read_text()) if t not in texts]
            except ValueError as e:
                raise DataError(f"{side}: bad JSON: {e}") from e
        motion = mmm_motion(self._model, read_mmm_motion(path), name=item.id)
        split = next((s for s in SPLITS if item.id in splits[s]), None)
        keys = (f"amass:{entry['path']}",) if "path" in entry else ()
        labels = {"amass_path": entry.get("path", "")}
        return Clip(item.id, motion, texts=tuple(texts), labels=labels, keys=keys, split=split)
