"""Bandai-Namco Research motion datasets 1 and 2: BVH at 30 fps, centimetres, Y up.

Layout: ``<root>/dataset-{1,2}/data/<dataset>_<content>_<style>_<id>.bvh`` with a
``.json`` sidecar ``{"content": i, "style": j}`` indexing (0-based) the lines of
``<dataset>/cfg/content_label.txt`` and ``style_label.txt``. The labels become a
sentence ("a person waves the left hand in an elderly way"); with ``sentences=factored`` that
sentence, the content alone and the style alone; with ``sentences=styled`` that sentence and the style
alone; with ``sentences=phrased`` the content and the style as
two phrases that the text encoder encodes one by one ("a person waves the left hand | in an elderly
way", :data:`mofusion.nn.encoders.text.PHRASE_SEPARATOR`). The raw labels are kept in ``Clip.labels``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional

from mofusion.data.source import Clip, DataError, Item, MotionSource, SourceConfig, register
from mofusion.formats.bvh_motion import load_bvh

#: content label -> verb phrase (third person)
CONTENT_PHRASES = {
    "walk": "walks", "run": "runs", "dash": "dashes forward", "walk-back": "walks backwards",
    "walk-left": "walks to the left", "walk-right": "walks to the right", "bow": "bows",
    "bye": "waves goodbye", "byebye": "waves goodbye with both hands", "guide": "gestures to show the way",
    "respond": "responds with a gesture", "call": "calls someone over", "punch": "punches", "kick": "kicks",
    "slash": "slashes with a sword", "dance-long": "dances", "dance-short": "dances",
    "walk-turn-left": "walks and turns left", "walk-turn-right": "walks and turns right",
    "wave-both-hands": "waves both hands", "wave-left-hand": "waves the left hand",
    "wave-right-hand": "waves the right hand", "raise-up-both-hands": "raises both hands",
    "raise-up-left-hand": "raises the left hand", "raise-up-right-hand": "raises the right hand",
}  # fmt: skip
#: style label -> adverbial ("" for the neutral style)
STYLE_PHRASES = {
    "normal": "", "happy": "happily", "sad": "sadly", "angry": "angrily", "proud": "proudly",
    "not-confident": "without confidence", "masculinity": "in a masculine way", "masculine": "in a masculine way",
    "feminine": "in a feminine way", "childish": "in a childish way", "old": "in an elderly way",
    "elderly": "in an elderly way", "tired": "tiredly", "exhausted": "in an exhausted way", "active": "actively",
    "musical": "rhythmically", "giant": "heavily, like a giant", "chimpira": "like a thug",
    "youthful": "in a youthful way",
}  # fmt: skip


def sentence(content: str | None, style: str | None) -> str:
    """'a person <verb phrase> <style adverbial>', e.g. ('walk', 'happy') -> 'a person walks happily';
    ``content`` None gives 'a person moves <adverbial>', ``style`` None the verb phrase alone."""
    verb = "moves" if content is None else CONTENT_PHRASES.get(content, content.replace("-", " "))
    return " ".join(p for p in ("a person", verb, _adverbial(style)) if p)


def _adverbial(style: str | None) -> str:
    """A style label's adverbial ("" for the neutral style or None)."""
    return "" if style is None else STYLE_PHRASES.get(style, f"in a {style.replace('-', ' ')} way")


#: the sentence modes of :func:`sentences`
SENTENCE_MODES = ("full", "factored", "styled", "phrased")


def prompt(content: str | None, style: str | None, mode: str = "full") -> str:
    """The one sentence a model trained with sentence mode ``mode`` is prompted with: :func:`sentence`,
    or for ``phrased`` its verb phrase and its style adverbial as two phrases ('a person walks | in an
    elderly way'; the neutral style has no second phrase, ``content`` None gives 'a person moves')."""
    if mode not in SENTENCE_MODES:
        raise DataError(f"bandai: sentences={mode!r}; valid: {', '.join(SENTENCE_MODES)}")
    if mode != "phrased":
        return sentence(content, style)
    return " | ".join(p for p in (sentence(content, None), _adverbial(style)) if p)


def sentences(content: str, style: str, mode: str) -> tuple[str, ...]:
    """A clip's sentences: ``full`` the one sentence; ``factored`` adds the content alone ('a person
    walks') and the style alone ('a person moves in an elderly way') for a styled clip, so the text
    binds each label separately (the full sentence stays first: benchmarks prompt with it); ``styled``
    adds the style alone only, so contrast guidance's prompt ('a person moves in an elderly way') is a
    sentence the model trained with, and no styled clip trains under the neutral style's sentence ('a
    person walks'); ``phrased`` the one sentence of :func:`prompt`, whose content and style the encoder
    encodes apart."""
    full = prompt(content, style, mode)  # also refuses an unknown mode
    if mode not in ("factored", "styled") or not _adverbial(style):
        return (full,)
    if mode == "styled":
        return (full, sentence(None, style))
    return (full, sentence(content, None), sentence(None, style))


@dataclass
class BandaiConfig(SourceConfig):
    """Bandai-Namco options. ``datasets``: which of dataset-1 / dataset-2 to read."""

    datasets: List[int] = field(default_factory=lambda: [1, 2])
    split: Optional[str] = "bandai"
    sentences: str = "full"  # full | factored | styled | phrased (see sentences())


@register
class BandaiSource(MotionSource):
    name = "bandai"
    config_class = BandaiConfig
    folder = "bandai-namco"
    convention = "bandai"

    def fingerprint(self) -> dict:
        """The label vocabularies turn into sentences: their contents are inputs too."""
        files = sorted(self.root.glob("dataset-*/cfg/*.txt")) if self.root.is_dir() else []
        return {"labels": [(str(f), f.stat().st_size, f.stat().st_mtime_ns) for f in files]}

    def items(self) -> list[Item]:
        root = self.require_root("dataset-1/data/*.bvh and dataset-2/data/*.bvh")
        out = []
        for d in self.cfg.datasets:
            files = sorted((root / f"dataset-{d}" / "data").glob("*.bvh"))
            for f in files:
                side = f.with_suffix(".json")
                out.append(Item(f.stem, (str(f),) + ((str(side),) if side.exists() else ()), str(f)))
        if not out:
            raise DataError(f"bandai: no BVH files under {root}/dataset-{{{','.join(map(str, self.cfg.datasets))}}}/data")
        return self.limit(out)

    def _labels(self, path: Path) -> dict[str, str]:
        dataset = path.parent.parent
        side = path.with_suffix(".json")
        if side.exists():
            try:
                idx = json.loads(side.read_text())
                content = (dataset / "cfg" / "content_label.txt").read_text().split()[int(idx["content"])]
                style = (dataset / "cfg" / "style_label.txt").read_text().split()[int(idx["style"])]
            except (OSError, ValueError, KeyError, IndexError) as e:
                raise DataError(f"{side}: bad label sidecar ({type(e).__name__}: {e})") from e
            prefix = dataset.name + "_"
            return {"content": content.removeprefix(prefix), "style": style.removeprefix(prefix), "take": path.stem[-3:]}
        # no sidecar: <dataset>_<content>_<style>_<id>
        parts = path.stem.split("_")
        if len(parts) < 4:
            raise DataError(f"{path}: no label sidecar and the name is not <dataset>_<content>_<style>_<id>")
        return {"content": parts[1], "style": parts[2], "take": parts[-1]}

    def load(self, item: Item) -> Clip:
        path = Path(item.data)
        labels = self._labels(path)
        motion = load_bvh(path, unit=self.cfg.unit or "cm")
        return Clip(item.id, motion, texts=sentences(labels["content"], labels["style"], self.cfg.sentences),
                    labels=labels)
