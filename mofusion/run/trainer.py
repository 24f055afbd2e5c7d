"""Trainers, loggers, checkpoints and end-of-run artefacts, shared by every stage."""

from __future__ import annotations

import csv
import json
import logging
import os
import shutil
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import lightning as L
import torch
from lightning.pytorch.callbacks import Callback, LearningRateMonitor, ModelCheckpoint, TQDMProgressBar
from lightning.pytorch.plugins.io import TorchCheckpointIO

from mofusion.data.datamodule import MotionDataModule
from mofusion.run.config import ConfigError, ExperimentConfig
from mofusion.utils.hardware import accelerator_device_type, bf16_is_fast
from mofusion.utils.io import atomic_path, atomic_torch_save, atomic_write_text
from mofusion.nn.denoiser import Block
from mofusion.run.config import check_ranges, to_yaml

log = logging.getLogger("mofusion.run")


class AtomicCheckpointIO(TorchCheckpointIO):
    """Write each checkpoint to a temporary file beside it, then rename: a crash never leaves a torn file."""

    def save_checkpoint(self, checkpoint, path, storage_options=None):
        atomic_torch_save(checkpoint, path)


class LossHistory(Callback):
    """Keeps (step, train loss) and (step, val loss) on rank 0 and draws ``loss.png`` at the end of fit."""

    def __init__(self, path: Path, enabled: bool = True):
        self.path, self.enabled = Path(path), enabled
        self.train: list[tuple[int, float]] = []
        self.val: list[tuple[int, float]] = []

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        loss = outputs["loss"] if isinstance(outputs, dict) else outputs
        if loss is not None:
            self.train.append((trainer.global_step, float(loss.detach())))

    def on_validation_end(self, trainer, pl_module):
        v = trainer.callback_metrics.get("val/loss")
        if v is not None and not trainer.sanity_checking:
            self.val.append((trainer.global_step, float(v)))

    def state_dict(self):
        return {"train": self.train, "val": self.val}

    def load_state_dict(self, state):
        self.train, self.val = list(state.get("train", [])), list(state.get("val", []))

    def on_fit_end(self, trainer, pl_module):
        if self.enabled and trainer.is_global_zero and self.train:
            plot_losses(self.train, self.val, self.path)


class FinalCheckpoint(Callback):
    """Save ``last.ckpt`` at the final step: reaching ``max_steps`` between validations would otherwise
    leave it ``val_check_interval - 1`` steps behind (runs on every rank: saving is collective under FSDP)."""

    def __init__(self, ckpt: ModelCheckpoint):
        self.ckpt = ckpt

    def on_train_end(self, trainer, pl_module):
        if trainer.global_step > 0 and self.ckpt._last_global_step_saved < trainer.global_step:
            self.ckpt._save_last_checkpoint(trainer, self.ckpt._monitor_candidates(trainer))


class StepEta(Callback):
    """Prints the step, the measured speed and the time left to ``max_steps`` about ten times a run (rank
    0), so a run's budget reads in steps and its wall time is an estimate on this machine."""

    def __init__(self, max_steps: int, every: int | None = None):
        self.max_steps = int(max_steps)
        self.every = every or max(1, self.max_steps // 10) if self.max_steps > 0 else 0
        self._t0 = self._s0 = None

    def on_train_start(self, trainer, pl_module):
        self._t0, self._s0 = time.perf_counter(), trainer.global_step

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        step = trainer.global_step
        if not self.every or step % self.every or not trainer.is_global_zero or step == self._s0:
            return
        rate = (step - self._s0) / max(time.perf_counter() - self._t0, 1e-9)
        left = (self.max_steps - step) / max(rate, 1e-9)
        h, m = divmod(int(left) // 60, 60)
        print(f"step {step}/{self.max_steps}: {rate:.2f} steps/s, about {h}h{m:02d}m left", flush=True)


def plot_losses(train, val, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    steps, losses = np.array(train).T
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    ax.plot(steps, losses, lw=0.6, alpha=0.35, color="C0", label="train (per step)")
    k = max(1, len(losses) // 50)
    if len(losses) > k:
        smooth = np.convolve(losses, np.ones(k) / k, mode="valid")
        ax.plot(steps[k - 1:], smooth, color="C0", label=f"train ({k}-step mean)")
    if val:
        vs, vl = np.array(val).T
        ax.plot(vs, vl, "o-", color="C3", label="validation")
    ax.set_xlabel("step")
    ax.set_ylabel("x0 loss (normalised features)")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp)
    plt.close(fig)


def _resume_step(cfg: ExperimentConfig, run_dir: Path) -> int | None:
    """The global step a resumed run continues from (None for a fresh run)."""
    r = resume_path(cfg, run_dir)
    if r is None:
        return None
    p = Path(r)
    return int(torch.load(p, map_location="cpu", weights_only=False, mmap=True).get("global_step", 0))


def _resumable_csv_logger(run_dir: Path, resume_step: int | None):
    """Lightning's CSVLogger deletes ``metrics.csv`` when its folder exists; a resumed run must keep
    its history. This one keeps the rows logged before ``resume_step`` (the checkpoint's step; rows
    past it were logged by the interrupted run after its last checkpoint, and the resumed run logs
    those steps again) and appends, so every step appears exactly once."""
    from lightning.pytorch.loggers import CSVLogger
    from lightning.pytorch.loggers.csv_logs import ExperimentWriter

    class _KeepingWriter(ExperimentWriter):
        def _check_log_dir_exists(self) -> None:
            path = Path(self.metrics_file_path)
            if resume_step is None or not path.is_file():
                return super()._check_log_dir_exists()
            with open(path, newline="") as f:
                reader = csv.DictReader(f)
                header = list(reader.fieldnames or [])
                rows = [r for r in reader if r.get("step", "") == "" or int(float(r["step"])) < resume_step]
            with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=header)
                w.writeheader()
                w.writerows(rows)
            self.metrics_keys = sorted(header)

    class ResumableCSVLogger(CSVLogger):
        @property
        def experiment(self):
            if self._experiment is None:
                self._fs.makedirs(self.root_dir, exist_ok=True)
                self._experiment = _KeepingWriter(log_dir=self.log_dir)
            return self._experiment

    return ResumableCSVLogger(save_dir=str(run_dir), name="csv", version="")


def build_loggers(cfg: ExperimentConfig, run_dir: Path) -> list:
    """The configured loggers. A resumed run (``run.resume``) continues each one's history: the CSV
    file keeps its earlier rows, TensorBoard drops events past the checkpoint's step (``purge_step``),
    and wandb resumes the same run id."""
    from lightning.pytorch.loggers import TensorBoardLogger

    lc = cfg.logger
    out = []
    step = _resume_step(cfg, run_dir)
    if lc.csv:
        out.append(_resumable_csv_logger(run_dir, step))
    if lc.wandb:
        mode = lc.wandb_mode or os.environ.get("WANDB_MODE") or "offline"
        os.environ.setdefault("WANDB_SILENT", "true")
        from lightning.pytorch.loggers import WandbLogger

        import hashlib

        # the id names this folder on this machine: same-named runs elsewhere stay separate runs
        rid = f"{run_dir.name}-{hashlib.sha1(str(run_dir.resolve()).encode()).hexdigest()[:8]}"
        out.append(WandbLogger(project=lc.project, name=run_dir.name, save_dir=str(run_dir), offline=mode == "offline",
                               mode=mode, id=rid, resume="allow" if step is not None else None,
                               **({"group": lc.group} if lc.group else {})))
    if lc.tensorboard:
        import importlib.util

        if not (importlib.util.find_spec("tensorboard") or importlib.util.find_spec("tensorboardX")):
            raise ConfigError("logger.tensorboard=true needs the tensorboard package: pip install 'mofusion[tensorboard]'")
        out.append(TensorBoardLogger(save_dir=str(run_dir), name="tensorboard", version="",
                                     **({"purge_step": step} if step is not None else {})))
    return out


def build_strategy(cfg: ExperimentConfig):
    s = cfg.trainer.strategy
    if s == "fsdp":
        from lightning.pytorch.strategies import FSDPStrategy


        kwargs = {}
        if str(cfg.trainer.precision).startswith("bf16"):
            from torch.distributed.fsdp import MixedPrecision

            # bf16 compute and communication, but buffers keep their dtype: the float64 noise-schedule
            # tables and the normaliser must not be cast (alpha_bar[1..4] == 1 in bf16)
            kwargs["mixed_precision"] = MixedPrecision(param_dtype=torch.bfloat16, reduce_dtype=torch.float32,
                                                       buffer_dtype=None)
        return FSDPStrategy(auto_wrap_policy={Block}, state_dict_type="full", **kwargs)
    if s in ("ddp", "ddp_spawn"):
        from lightning.pytorch.strategies import DDPStrategy

        # a batch without conditions skips cross-attention, so its parameters may be unused in a step
        return DDPStrategy(find_unused_parameters=True, start_method="spawn" if s == "ddp_spawn" else "popen")
    if s in ("auto", "single_device"):
        return s
    raise ConfigError(f"trainer.strategy={s!r}; valid: auto, ddp, ddp_spawn, fsdp, single_device")


def resolve_precision(t) -> tuple[str, str]:
    """(precision, why). ``auto``: bf16-mixed where bf16 is fast (a CUDA device with bf16, a CPU with AMX
    or AVX512-BF16), else 32-true; any other value is used as given."""
    if t.precision != "auto":
        return t.precision, "as configured (trainer.precision)"
    fast, why = bf16_is_fast(accelerator_device_type(t.accelerator))
    return ("bf16-mixed" if fast else "32-true"), f"auto: {why}"


def build_trainer(cfg: ExperimentConfig, run_dir: Path, extra_callbacks=()) -> tuple[L.Trainer, LossHistory]:
    t = cfg.trainer
    loggers = build_loggers(cfg, run_dir)
    history = LossHistory(run_dir / "loss.png", enabled=cfg.run.plot)
    ckpt = ModelCheckpoint(dirpath=str(run_dir / "checkpoints"), filename="step{step:06d}",
                           auto_insert_metric_name=False, monitor="val/loss", mode="min",
                           save_top_k=cfg.checkpoint.save_top_k, save_last=True, save_on_train_epoch_end=False,
                           # a run folder copied or moved and resumed overwrites its last.ckpt (no last-v1)
                           enable_version_counter=False)
    callbacks = [ckpt, FinalCheckpoint(ckpt), history, StepEta(t.max_steps), *extra_callbacks]
    if t.enable_progress_bar:
        callbacks.append(TQDMProgressBar(refresh_rate=10))
    if loggers:
        callbacks.append(LearningRateMonitor(logging_interval="step"))
    strategy = build_strategy(cfg)
    # FSDP writes through its own checkpoint path (full state dict on rank 0), not this atomic one
    plugins = [AtomicCheckpointIO()] if cfg.trainer.strategy != "fsdp" else []
    precision, why = resolve_precision(t)
    if launch_rank() == 0:
        print(f"precision: {precision} ({why})")
    val_every = min(t.val_check_interval, t.max_steps) if t.max_steps > 0 else t.val_check_interval
    trainer = L.Trainer(
        accelerator=t.accelerator, devices=t.devices, num_nodes=t.num_nodes, strategy=strategy,
        precision=precision, max_steps=t.max_steps, max_time=t.max_time, val_check_interval=val_every,
        check_val_every_n_epoch=None, log_every_n_steps=t.log_every_n_steps,
        gradient_clip_val=t.gradient_clip_val or None, enable_progress_bar=t.enable_progress_bar,
        deterministic=t.deterministic, logger=loggers or False, callbacks=callbacks, plugins=plugins,
        # the data module shards clips per rank itself; a distributed sampler on top would shard twice
        use_distributed_sampler=False,
        default_root_dir=str(run_dir), num_sanity_val_steps=0)
    return trainer, history


def launch_rank() -> int:
    """Nonzero in every process but the launching rank 0: Lightning's ddp children (LOCAL_RANK only,
    possibly inside a one-task SLURM allocation), torchrun (RANK) and SLURM (SLURM_PROCID)."""
    ranks = [int(os.environ[v]) for v in ("RANK", "SLURM_PROCID", "LOCAL_RANK") if os.environ.get(v, "").isdigit()]
    return max(ranks) if ranks else 0


def _external_world() -> int:
    for v in ("WORLD_SIZE", "SLURM_NTASKS"):
        if os.environ.get(v, "").isdigit():
            return int(os.environ[v])
    return 1


def resolve_run_dir(cfg: ExperimentConfig) -> Path:
    """``out_dir/name``: the given name, or ``<stage>_<preset>_<sources>``; a new run never reuses a folder
    (a suffix is added) unless it resumes. Rank 0 decides and exports ``MOFUSION_RUN_DIR``, which the
    processes Lightning's ``ddp`` launches inherit; under torchrun or SLURM give ``run.name``."""
    base = Path(cfg.run.out_dir)
    name = cfg.run.name or f"{cfg.stage}_{cfg.preset}_{'+'.join(cfg.data.sources)}"
    path = base / name
    if launch_rank() > 0:
        return Path(os.environ.get("MOFUSION_RUN_DIR", path))
    if _external_world() > 1 and not cfg.run.name:
        raise ConfigError("a multi-process launch (torchrun or SLURM) needs run.name, so every rank writes to one folder")
    os.environ.pop("MOFUSION_RUN_DIR", None)
    if cfg.run.resume == "auto" and not (path / "checkpoints" / "last.ckpt").exists() and path.exists() \
            and any(q.is_file() and q.name != "config.yaml" for q in path.rglob("*")):
        raise ConfigError(f"run.resume=auto: {path} holds a run without checkpoints/last.ckpt; remove it or pass "
                          "another run.name")
    if cfg.run.resume:
        return path
    if path.exists() and any(path.iterdir()) and not cfg.run.name:
        k = 1
        while (base / f"{name}_{k}").exists():
            k += 1
        path = base / f"{name}_{k}"
    elif path.exists() and any(path.iterdir()):
        raise ConfigError(f"run folder {path} exists; pass run.resume=last to continue it, or another run.name")
    return path


def resume_path(cfg: ExperimentConfig, run_dir: Path) -> str | None:
    """The checkpoint a run continues from: None (fresh), ``last`` (the folder's last.ckpt, which must
    exist), ``auto`` (last.ckpt when there is one: the same command continues a run cut off by a
    session's end), or a path."""
    r = cfg.run.resume
    if not r:
        return None
    if r == "auto":
        last = run_dir / "checkpoints" / "last.ckpt"
        return str(last) if last.exists() else None
    p = run_dir / "checkpoints" / "last.ckpt" if r == "last" else Path(r)
    if not p.exists():
        raise ConfigError(f"run.resume={r}: no checkpoint at {p}")
    return str(p)


@contextmanager
def run_folder(cfg: ExperimentConfig):
    """Resolve the run folder, check a resume before anything is written or prepared, write the
    config (rank 0), and yield the folder. A run that fails while its fresh folder still holds
    nothing but ``config.yaml`` removes it, so a failed start never blocks its own ``run.name``."""

    check_ranges(cfg)  # configs built in code, not only composed ones
    run_dir = resolve_run_dir(cfg)
    ckpt = resume_path(cfg, run_dir)  # raises now, not after the data prepare
    if ckpt is not None:
        if launch_rank() == 0:
            print(f"resuming {run_dir} from step {_resume_step(cfg, run_dir)} ({ckpt})")
    fresh = not run_dir.exists() or not any(run_dir.iterdir())
    rank0 = launch_rank() == 0
    if rank0:
        write_config(cfg, run_dir)
    try:
        yield run_dir
    except BaseException as exc:
        if fresh and rank0 and run_dir.exists():
            left = [q for q in run_dir.rglob("*") if q.is_file() and q.name != "config.yaml"]
            if not left:
                shutil.rmtree(run_dir, ignore_errors=True)
        if isinstance(exc, (KeyboardInterrupt, SystemExit)) and rank0:
            _resume_hint(cfg, run_dir)
        raise
    finally:
        _finish_wandb()


def _finish_wandb() -> None:
    """Close the process's wandb run: Lightning's logger leaves it open, and the next run in the same
    process (a sweep, a pipeline, a test) would otherwise log into it instead of its own folder."""
    wandb = sys.modules.get("wandb")
    if wandb is not None and getattr(wandb, "run", None) is not None:
        wandb.finish()


def _resume_hint(cfg: ExperimentConfig, run_dir: Path) -> None:
    """After Ctrl-C (Lightning exits on it): how to continue from the last checkpoint."""
    last = run_dir / "checkpoints" / "last.ckpt"
    if not last.exists():
        print(f"interrupted before the first checkpoint; nothing to resume in {run_dir}", file=sys.stderr)
        return
    step = torch.load(last, map_location="cpu", weights_only=False, mmap=True).get("global_step", "?")
    args = [a for a in sys.argv[1:] if not a.startswith(("run.name=", "run.resume="))]
    cmd = " ".join(["mofusion", *args, f"run.name={run_dir.name}", "run.resume=last"])
    if Path(cfg.run.out_dir).resolve() != run_dir.parent.resolve():
        cmd += f" run.out_dir={run_dir.parent}"
    print(f"interrupted; {last} holds step {step}. Continue with:\n  {cmd}", file=sys.stderr)


def write_config(cfg, run_dir: Path) -> None:
    """The resolved config as ``run_dir/config.yaml``, written atomically (a crash never leaves half a file)."""

    atomic_write_text(run_dir / "config.yaml", to_yaml(cfg))


def mark_finished(run_dir: Path, global_step: int) -> None:
    """``finished.json``: the run ended (step or time budget); a pipeline reuses it instead of resuming."""
    atomic_write_text(run_dir / "finished.json", json.dumps({"global_step": global_step}))


def train_stage(cfg: ExperimentConfig, make_module) -> Path:
    """Train any registered stage: the run folder (resume checked first), seeds, the data module,
    ``make_module(cfg, datamodule)`` (the stage's module, its hand-off done), the trainer with the
    configured loggers and checkpoints, resume, and ``finished.json``. Returns the run folder.

    A new stage needs its module class (registered with
    :func:`mofusion.stages.checkpoint.register_stage`) and a ``make_module``; nothing here changes.
    """
    if cfg.run.threads:
        torch.set_num_threads(int(cfg.run.threads))
    with run_folder(cfg) as run_dir:
        L.seed_everything(cfg.run.seed, workers=True, verbose=False)
        dm = MotionDataModule(cfg.data)
        dm.open()
        module = make_module(cfg, dm)
        trainer, _ = build_trainer(cfg, run_dir)
        trainer.fit(module, datamodule=dm, ckpt_path=resume_path(cfg, run_dir))
        if trainer.is_global_zero:
            mark_finished(run_dir, int(trainer.global_step))
        return run_dir
