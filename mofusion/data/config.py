"""Data configuration: structured schemas composed from ``conf/data/<source>.yaml`` and overrides.

``compose_data(["bandai"], ["data.skeleton=native", "data.bandai.root=/x"])``:

* ``data.<key>`` sets a :class:`DataConfig` key (skeleton, fps, batch_size, ...);
* ``data.<source>.<key>`` (or ``data.sources.<source>.<key>``, as ``--print-config`` prints it)
  sets an option of one source;
* with a single source, ``data.<key>`` that is not a data-module key goes to the source
  (so ``data=bandai_folder data.root=/clips`` works).

Every merge goes onto a dataclass schema, so an unknown key or a wrong type is a
:class:`DataError` that lists the valid keys.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Dict, List, Optional

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from mofusion.data.source import DataError, source_class, source_names
from mofusion.motion.features import MAX_FPS
from mofusion.skeleton.motion import UNIT_CANDIDATES


def conf_dir() -> Path:
    """The ``conf/`` folder: ``$MOFUSION_CONF`` or the one beside the package."""
    env = os.environ.get("MOFUSION_CONF")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "conf"


@dataclass
class DataConfig:
    """Options of :class:`mofusion.data.datamodule.MotionDataModule`.

    Attributes:
        sources: source name -> its options (merged onto the source's schema).
        skeleton: "canonical" (every source retargeted; required to mix) or "native".
        fps: target frame rate (12.5 for pretraining, 30 for in-betweening).
        min_frames, max_frames: window lengths are drawn per batch from this range,
            only from clips at least that long.
        batch_size: windows per batch (per device).
        mode: "window" (random windows, one length per batch) or "clip" (whole clips,
            bucketed by length and padded; longer clips are cropped to max_frames).
        steps_per_epoch: batches per training epoch (windows are drawn, not enumerated).
        val_batches: batches in the fixed validation set.
        val_fraction: for sources without a validation split, this fraction of training
            clips (whole clips, by a hash of their id) is held out for validation.
        holdout_test: keep every source's test split out of training (default; benchmarks rely on it).
        exclude: global keys kept out of training: ``<source>:<clip id>`` or ``<source>:@<split>``
            (``kit:@test`` also excludes the same motions coming from AMASS).
        kit_annotations: the KIT-ML annotations folder used to resolve ``kit:@<split>``.
        num_workers: DataLoader worker processes.
        prepare_workers: processes used to prepare a cache.
        cache_dir: prepared-corpus cache (None: ``$MOFUSION_CACHE`` or ``~/.cache/mofusion/prepared``).
        strict: a clip that cannot be read stops prepare instead of being skipped.
        seed: seeds every draw, with the step and the rank.
        music_sr: audio sample rate (Hz).
        music_features: batches also carry AIST++'s 35-d music features aligned with the motion frames
            (``Conditions.music_features``), computed once per corpus from its stored music.
    """

    sources: Dict[str, Any] = field(default_factory=lambda: {"builtin": {}})
    skeleton: str = "canonical"
    fps: float = 12.5
    min_frames: int = 8
    max_frames: int = 512
    batch_size: int = 32
    mode: str = "window"
    steps_per_epoch: int = 1000
    val_batches: int = 8
    val_fraction: float = 0.05
    holdout_test: bool = True
    exclude: List[str] = field(default_factory=lambda: ["kit:@val", "kit:@test"])
    kit_annotations: Optional[str] = None
    num_workers: int = 0
    prepare_workers: int = 2
    cache_dir: Optional[str] = None
    strict: bool = False
    seed: int = 0
    music_sr: int = 22050
    music_features: bool = False


DATA_KEYS = tuple(f.name for f in fields(DataConfig) if f.name != "sources")


def _source_schema(name: str) -> DictConfig:
    cls = source_class(name)
    schema = OmegaConf.structured(cls.config_class)
    yaml = conf_dir() / "data" / f"{name}.yaml"
    if yaml.exists():
        schema = _merge(schema, OmegaConf.load(yaml), f"{yaml}")
    return schema


def _merge(base: DictConfig, other, where: str) -> DictConfig:
    try:
        return OmegaConf.merge(base, other)
    except OmegaConfBaseException as e:
        valid = sorted(str(k) for k in base.keys())
        msg = str(getattr(e, "msg", None) or e).splitlines()[0]
        raise DataError(f"{where}: {msg}; valid keys: {valid}") from None


def source_config(name: str, options: dict | DictConfig | None = None):
    """The typed options object of source ``name``: schema <- YAML <- ``options``."""
    cfg = _source_schema(name)
    if options:
        cfg = _merge(cfg, options, f"data.{name}")
    return OmegaConf.to_object(cfg)


def parse_selection(value: str | list[str] | None) -> list[str]:
    if value is None:
        return ["builtin"]
    if isinstance(value, str):
        value = [v for v in value.strip("[]").replace("+", ",").split(",") if v.strip()]
    names = [v.strip() for v in value]
    for n in names:
        if n not in source_names():
            raise DataError(f"unknown data source {n!r}; valid: {source_names()}")
    return names


def compose_data(select: str | list[str] | None = None, overrides: list[str] | None = None,
                 base: dict | None = None) -> DataConfig:
    """Compose a :class:`DataConfig`. ``select``: source names (``"bandai,builtin"`` works too);
    ``overrides``: ``key=value`` strings, with or without the ``data.`` prefix; ``base``: a dict
    of data-module keys applied before the overrides (an experiment's defaults)."""
    names = parse_selection(select)
    top: dict = dict(base or {})
    per_source: dict[str, list[str]] = {n: [] for n in names}
    for ov in overrides or []:
        if "=" not in ov:
            raise DataError(f"override {ov!r} is not key=value")
        key, value = ov.split("=", 1)
        key = key.removeprefix("data.")
        if key.startswith("sources.") and key.count(".") >= 2:
            key = key.removeprefix("sources.")  # as --print-config shows it: data.sources.<source>.<key>
        head = key.split(".", 1)[0]
        if head in source_names() and head not in per_source and "." in key:
            raise DataError(f"override {ov!r}: source {head!r} is not selected (selected: {names}); "
                            f"pick it with data={','.join(names + [head])}")
        if head in per_source and "." in key:
            per_source[head].append(f"{key.split('.', 1)[1]}={value}")
        elif head in DATA_KEYS:
            top = OmegaConf.to_container(OmegaConf.merge(OmegaConf.create(top), OmegaConf.from_dotlist([f"{key}={value}"])))
        elif len(names) == 1:
            per_source[names[0]].append(f"{key}={value}")
        else:
            raise DataError(f"unknown data key {key!r}; data-module keys: {sorted(DATA_KEYS)}; "
                            f"source keys go as data.<source>.<key> with sources {names}")
    base_sources = dict(top.pop("sources", {}) or {})
    unselected = sorted(set(base_sources) - set(names))
    if unselected:  # options for a source nobody picked would be dropped without a word
        raise DataError(f"data.sources has options for {unselected}, which are not selected (selected: {names}); "
                        f"pick them with data={','.join(names + unselected)}")
    schema = OmegaConf.structured(DataConfig)
    schema.sources = {}
    cfg = _merge(schema, OmegaConf.create(top), "data")
    sources = {}
    for n in names:
        opts = OmegaConf.create(base_sources.get(n) or {})
        if per_source[n]:
            opts = OmegaConf.merge(opts, OmegaConf.from_dotlist(per_source[n]))
        try:
            sources[n] = source_config(n, opts)
        except DataError as e:
            if len(names) == 1:  # the key may have been meant for the data module
                raise DataError(f"{e}; data-module keys: {sorted(DATA_KEYS)}") from None
            raise
    out: DataConfig = OmegaConf.to_object(cfg)
    out.sources = sources
    if out.skeleton not in ("canonical", "native"):
        raise DataError(f"data.skeleton must be 'canonical' or 'native', got {out.skeleton!r}")
    if out.mode not in ("window", "clip"):
        raise DataError(f"data.mode must be 'window' or 'clip', got {out.mode!r}")
    if out.skeleton == "native" and len(names) > 1:
        raise DataError(f"data.skeleton=native reads one source on its own rig; got {names}")
    if not 1 <= out.min_frames <= out.max_frames:
        raise DataError(f"need 1 <= data.min_frames <= data.max_frames, got {out.min_frames}, {out.max_frames}")
    _check_ranges(out)
    return out


def _check_ranges(cfg: DataConfig) -> None:
    """Ranges checked where the values enter, each error naming its key."""
    import math


    def need(ok: bool, key: str, value, rule: str) -> None:
        if not ok:
            raise DataError(f"data.{key}={value}: {rule}")

    need(math.isfinite(cfg.fps) and 0 < cfg.fps <= MAX_FPS, "fps", cfg.fps, f"a frame rate above 0 and at most {MAX_FPS:g}")
    need(cfg.batch_size >= 1, "batch_size", cfg.batch_size, "at least 1")
    need(0 <= cfg.val_fraction < 1, "val_fraction", cfg.val_fraction, "in [0, 1)")
    need(cfg.steps_per_epoch >= 1, "steps_per_epoch", cfg.steps_per_epoch, "at least 1")
    need(cfg.val_batches >= 0, "val_batches", cfg.val_batches, "0 or more")
    need(cfg.num_workers >= 0, "num_workers", cfg.num_workers, "0 or more")
    need(cfg.prepare_workers >= 0, "prepare_workers", cfg.prepare_workers, "0 or more")
    need(cfg.music_sr > 0, "music_sr", cfg.music_sr, "a positive sample rate in Hz")
    for name, scfg in cfg.sources.items():
        unit = getattr(scfg, "unit", None)
        need(unit is None or unit in UNIT_CANDIDATES, f"{name}.unit", unit, f"one of {', '.join(UNIT_CANDIDATES)}")
        w = getattr(scfg, "weight", 1.0)
        need(math.isfinite(w) and w > 0, f"{name}.weight", w, "a positive sampling weight")
        mc = getattr(scfg, "max_clips", None)
        need(mc is None or mc >= 1, f"{name}.max_clips", mc, "at least 1 (or null for all)")
