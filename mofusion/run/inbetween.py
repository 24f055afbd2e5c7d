"""``mofusion finetune`` (in-betweening fine-tuning) and ``mofusion row`` (one ablation row end to end)."""

from __future__ import annotations

import time
from dataclasses import asdict, replace
from pathlib import Path

import lightning as L
import torch

from mofusion.data.datamodule import MotionDataModule
from mofusion.run.config import ConfigError, ExperimentConfig, to_dict
from mofusion.run.trainer import build_trainer, mark_finished, resume_path, run_folder
from mofusion.stages.checkpoint import load_stage, read_checkpoint
from mofusion.stages.common import canonical_frames
from mofusion.stages.finetune_inbetween import InbetweenFinetuneModule, load_finetune_init
from mofusion.stages.pretrain import data_meta
from mofusion.errors import MoFusionError
from mofusion.evaluation import inbetween as ib
from mofusion.formats.bvh_motion import load_bvh, save_bvh
from mofusion.geometry import sixd_to_matrix
from mofusion.motion.features import FeatureSpec, encode
from mofusion.run.pretrain import run_adapter_warmup
from mofusion.run.trainer import build_loggers
from mofusion.skeleton.motion import Motion
from mofusion.tasks.inbetween import parse_keep


def _backbone_hparams(src) -> dict:
    """The pretraining hyperparameters (model, diffusion, optim, data_meta) of a pretraining or warm-up stage."""
    hp = src.hparams["backbone"] if src.stage_name == "adapter_warmup" else src.hparams
    return {k: hp[k] for k in ("model", "diffusion", "optim", "data_meta")}


#: ``init_from=scratch``: fine-tune a randomly initialised backbone (the paper's "not pretrained" column)
SCRATCH = "scratch"


def scratch_backbone(cfg: ExperimentConfig) -> dict:
    """The backbone hyperparameters of a from-scratch fine-tuning: the experiment's own model, diffusion and
    optim, on the canonical skeleton at the data's frame rate (what a pretraining would have handed off)."""
    from mofusion.motion.features import CODEC_VERSION
    from mofusion.skeleton import canonical_skeleton

    canon = canonical_skeleton()
    meta = {"feature_dim": FeatureSpec(canon.num_joints).dim, "num_joints": canon.num_joints,
            "skeleton": canon.to_dict(), "skeleton_id": "canonical", "fps": float(cfg.data.fps),
            "codec_version": CODEC_VERSION, "sources": []}
    return {"model": asdict(cfg.model), "diffusion": asdict(cfg.diffusion), "optim": asdict(cfg.optim),
            "data_meta": meta}


def run_finetune_inbetween(cfg: ExperimentConfig) -> Path:
    """Fine-tune for in-betweening from ``init_from`` (a warm-up checkpoint, a pretraining one for
    ``adapter.kind=none``, or ``scratch``: a random backbone with the adapter trained jointly, no warm-up);
    writes ``finished.json`` when training completes."""
    if cfg.run.threads:
        torch.set_num_threads(int(cfg.run.threads))
    if not cfg.run.init_from:
        raise ConfigError("in-betweening fine-tuning starts from a warm-up (or pretraining) checkpoint: init_from=PATH "
                          f"(or init_from={SCRATCH} for a randomly initialised backbone)")
    need = cfg.inbetween.context + cfg.inbetween.max_gap + cfg.inbetween.target_frames
    if cfg.data.min_frames < need:
        raise ConfigError(f"data.min_frames={cfg.data.min_frames}: in-betweening windows need context + max_gap + "
                          f"target_frames = {need} frames")
    if cfg.run.init_from == SCRATCH:
        if cfg.adapter.kind == "skeleton" and cfg.adapter.canonical_stats == "backbone":
            raise ConfigError(f"init_from={SCRATCH} has no backbone statistics: use adapter.canonical_stats=data")
        with run_folder(cfg) as run_dir:
            return _finetune_inbetween(cfg, run_dir, None)
    expect = ("adapter_warmup", "pretrain")
    read_checkpoint(cfg.run.init_from, expect=expect)  # the one-line error before any folder or data work
    with run_folder(cfg) as run_dir:
        return _finetune_inbetween(cfg, run_dir, load_stage(cfg.run.init_from, expect=expect))


def _finetune_inbetween(cfg: ExperimentConfig, run_dir: Path, src) -> Path:
    backbone = scratch_backbone(cfg) if src is None else _backbone_hparams(src)
    L.seed_everything(cfg.run.seed, workers=True, verbose=False)
    dm = MotionDataModule(cfg.data)
    dm.open()
    total = cfg.optim.total_steps or cfg.trainer.max_steps
    module = InbetweenFinetuneModule(backbone=backbone, adapter=asdict(cfg.adapter), native_meta=data_meta(dm),
                                     inbetween=asdict(cfg.inbetween), optim=asdict(cfg.optim), seed=cfg.run.seed,
                                     total_steps=total, run_config=to_dict(cfg))
    if src is None:
        stage = SCRATCH
        module.parent = None
        # no pretraining statistics: the canonical normaliser is the data's own, seen through the adapter's
        # initial map (the adapter's canonical statistics when it fits them, the data's without an adapter)
        module.set_native_normalizer(dm.normalizer, canonical_frames(dm, cfg.adapter))
        if module.adapter is None:
            module.backbone.set_normalizer(dm.normalizer)
        elif hasattr(module.adapter, "tgt_mean"):
            module.backbone.norm_mean.copy_(module.adapter.tgt_mean)
            module.backbone.norm_std.copy_(module.adapter.tgt_std)
    else:
        stage = load_finetune_init(module, src, cfg.run.init_from)
        warmed = stage == "adapter_warmup"  # the adapter keeps the canonical statistics it was warmed up with
        module.set_native_normalizer(dm.normalizer, None if warmed else canonical_frames(dm, cfg.adapter),
                                     keep_canonical=warmed)
    module.reset_ema()  # the averages start at the handed-off weights with their statistics
    trainer, history = build_trainer(cfg, run_dir)
    if trainer.is_global_zero:
        n = sum(p.numel() for p in module.net.parameters())
        origin = "a randomly initialised backbone" if src is None else f"the {stage} checkpoint ({cfg.run.init_from})"
        print(f"run folder: {run_dir}\nfine-tuning from {origin}, adapter "
              f"{cfg.adapter.kind}, {n / 1e6:.2f}M trainable parameters, data {', '.join(cfg.data.sources)} "
              f"({cfg.data.skeleton}) at {cfg.data.fps:g} fps")
    trainer.fit(module, datamodule=dm, ckpt_path=resume_path(cfg, run_dir))
    if trainer.is_global_zero:
        mark_finished(run_dir, int(trainer.global_step))
        print(f"checkpoints: {run_dir / 'checkpoints'}")
    return run_dir


def load_finetuned(path: str | Path):
    """An in-betweening fine-tuned module, in eval mode (a one-line error for any other checkpoint)."""
    return load_stage(path, expect="finetune_inbetween",
                      hint="mofusion inbetween needs an in-betweening fine-tuned checkpoint: mofusion finetune or row")


def load_inbetweener(path: str | Path, steps: int = 50, strength: float | None = None, samples: int | None = None,
                     blend_s: float | None = None):
    """A fine-tuned in-betweening module, or a pretraining checkpoint as zero-shot in-betweening
    (:class:`~mofusion.tasks.inbetween.ZeroShotInbetween`: in-painting at every respaced step, the known
    frames noised, or clean at step 0 for a prior pretrained with clean spans; the chain started at ``strength``
    from the interpolation, 1 from noise, None the task's default; the mean of ``samples`` fills, None one; the
    border blend of ``blend_s`` seconds, None the task's)."""
    from mofusion.stages.checkpoint import read_checkpoint
    from mofusion.tasks.inbetween import ZeroShotInbetween

    ck = read_checkpoint(path, expect=("finetune_inbetween", "pretrain"),
                         hint="mofusion inbetween needs an in-betweening fine-tuning or a pretraining checkpoint")
    if ck.stage == "pretrain":
        return ZeroShotInbetween(load_stage(path, expect="pretrain"), steps, strength, samples or 1, blend_s)
    if strength is not None:
        raise MoFusionError(f"{path}: --strength applies to zero-shot in-betweening with a pretraining checkpoint; "
                            "a fine-tuned in-betweener starts from noise")
    for flag, v in (("--samples", samples), ("--blend-s", blend_s)):
        if v is not None:
            raise MoFusionError(f"{path}: {flag} applies to zero-shot in-betweening with a pretraining checkpoint, "
                                "not to a fine-tuned in-betweener")
    return load_finetuned(path)


def benchmark_module(module, postprocessors, seeds, lengths, data: str = "bandai", root: str | Path | None = None,
                     manual_plans=None, steps: int | None = None) -> dict:
    """In-betweening protocol scores of a fine-tuned module on any registered source's test split (default
    Bandai-Namco): per post-processor, the mean of ``seeds``, plus Zero-Vel and Interp; with per-window errors
    and boundary discontinuities."""
    train, test, skel, fps = ib.source_clips(data, root)
    bench = ib.Benchmark.build(train, test, skel, fps, facing=ib.facing_rule(data))
    lengths = tuple(lengths)
    results = ib.evaluate_baselines(bench, lengths)
    results.update(ib.score_model(bench, module, postprocessors, seeds, lengths, steps, manual_plans))
    return results


def run_row(cfg: ExperimentConfig) -> Path:
    """Warm-up (with an adapter), fine-tune, benchmark: each step reuses a finished run of the same name.
    ``init_from=scratch`` fine-tunes a random backbone with its adapter jointly, no warm-up. The benchmark's
    loggers get the row's hyperparameters (group, preset, init, parameter count and the whole resolved
    config) and its scores; ``row.json`` records it for ``mofusion report``. Returns the benchmark folder."""

    if not cfg.run.init_from:
        raise ConfigError(f"mofusion row starts from a pretraining checkpoint: init_from=PATH (or init_from={SCRATCH})")
    name = cfg.run.name or f"row_{cfg.adapter.kind}"
    out = Path(cfg.run.out_dir)
    pretrain_ckpt = cfg.run.init_from
    t0 = time.perf_counter()
    init = pretrain_ckpt
    if cfg.adapter.kind != "none" and pretrain_ckpt != SCRATCH:
        wdir = out / f"{name}_warmup"
        last = wdir / "checkpoints" / "last.ckpt"
        if not (wdir / "finished.json").exists():
            wcfg = replace(cfg, stage="adapter_warmup",
                           trainer=replace(cfg.trainer, max_steps=cfg.pipeline.warmup_steps,
                                           max_time=cfg.pipeline.warmup_max_time,
                                           val_check_interval=min(cfg.trainer.val_check_interval, cfg.pipeline.warmup_steps)),
                           optim=replace(cfg.optim, lr=cfg.pipeline.warmup_lr, total_steps=cfg.pipeline.warmup_steps,
                                         warmup_steps=min(cfg.optim.warmup_steps, cfg.pipeline.warmup_steps // 10)),
                           run=replace(cfg.run, name=wdir.name, resume="last" if last.exists() else None,
                                       num_samples=0))
            run_adapter_warmup(wcfg)
        else:
            print(f"warm-up: reusing {wdir}")
        init = str(wdir / "checkpoints" / "last.ckpt")
    fdir = out / f"{name}_finetune"
    if not (fdir / "finished.json").exists():
        fcfg = replace(cfg, stage="finetune_inbetween",
                       run=replace(cfg.run, name=fdir.name, init_from=init,
                                   resume="last" if (fdir / "checkpoints" / "last.ckpt").exists() else None))
        run_finetune_inbetween(fcfg)
    else:
        print(f"fine-tuning: reusing {fdir}")
    module = load_finetuned(fdir / "checkpoints" / "last.ckpt")
    # sampling options are the row's (a reused fine-tuning run may have been trained under other ones)
    ib_cfg = cfg.inbetween
    module.task = replace(module.task, sample_steps=ib_cfg.sample_steps, repaint_jump=ib_cfg.repaint_jump,
                          repaint_repeats=ib_cfg.repaint_repeats, bf16_sampling=ib_cfg.bf16_sampling)
    plans = ib.manual_plans(cfg.data) if cfg.adapter.kind == "none" else None
    results = benchmark_module(module, cfg.pipeline.postprocessors, cfg.inbetween.seeds, cfg.pipeline.lengths,
                               data=cfg.pipeline.benchmark_data, root=cfg.pipeline.benchmark_root, manual_plans=plans)
    bdir = out / f"{name}_bench"
    tag = "+".join(cfg.pipeline.postprocessors)
    table = ib.write_report(results, bdir / f"{tag}.json", bdir / f"{tag}.md",
                            loggers=build_loggers(replace(cfg, run=replace(cfg.run, name=bdir.name)), bdir),
                            hparams={"row": cfg.run.name, "group": cfg.logger.group or "", "preset": cfg.preset,
                                     "init": "scratch" if pretrain_ckpt == SCRATCH else "pretrained",
                                     "parameters": module.denoiser.num_parameters(), "adapter": cfg.adapter.kind,
                                     "postprocessors": tag, "benchmark": cfg.pipeline.benchmark_data,
                                     "finetune_steps": cfg.trainer.max_steps, "config": to_dict(cfg)},
                            lengths=tuple(cfg.pipeline.lengths))
    print(table)
    print(ib.improvement_lines(results, cfg.pipeline.postprocessors))
    write_row_record(bdir, cfg, name=name, results=f"{tag}.json", parameters=module.denoiser.num_parameters(),
                     pretrain=pretrain_ckpt, warmup_steps=0 if init == pretrain_ckpt else cfg.pipeline.warmup_steps,
                     finetune=fdir, seconds=time.perf_counter() - t0)
    print(f"row {name}: {time.perf_counter() - t0:.0f} s; results in {bdir}")
    return bdir


def write_row_record(bdir: Path, cfg: ExperimentConfig, *, name: str, results: str, parameters: int, pretrain: str,
                     warmup_steps: int, finetune: Path, seconds: float) -> None:
    """``row.json`` beside a row's benchmark: what ``mofusion report`` tabulates (preset, init, parameters, the
    steps of each stage, the results file, the fine-tuning folder with its loss log)."""
    import json

    from mofusion.utils.io import atomic_write_text

    pre_steps = 0
    if pretrain != SCRATCH:
        done = Path(pretrain).parent.parent / "finished.json"
        pre_steps = int(json.loads(done.read_text())["global_step"]) if done.exists() else None
    rec = {"row": name, "group": cfg.logger.group, "preset": cfg.preset, "parameters": int(parameters),
           "init": "scratch" if pretrain == SCRATCH else "pretrained", "pretrain": pretrain, "pretrain_steps": pre_steps,
           "warmup_steps": int(warmup_steps), "finetune_steps": int(cfg.trainer.max_steps),
           "postprocessors": list(cfg.pipeline.postprocessors), "lengths": list(cfg.pipeline.lengths),
           "results": results, "finetune": str(finetune), "seconds": round(float(seconds), 1)}
    atomic_write_text(bdir / "row.json", json.dumps(rec, indent=1))


def fill_bvh(ckpt: str, bvh: str, keep: str, out: str, postprocessor: str | None = None, steps: int | None = None,
             seed: int = 0, progress: bool = False, strength: float | None = None, samples: int | None = None,
             blend_s: float | None = None) -> str:
    """``mofusion inbetween``: read ``bvh`` on the model's skeleton, fill the frames ``keep`` leaves out,
    write ``out`` on the input's skeleton with the kept frames copied unchanged. ``strength``, ``samples`` and
    ``blend_s``: zero-shot only (:class:`~mofusion.tasks.inbetween.ZeroShotInbetween`), None for its defaults."""

    from mofusion.tasks.inbetween import ZeroShotInbetween

    module = load_inbetweener(ckpt, strength=strength, samples=samples, blend_s=blend_s)
    zero_shot = isinstance(module, ZeroShotInbetween)
    skel = module.skeleton
    # matched by name: a file holds its joints depth first, the model's skeleton may not
    m = load_bvh(bvh).conformed(skel, what=f"{bvh} (against the model's skeleton)")
    fps = float(module.native_meta["fps"])
    if abs(m.fps - fps) > 1e-3:
        raise MoFusionError(f"{bvh}: {m.fps:g} fps, the model runs at {fps:g} fps; resample the clip first")
    known = parse_keep(keep, m.num_frames)
    raw = encode(m).double()[None]
    g = torch.Generator().manual_seed(int(seed))
    filled = module.fill(raw, known[None], postprocessor, steps, g, progress=progress)[0].cpu()
    spec = FeatureSpec(skel.num_joints)
    R = sixd_to_matrix(filled[:, spec.rotations].reshape(-1, skel.num_joints, 6)).double()
    trans = m.translations.double().clone()
    trans[:, 0] = filled[:, spec.root_position] / m.skeleton.unit
    k = known[:, None, None]
    R = torch.where(k[..., None], m.rotations.double(), R)
    trans = torch.where(k, m.translations.double(), trans)
    save_bvh(out, Motion(m.skeleton, R, trans, fps=m.fps, name=m.name))
    return (f"wrote {out}: {m.num_frames} frames, {int(known.sum())} kept, {int((~known).sum())} filled "
            f"({postprocessor or module.task.postprocessor}, {steps or module.task.sample_steps} steps"
            + (f", mean of {module.task.samples} samples" if zero_shot and module.task.samples > 1 else "") + ")")
