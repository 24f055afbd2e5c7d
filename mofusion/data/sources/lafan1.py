"""Ubisoft LaFAN1: BVH at 30 fps, centimetres, Y up, files ``<action><take>_subject<k>.bvh``.

The split is by subject (the in-betweening benchmark's protocol): subjects 1-4
train, subject 5 test. There is no text.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import List

from dataclasses import field

from mofusion.data.source import Clip, DataError, Item, MotionSource, SourceConfig, register
from mofusion.formats.bvh_motion import load_bvh

NAME = re.compile(r"^(?P<action>[A-Za-z]+)(?P<take>\d*)_subject(?P<subject>\d+)$")


@dataclass
class Lafan1Config(SourceConfig):
    """LaFAN1 options: which subjects are the test set."""

    test_subjects: List[int] = field(default_factory=lambda: [5])


@register
class Lafan1Source(MotionSource):
    name = "lafan1"
    config_class = Lafan1Config
    folder = "lafan1"
    convention = "lafan1"
    benchmark_facing = "lafan1"  # the protocol's reference rule: the root's local +Y axis

    def items(self) -> list[Item]:
        _, files = self.find_files("*.bvh", "LaFAN1's <action><take>_subject<k>.bvh files")
        return self.limit([Item(f.stem, (str(f),), str(f)) for f in files])

    def load(self, item: Item) -> Clip:
        path = Path(item.data)
        m = NAME.match(path.stem)
        if m is None:
            raise DataError(f"{path}: LaFAN1 names are <action><take>_subject<k>.bvh")
        subject = int(m["subject"])
        motion = load_bvh(path, unit=self.cfg.unit or "cm")
        split = "test" if subject in self.cfg.test_subjects else "train"
        labels = {"action": m["action"], "subject": str(subject)}
        return Clip(item.id, motion, labels=labels, split=split)
