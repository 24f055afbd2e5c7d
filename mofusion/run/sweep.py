"""``mofusion sweep`` (a grid of ``mofusion row`` runs) and ``mofusion report`` (its summary from finished rows).

The grid is :class:`~mofusion.run.config.SweepConfig`'s presets x inits. Each preset is pretrained once
(``<root>/pretrain_<preset>``) and shared by its ``pretrained`` rows; ``scratch`` rows fine-tune a random
backbone for the same steps (``init_from=scratch``). Rows run one after another in this process, each a
``mofusion row`` with its own folders (``<root>/<preset>_<init>_{warmup,finetune,bench}``) and the
configured trainer (a Lightning strategy, DDP or FSDP, for several devices). A row whose benchmark is
written is skipped; an interrupted one resumes from its ``last.ckpt``, on this machine or another that
sees the folder; a failed one is recorded in ``sweep.json`` and the next row starts.

The summary (``summary.md``, ``summary.csv``, ``metrics_vs_parameters.png``, ``losses.png``) is written beside
the rows after every row, and logged to the configured loggers: a wandb Table and images, TensorBoard's
hparams view (one version per row), CSV.
"""

from __future__ import annotations

import csv
import io
import json
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from mofusion.errors import ConfigError
from mofusion.run.config import ExperimentConfig, compose
from mofusion.utils.io import atomic_path, atomic_write_text

INITS = ("pretrained", "scratch")


@dataclass(frozen=True)
class SweepRow:
    """One grid cell: the row's name, its model preset and how its backbone starts."""

    name: str
    preset: str
    init: str


def sweep_root(cfg: ExperimentConfig) -> Path:
    return Path(cfg.run.out_dir) / (cfg.run.name or "sweep")


def grid(cfg: ExperimentConfig) -> list[SweepRow]:
    """The rows, preset-major (a preset's pretraining is followed by its rows)."""
    sw = cfg.sweep
    bad = [i for i in sw.inits if i not in INITS]
    if bad:
        raise ConfigError(f"sweep.inits={sw.inits}: {bad[0]!r} is not one of {list(INITS)}")
    if not sw.presets:
        raise ConfigError("sweep.presets is empty: name at least one model preset (conf/model/)")
    return [SweepRow(f"{p}_{i}", p, i) for p in sw.presets for i in sw.inits]


def _passthrough(cfg: ExperimentConfig, group: str) -> list[str]:
    """Overrides every run of the sweep shares: the loggers (with the group) and the trainer's devices."""
    lc, t = cfg.logger, cfg.trainer
    out = [f"logger.csv={lc.csv}", f"logger.wandb={lc.wandb}", f"logger.tensorboard={lc.tensorboard}",
           f"logger.project={lc.project}", f"logger.group={group}", f"trainer.accelerator={t.accelerator}",
           f"trainer.devices={t.devices}", f"trainer.strategy={t.strategy}", f"trainer.precision={t.precision}",
           f"trainer.num_nodes={t.num_nodes}", f"trainer.enable_progress_bar={t.enable_progress_bar}"]
    if lc.wandb_mode:
        out.append(f"logger.wandb_mode={lc.wandb_mode}")
    return out


def pretrain_config(cfg: ExperimentConfig, preset: str, root: Path, group: str) -> ExperimentConfig:
    """A preset's shared pretraining: ``sweep.pretrain_experiment`` at that preset, resumable in ``root``."""
    return compose([f"experiment={cfg.sweep.pretrain_experiment}", f"model={preset}", *cfg.sweep.pretrain_overrides,
                    *_passthrough(cfg, group), f"run.out_dir={root}", f"run.name=pretrain_{preset}",
                    "run.resume=auto", "run.num_samples=0"], stage="pretrain")


def row_config(argv: list[str], cfg: ExperimentConfig, row: SweepRow, root: Path, group: str,
               init_from: str) -> ExperimentConfig:
    """The row's ``mofusion row`` config: the sweep's own arguments at the row's preset."""
    return compose([*argv, f"model={row.preset}", *_passthrough(cfg, group), f"run.out_dir={root}",
                    f"run.name={row.name}", f"init_from={init_from}"], stage="finetune_inbetween")


def _parameters(cfg: ExperimentConfig) -> int:
    """The denoiser's parameter count at this config's preset, without allocating it."""
    import torch

    from mofusion.motion.features import FeatureSpec
    from mofusion.nn.denoiser import Denoiser
    from mofusion.skeleton import canonical_skeleton

    with torch.device("meta"):
        return sum(p.numel() for p in Denoiser(cfg.model, FeatureSpec(canonical_skeleton().num_joints).dim).parameters())


def _row_done(root: Path, row: SweepRow) -> bool:
    return (root / f"{row.name}_bench" / "row.json").exists()


def _status(root: Path, row: SweepRow) -> str:
    if _row_done(root, row):
        return "done"
    if any((root / f"{row.name}_{part}" / "checkpoints" / "last.ckpt").exists() for part in ("warmup", "finetune")):
        return "partial (resumes)"
    return "to run"


def dry_run(argv: list[str], cfg: ExperimentConfig) -> str:
    """The rows, their steps and an estimate of their disk (checkpoints: weights, EMA and two Adam moments in
    float32 per parameter, ``last`` plus ``checkpoint.save_top_k`` per training run)."""
    root, group = sweep_root(cfg), cfg.logger.group or cfg.run.name or "sweep"
    rows = grid(cfg)
    lines = [f"sweep {root} (group {group}): {len(rows)} rows", "",
             "| run | preset | parameters | init | pretrain steps | warm-up steps | fine-tune steps | disk | status |",
             "|---|---|---|---|---|---|---|---|---|"]
    total_disk, total_steps = 0, 0
    for preset in dict.fromkeys(r.preset for r in rows):
        proot = Path(cfg.sweep.pretrain_from) if cfg.sweep.pretrain_from else root
        pre = pretrain_config(cfg, preset, proot, group)
        n = _parameters(pre)
        files = 1 + pre.checkpoint.save_top_k
        if any(r.preset == preset and r.init == "pretrained" for r in rows):
            done = (proot / f"pretrain_{preset}" / "finished.json").exists()
            disk = 0 if done else 16 * n * files
            lines.append(f"| pretrain_{preset} | {preset} | {n / 1e6:.2f}M | | {pre.trainer.max_steps} | | | "
                         f"{disk / 2**20:.0f} MiB | {'done' if done else 'to run'} |")
            total_disk += disk
            total_steps += 0 if done else pre.trainer.max_steps
        for row in (r for r in rows if r.preset == preset):
            rc = row_config(argv, cfg, row, root, group, "scratch")
            warm = rc.pipeline.warmup_steps if (row.init == "pretrained" and rc.adapter.kind != "none") else 0
            disk = 16 * n * files * (2 if warm else 1)
            status = _status(root, row)
            lines.append(f"| {row.name} | {preset} | {n / 1e6:.2f}M | {row.init} | | {warm or ''} | "
                         f"{rc.trainer.max_steps} | {disk / 2**20:.0f} MiB | {status} |")
            total_disk += disk
            total_steps += 0 if status == "done" else warm + rc.trainer.max_steps
    lines += ["", f"left to train: {total_steps} steps (budgets in steps, wall time depends on the machine); "
                  f"disk at most {total_disk / 2**20:.0f} MiB"]
    return "\n".join(lines)


def _record(root: Path, state: dict) -> None:
    atomic_write_text(root / "sweep.json", json.dumps(state, indent=1))


def run_sweep(argv: list[str], cfg: ExperimentConfig) -> Path:
    """Run every row not done yet, one after another; returns the sweep's folder (with its summary)."""
    from mofusion.run.inbetween import SCRATCH, run_row
    from mofusion.run.pretrain import run_pretrain
    from mofusion.run.trainer import launch_rank

    root, group = sweep_root(cfg), cfg.logger.group or cfg.run.name or "sweep"
    rows = grid(cfg)
    root.mkdir(parents=True, exist_ok=True)
    state_path = root / "sweep.json"
    state = json.loads(state_path.read_text()) if state_path.exists() else {}
    state.update(group=group, argv=list(argv), rows=state.get("rows", {}))
    rank0 = launch_rank() == 0
    pretrained: dict[str, str | BaseException] = {}
    for row in rows:
        rec = state["rows"].setdefault(row.name, {})
        rec.update(preset=row.preset, init=row.init)
        if _row_done(root, row):
            print(f"[sweep] {row.name}: done, skipped")
            rec["status"] = "done"
            continue
        t0 = time.perf_counter()
        try:
            if row.init == "pretrained":
                if row.preset not in pretrained:
                    proot = Path(cfg.sweep.pretrain_from) if cfg.sweep.pretrain_from else root
                    pcfg = pretrain_config(cfg, row.preset, proot, group)
                    pdir = proot / f"pretrain_{row.preset}"
                    try:
                        if not (pdir / "finished.json").exists():
                            print(f"[sweep] pretraining {row.preset} ({pcfg.trainer.max_steps} steps) in {pdir}")
                            run_pretrain(pcfg)
                        else:
                            print(f"[sweep] pretraining {row.preset}: reusing {pdir}")
                        pretrained[row.preset] = str(pdir / "checkpoints" / "last.ckpt")
                    except Exception as e:  # noqa: BLE001 - recorded; the preset's pretrained rows fail with it
                        pretrained[row.preset] = e
                got = pretrained[row.preset]
                if isinstance(got, BaseException):
                    raise RuntimeError(f"the {row.preset} pretraining failed: {type(got).__name__}: {got}") from got
                init = got
            else:
                init = SCRATCH
            print(f"[sweep] row {row.name} ({row.preset}, {row.init})")
            if rank0:
                rec.update(status="running", started=time.strftime("%Y-%m-%d %H:%M:%S"))
                _record(root, state)
            run_row(row_config(argv, cfg, row, root, group, init))
            rec.update(status="done", seconds=round(time.perf_counter() - t0, 1), error=None)
        except Exception as e:  # noqa: BLE001 - a failed row is recorded and the next one starts
            rec.update(status="failed", seconds=round(time.perf_counter() - t0, 1),
                       error=f"{type(e).__name__}: {e}", traceback=traceback.format_exc()[-4000:])
            print(f"[sweep] row {row.name} FAILED: {type(e).__name__}: {e} (recorded in {state_path})")
        if rank0:
            _record(root, state)
            try:
                write_summary([root], root, cfg.sweep.metrics, loggers=_summary_loggers(cfg, root, group))
            except Exception as e:  # noqa: BLE001 - a summary problem never stops the grid
                print(f"[sweep] summary not written: {type(e).__name__}: {e}")
    failed = [n for n, r in state["rows"].items() if r.get("status") == "failed"]
    print(f"[sweep] {len(rows) - len(failed)} of {len(rows)} rows done; summary in {root / 'summary.md'}"
          + (f"; failed: {', '.join(failed)} (see {state_path}; rerun the same command to retry them)" if failed else ""))
    return root


# ----------------------------------------------------------------------------- the summary
def _summary_loggers(cfg: ExperimentConfig, root: Path, group: str) -> dict:
    return {"csv": cfg.logger.csv, "wandb": cfg.logger.wandb, "tensorboard": cfg.logger.tensorboard,
            "group": group, "project": cfg.logger.project, "wandb_mode": cfg.logger.wandb_mode}


def collect_rows(dirs: list[Path]) -> list[dict]:
    """Every finished row (``row.json`` with its results) under ``dirs``, sorted by init then parameters."""
    rows = []
    for d in dirs:
        d = Path(d)
        if not d.exists():
            raise ConfigError(f"{d}: no such run folder")
        for rec_path in sorted([d / "row.json"] if (d / "row.json").exists() else d.rglob("row.json")):
            rec = json.loads(rec_path.read_text())
            res_path = rec_path.parent / rec["results"]
            if not res_path.exists():
                raise ConfigError(f"{rec_path}: its results file {res_path} is missing")
            rec["scores"] = json.loads(res_path.read_text())
            rec["bench"] = str(rec_path.parent)
            rows.append(rec)
    return sorted(rows, key=lambda r: (r["init"] != "pretrained", r["parameters"], r["row"]))


def metric_value(rec: dict, metric: str, method: str | None = None) -> float:
    """``L2Q@30`` of the row's first post-processor (or ``method``, e.g. ``interp``)."""
    name, _, n = metric.partition("@")
    if not n.isdigit() or name not in ("L2Q", "L2P", "NPSS"):
        raise ConfigError(f"sweep.metrics: {metric!r} is not METRIC@N with METRIC in L2Q, L2P, NPSS")
    scores = rec["scores"][method or rec["postprocessors"][0]][name]
    if n not in scores and int(n) not in scores:
        raise ConfigError(f"{rec['bench']}: no {name} at n={n} (the row scored n in {sorted(scores)})")
    return float(scores.get(n, scores.get(int(n))))


def _loss_curve(finetune: Path) -> tuple[list[int], list[float]]:
    path = Path(finetune) / "csv" / "metrics.csv"
    steps, losses = [], []
    if path.exists():
        with open(path) as f:
            for r in csv.DictReader(f):
                if r.get("train/loss"):
                    steps.append(int(float(r["step"])))
                    losses.append(float(r["train/loss"]))
    return steps, losses


def summary_table(rows: list[dict], metrics: list[str]) -> tuple[str, list[list]]:
    """The markdown table and the CSV rows (header first) of ``rows``, with Interp as the reference row."""
    head = ["row", "preset", "parameters", "init", "pretrain steps", "warm-up steps", "fine-tune steps", *metrics]
    data = [[r["row"], r["preset"], r["parameters"], r["init"], r["pretrain_steps"] or 0, r["warmup_steps"],
             r["finetune_steps"], *[round(metric_value(r, m), 4) for m in metrics]] for r in rows]
    if rows:
        data.append(["interp", "", "", "", "", "", "", *[round(metric_value(rows[0], m, "interp"), 4) for m in metrics]])
    md = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for d in data:
        md.append("| " + " | ".join(f"{v / 1e6:.2f}M" if i == 2 and v else (f"{v:.3f}" if isinstance(v, float) else str(v))
                                    for i, v in enumerate(d)) + " |")
    return "\n".join(md), [head, *data]


def gap_table(rows: list[dict], metrics: list[str]) -> str:
    """Pretrained against scratch at each preset with both rows: ``1 - pretrained / scratch`` of the
    per-window errors (positive: pretraining helps) with a 95% bootstrap interval over test windows, for
    the L2Q / L2P metrics; and the boundary discontinuity (m/s) of both at the longest gap."""
    from mofusion.evaluation.inbetween.report import bootstrap_improvement

    paired = [m for m in metrics if m.split("@")[0] in ("L2Q", "L2P")]
    by = {(r["preset"], r["init"]): r for r in rows}
    presets = sorted({r["preset"] for r in rows}, key=lambda p: min(r["parameters"] for r in rows if r["preset"] == p))
    longest = max((m.split("@")[1] for m in paired), key=int, default=None)
    head = ["preset", "parameters", *[f"{m} gain" for m in paired]]
    if longest:
        head.append(f"jump@{longest} pretrained / scratch (m/s)")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for p in presets:
        a, b = by.get((p, "pretrained")), by.get((p, "scratch"))
        if not (a and b):
            continue
        cells = [p, f"{a['parameters'] / 1e6:.2f}M"]
        for m in paired:
            name, n = m.split("@")
            pa = a["scores"][a["postprocessors"][0]]["per_window"][name][n]
            pb = b["scores"][b["postprocessors"][0]]["per_window"][name][n]
            est, lo, hi = bootstrap_improvement(pa, pb)
            cells.append(f"{100 * est:+.1f}% [{100 * lo:+.1f}, {100 * hi:+.1f}]")
        if longest:
            ja = a["scores"][a["postprocessors"][0]]["discontinuity"][longest]
            jb = b["scores"][b["postprocessors"][0]]["discontinuity"][longest]
            cells.append(f"{ja:.3f} / {jb:.3f}")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) if len(lines) > 2 else ""


def write_summary(dirs: list[Path], out: Path, metrics: list[str], loggers: dict | None = None) -> Path:
    """``summary.md``, ``summary.csv``, ``metrics_vs_parameters.png`` and ``losses.png`` in ``out`` from the
    finished rows under ``dirs``; logged to ``loggers`` (:func:`_summary_loggers`' dict) when given."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    rows = collect_rows(dirs)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    md, table = summary_table(rows, metrics)
    note = ("Scores of each row's first post-processor, mean over its seeds (lower is better); pretrain steps are "
            "shared by a preset's pretrained rows. Scratch rows train only their fine-tuning steps; interp is the "
            "benchmark's interpolation baseline.")
    gaps = gap_table(rows, metrics)
    gap_note = ("\n\nPretrained against scratch, paired over test windows (positive: the pretrained row's error "
                f"is lower; 95% bootstrap intervals):\n\n{gaps}\n" if gaps else "\n")
    atomic_write_text(out / "summary.md", f"{note}\n\n{md}\n{gap_note}")
    buf = io.StringIO()
    csv.writer(buf).writerows(table)
    atomic_write_text(out / "summary.csv", buf.getvalue())

    fig, axes = plt.subplots(1, len(metrics), figsize=(3.6 * len(metrics), 3.4), dpi=110, squeeze=False)
    for ax, m in zip(axes[0], metrics):
        for init, style in (("pretrained", "o-"), ("scratch", "s--")):
            pts = sorted((r["parameters"], metric_value(r, m)) for r in rows if r["init"] == init)
            if pts:
                ax.plot([p / 1e6 for p, _ in pts], [v for _, v in pts], style, label=init)
        if rows:
            ax.axhline(metric_value(rows[0], m, "interp"), color="grey", lw=0.8, ls=":", label="interp")
        ax.set_xscale("log")
        sizes = sorted({r["parameters"] / 1e6 for r in rows})
        ax.set_xticks(sizes, [f"{v:.2g}" for v in sizes])
        ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        ax.set_xlabel("parameters (M)")
        ax.set_title(m)
        ax.grid(alpha=0.3)
    axes[0][0].legend()
    fig.tight_layout()
    with atomic_path(out / "metrics_vs_parameters.png") as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    for r in rows:
        steps, losses = _loss_curve(Path(r["finetune"]))
        if steps:
            k = max(1, len(losses) // 40)
            sm = [sum(losses[i - k + 1: i + 1]) / k for i in range(k - 1, len(losses))]
            ax.plot(steps[k - 1:], sm, "-" if r["init"] == "pretrained" else "--", label=r["row"])
    ax.set_xlabel("fine-tuning step")
    ax.set_ylabel("train loss")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    if ax.get_lines():
        ax.legend(fontsize=7)
    fig.tight_layout()
    with atomic_path(out / "losses.png") as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    if loggers:
        _log_summary(out, rows, table, metrics, loggers)
    return out / "summary.md"


def _log_summary(out: Path, rows: list[dict], table: list[list], metrics: list[str], lg: dict) -> None:
    """The summary in the loggers: wandb (a Table, both figures), TensorBoard (an hparams entry per row),
    CSV (one metrics row per grid row, the group as a hyperparameter)."""
    group = lg.get("group") or "sweep"
    if lg.get("csv"):
        from lightning.pytorch.loggers import CSVLogger

        c = CSVLogger(str(out / "summary_logs"), name="csv", version="")
        c.log_hyperparams({"group": group, "rows": len(rows)})
        for i, r in enumerate(rows):
            c.log_metrics({"parameters": float(r["parameters"]), "pretrained": float(r["init"] == "pretrained"),
                           **{m: metric_value(r, m) for m in metrics}}, step=i)
        c.save()
    if lg.get("tensorboard"):
        from lightning.pytorch.loggers import TensorBoardLogger

        for r in rows:
            tb = TensorBoardLogger(str(out / "summary_logs"), name="tensorboard", version=r["row"],
                                   default_hp_metric=False)
            tb.log_hyperparams({"preset": r["preset"], "init": r["init"], "parameters": r["parameters"],
                                "group": group}, {f"hp/{m}": metric_value(r, m) for m in metrics})
            tb.save()
    if lg.get("wandb"):
        import os

        from lightning.pytorch.loggers import WandbLogger

        mode = lg.get("wandb_mode") or os.environ.get("WANDB_MODE") or "offline"
        os.environ.setdefault("WANDB_SILENT", "true")
        w = WandbLogger(project=lg.get("project") or "mofusion", name=f"{group}-summary", group=group,
                        save_dir=str(out / "summary_logs"), mode=mode, offline=mode == "offline")
        w.log_table("sweep/summary", columns=[str(c) for c in table[0]], data=[list(map(str, d)) for d in table[1:]])
        w.log_image("sweep/metrics_vs_parameters", [str(out / "metrics_vs_parameters.png")])
        w.log_image("sweep/losses", [str(out / "losses.png")])
        w.finalize("success")
        from mofusion.run.trainer import _finish_wandb

        _finish_wandb()


def report(dirs: list[str], out: str | None, metrics: list[str] | None = None, loggers: str = "csv") -> Path:
    """``mofusion report RUN_DIR...``: the sweep's summary regenerated from finished rows, no training."""
    from mofusion.run.config import SweepConfig

    paths = [Path(d) for d in dirs]
    rows = collect_rows(paths)
    if not rows:
        raise ConfigError(f"no finished rows (row.json) under {', '.join(dirs)}")
    names = {x.strip() for x in loggers.split(",") if x.strip() and x.strip() != "none"}
    bad = names - {"csv", "tensorboard", "wandb"}
    if bad:
        raise ConfigError(f"--loggers: unknown {sorted(bad)}; valid: csv, tensorboard, wandb, none")
    group = next((r.get("group") for r in rows if r.get("group")), None)
    lg = {k: k in names for k in ("csv", "tensorboard", "wandb")} | {"group": group, "project": "mofusion"}
    return write_summary(paths, Path(out) if out else paths[0], metrics or SweepConfig().metrics, loggers=lg)
