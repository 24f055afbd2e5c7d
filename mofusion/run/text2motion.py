"""``mofusion finetune experiment=finetune_text2motion init_from=CKPT`` (text-to-motion) and
``experiment=finetune_music2dance`` (music-to-dance): the condition fine-tunings, run by the generic
:func:`mofusion.run.trainer.train_stage` with one hand-off.

``init_from`` is a pretraining checkpoint trained with the condition or, for a native skeleton
(``data.skeleton=native adapter=skeleton``), the adapter warm-up started from one (``mofusion adapt``: the
paper's stage 2); a pretraining checkpoint with an adapter starts the adapter fresh.
"""

from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path

import torch

from mofusion.run.config import ConfigError, ExperimentConfig, to_dict
from mofusion.run.pretrain import load_weights, music_statistics_frames
from mofusion.run.trainer import train_stage
from mofusion.stages.checkpoint import load_stage, parent_of, read_checkpoint
from mofusion.stages.common import canonical_frames
from mofusion.stages.conditional import ConditionalFinetuneModule
from mofusion.stages.finetune_music2dance import Music2DanceFinetuneModule
from mofusion.stages.finetune_text2motion import Text2MotionFinetuneModule
from mofusion.stages.pretrain import data_meta

SOURCES = ("pretrain", "adapter_warmup")
HINT = "text fine-tuning starts from a text-trained pretraining (mofusion pretrain text.enabled=true) or its adapter warm-up"
MUSIC_HINT = "music-to-dance fine-tuning starts from a music-trained pretraining (mofusion pretrain music.enabled=true)"


def _backbone_and_text(src, cfg: ExperimentConfig, path: str, encoder_identity: dict | None) -> tuple[dict, dict]:
    """The backbone's hyperparameters and the text encoder's options from the source stage."""
    backbone = _backbone(src)
    text = (src.hparams.get("text") or asdict(cfg.text))
    if not (text or {}).get("enabled") or encoder_identity is None:
        raise ConfigError(f"init_from={path}: the backbone was pretrained without text (text.enabled=false); "
                          "pretrain with text.enabled=true first")
    return backbone, text


def _backbone(src) -> dict:
    """The pretraining's hyperparameters, from a pretraining or from the adapter warm-up that carries them."""
    if src.stage_name == "pretrain":
        return {k: src.hparams[k] for k in ("model", "diffusion", "optim", "data_meta")}
    return dict(src.hparams["backbone"])


def with_new_part(state: dict, part: torch.nn.Module | None, prefix: str) -> dict:
    """A source stage's ``state`` plus, where it lacks them, the weights of ``part`` (a zero-initialised path
    the fine-tuning adds: the frame-aligned music path, the beat phase's projection) under ``prefix``; the
    strict hand-off then still fails on every other missing or unexpected key."""
    state = dict(state)
    if part is not None and not any(k.startswith(f"{prefix}.") for k in state):
        state.update({f"{prefix}.{k}": v for k, v in part.state_dict().items()})
    return state


def _hand_off(module: ConditionalFinetuneModule, src, dm, cfg: ExperimentConfig, path: str) -> None:
    """Weights and statistics from the source stage: the denoiser (its EMA where it kept one), the
    backbone's normaliser, the adapter (from a warm-up) or fresh, and the averages restarted there. A
    frame-aligned path the source lacks (``frame_cond``) keeps its zero initialisation."""
    state = with_new_part(src.backbone.eval_denoiser().state_dict(), module.backbone.denoiser.frame_proj, "frame_proj")
    load_weights(module.backbone.denoiser, state, path, "the denoiser")
    module.backbone.set_normalizer(src.backbone.normalizer)
    src_adapter = getattr(src, "adapter", None)
    if module.adapter is None:
        dm.load_state_dict({"normalizer": src.backbone.normalizer.state_dict()})  # canonical, as pretrained
        module.set_native_normalizer(src.backbone.normalizer)
    elif src_adapter is not None:  # from the warm-up: its adapter, and the canonical statistics it learned with
        load_weights(module.adapter, src_adapter.state_dict(), path, "the adapter (another kind or skeleton?)")
        module.set_native_normalizer(dm.normalizer, keep_canonical=True)
    else:  # from a pretraining: a fresh adapter
        module.set_native_normalizer(dm.normalizer, canonical_frames(dm, cfg.adapter))
    module.reset_ema()
    module.parent = parent_of(path)


def _check_start(cfg: ExperimentConfig, hint: str, what: str):
    if not cfg.run.init_from:
        raise ConfigError(f"{what} fine-tuning starts from a pretraining checkpoint: init_from=PATH")
    ck = read_checkpoint(cfg.run.init_from, expect=SOURCES, hint=hint)  # the one-line error before any work
    if ck.stage == "adapter_warmup" and cfg.adapter.kind == "none":
        raise ConfigError(f"init_from={cfg.run.init_from} is an adapter warm-up, but adapter.kind=none: start from "
                          "the pretraining checkpoint on the canonical skeleton, or give adapter=skeleton")
    return ck


def run_finetune_text2motion(cfg: ExperimentConfig) -> Path:
    """Fine-tune for text-to-motion; the text encoder is the one the backbone was pretrained with."""
    ck = _check_start(cfg, HINT, "text-to-motion")
    identity = ck.meta.get("text_encoder")

    def make(cfg: ExperimentConfig, dm) -> Text2MotionFinetuneModule:
        path = cfg.run.init_from
        src = load_stage(path, expect=SOURCES)
        backbone, text = _backbone_and_text(src, cfg, path, identity)
        module = Text2MotionFinetuneModule(
            backbone=backbone, text=text, task=asdict(cfg.text2motion), adapter=asdict(cfg.adapter),
            native_meta=data_meta(dm), optim=asdict(cfg.optim), seed=cfg.run.seed,
            total_steps=cfg.optim.total_steps or cfg.trainer.max_steps, run_config=to_dict(cfg))
        now = module.encoder.identity
        if identity["weights_sha256"] != now["weights_sha256"] or identity["hidden_size"] != now["hidden_size"]:
            raise ConfigError(f"init_from={path} was trained with text encoder {identity['path']} (weights "
                              f"{identity['weights_sha256'][:12]}), but {now['path']} holds {now['weights_sha256'][:12]}")
        _hand_off(module, src, dm, cfg, path)
        return module

    return train_stage(cfg, make)


def run_finetune_music2dance(cfg: ExperimentConfig) -> Path:
    """Fine-tune for music-to-dance on the clips with music; the music encoder (its projection and
    statistics) continues from the pretraining's."""
    _check_start(cfg, MUSIC_HINT, "music-to-dance")
    if not cfg.data.music_features:  # the music encoder reads the features
        cfg = replace(cfg, data=replace(cfg.data, music_features=True))

    def make(cfg: ExperimentConfig, dm) -> Music2DanceFinetuneModule:
        path = cfg.run.init_from
        if not any(c.music is not None for c in dm.corpora.values()):
            raise ConfigError(f"music-to-dance fine-tuning needs clips with music; none of the sources "
                              f"{sorted(cfg.data.sources)} has any (the built-in corpus's dance clips do, as does aistpp)")
        src = load_stage(path, expect=SOURCES)
        if "music" not in src.encoders:
            raise ConfigError(f"init_from={path}: the backbone was pretrained without music (music.enabled=false); "
                              "pretrain with music.enabled=true first")
        module = Music2DanceFinetuneModule(
            backbone=_backbone(src), task=asdict(cfg.music2dance), adapter=asdict(cfg.adapter),
            native_meta=data_meta(dm), optim=asdict(cfg.optim), seed=cfg.run.seed,
            total_steps=cfg.optim.total_steps or cfg.trainer.max_steps, run_config=to_dict(cfg))
        state = with_new_part(src.encoders["music"].state_dict(), module.encoder.phase_proj, "phase_proj")
        load_weights(module.encoder, state, path, "the music encoder")
        # generate's far-music warning measures songs against the music this fine-tuning dances to (real songs,
        # for the real-recordings recipes), not the pretraining's alone
        module.encoder.fit_reference(music_statistics_frames(dm))
        _hand_off(module, src, dm, cfg, path)
        return module

    return train_stage(cfg, make)


def _fine_tune_once(cfg: ExperimentConfig, runner) -> tuple[Path, Path]:
    """The row's fine-tuning run (``<name>_finetune``), reused when finished; (its folder, the bench folder)."""
    name = cfg.run.name or cfg.stage
    out = Path(cfg.run.out_dir)
    fdir = out / f"{name}_finetune"
    if not (fdir / "finished.json").exists():
        runner(replace(cfg, run=replace(cfg.run, name=fdir.name,
                                        resume="last" if (fdir / "checkpoints" / "last.ckpt").exists() else None)))
    else:
        print(f"fine-tuning: reusing {fdir}")
    return fdir, out / f"{name}_bench"


def run_condition_row(cfg: ExperimentConfig) -> Path:
    """``mofusion row`` for the text and music stages: fine-tune (reused when finished), then the text
    recognition benchmark on the experiment's Bandai-Namco split, or the music-to-dance benchmark; the
    table and JSON go to ``<out_dir>/<name>_bench`` and the rows to the configured loggers."""
    import json
    import time

    from mofusion.evaluation.loggers import log_rows
    from mofusion.run.trainer import build_loggers
    from mofusion.utils.io import atomic_write_text

    if not cfg.run.init_from:
        raise ConfigError("mofusion row starts from a pretraining checkpoint: init_from=PATH")
    t0 = time.perf_counter()
    p = cfg.pipeline
    if cfg.stage == "finetune_text2motion":
        from mofusion.evaluation import text_benchmark as tb

        src = cfg.data.sources.get("bandai")
        if src is None or not getattr(src, "split", None):
            raise ConfigError("a text row is scored on a Bandai-Namco split: data=bandai with data.bandai.split")
        fdir, bdir = _fine_tune_once(cfg, run_finetune_text2motion)
        opts = tb.BenchmarkOptions(steps=p.sample_steps, guidance=list(p.guidance), seed=cfg.run.seed, limit=p.limit,
                                   **({"k": p.samples} if p.samples else {}))
        label = cfg.run.name or "t2m"
        results = tb.recognition_benchmark(src.split, {label: str(fdir / "checkpoints" / "last.ckpt")}, opts)
        table, flat = tb.markdown(results), tb.flat_metrics(results)
    elif cfg.stage == "finetune_music2dance":
        from mofusion.data.source import default_data_root
        from mofusion.evaluation import music_benchmark as mb

        fdir, bdir = _fine_tune_once(cfg, run_finetune_music2dance)
        real = default_data_root() / "music"
        from mofusion.tasks.beats import BeatRefineConfig

        opts = mb.MusicBenchmarkOptions(guidance=tuple(p.guidance), steps=p.sample_steps, seed=cfg.run.seed,
                                        real_root=str(real) if real.is_dir() else None,
                                        beat_refine=BeatRefineConfig() if p.beat_refine else None, best_of=p.best_of,
                                        **({"k": p.samples} if p.samples else {}))
        results = mb.music_benchmark(str(fdir / "checkpoints" / "last.ckpt"), opts)
        table, flat = mb.markdown(results), mb.flat_metrics(results)
    else:
        raise ConfigError(f"stage {cfg.stage!r} has no condition row (finetune_text2motion, finetune_music2dance)")
    bdir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(bdir / "table.md", table + "\n")
    atomic_write_text(bdir / "results.json", json.dumps(results, indent=1, default=float))
    log_rows(build_loggers(replace(cfg, run=replace(cfg.run, name=bdir.name)), bdir), flat,
             {"row": cfg.run.name, "stage": cfg.stage, "init_from": cfg.run.init_from})
    print(table)
    print(f"row {cfg.run.name}: {time.perf_counter() - t0:.0f} s; results in {bdir}")
    return bdir
