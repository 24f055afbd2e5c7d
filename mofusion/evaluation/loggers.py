"""Loggers for benchmark scripts: the same Lightning loggers a training run writes, so a benchmark's rows
line up with the runs' metrics in a dashboard (CSV always readable; wandb offline unless ``WANDB_MODE``)."""

from __future__ import annotations

import os
import sys

LOGGERS = ("csv", "tensorboard", "wandb")


def benchmark_loggers(names: str, log_dir: str, run_name: str) -> list:
    """Lightning loggers from a comma list of ``csv``, ``tensorboard``, ``wandb`` (``none`` or empty: no logger).
    Each run of a benchmark gets a new version folder (``<log_dir>/csv/<run_name>/version_K``): a rerun
    never deletes an earlier run's rows."""
    import os as _os

    out = []
    for name in [x.strip() for x in names.split(",") if x.strip() and x.strip() != "none"]:
        if name == "csv":
            from lightning.pytorch.loggers import CSVLogger

            out.append(CSVLogger(_os.path.join(log_dir, "csv"), name=run_name))
        elif name == "tensorboard":
            from lightning.pytorch.loggers import TensorBoardLogger

            out.append(TensorBoardLogger(_os.path.join(log_dir, "tensorboard"), name=run_name))
        elif name == "wandb":
            from lightning.pytorch.loggers import WandbLogger

            mode = os.environ.get("WANDB_MODE", "offline")
            out.append(WandbLogger(project="mofusion", name=run_name, save_dir=log_dir, mode=mode,
                                   offline=mode == "offline"))
        else:
            raise ValueError(f"unknown logger {name!r}; valid: {', '.join(LOGGERS)}, none")
    return out


def log_rows(loggers, metrics: dict[str, float], hparams: dict | None = None) -> None:
    """Every logger gets ``hparams`` and the flat ``metrics`` at step 0, then is flushed and finalised."""
    for lg in loggers:
        lg.log_hyperparams(dict(hparams or {}))
        lg.log_metrics({k: float(v) for k, v in metrics.items()}, step=0)
        if hasattr(lg, "log_table"):  # wandb: the scores as a table too, one row per metric
            lg.log_table("scores", columns=["metric", "value"], data=[[k, float(v)] for k, v in sorted(metrics.items())])
        lg.save()
        if hasattr(lg, "finalize"):
            lg.finalize("success")
    wandb = sys.modules.get("wandb")  # Lightning leaves the wandb run open: the next logger would reuse it
    if any(type(lg).__name__ == "WandbLogger" for lg in loggers) and getattr(wandb, "run", None) is not None:
        wandb.finish()
