"""Reporting in-betweening results: averages over seeds, bootstrap intervals, the markdown table, and
one writer (JSON, markdown, loggers) shared by ``mofusion row`` and ``benchmarks/inbetween.py``."""

from __future__ import annotations

import json

import numpy as np

from mofusion.evaluation.inbetween.protocol import LENGTHS
from mofusion.evaluation.loggers import log_rows
from mofusion.utils.io import atomic_write_text


def mean_over_seeds(runs: list[dict]) -> dict:
    """Average :meth:`Benchmark.evaluate` results (with ``detail``) of the same methods over sampling seeds:
    scores and discontinuities by their mean, per-window errors window by window."""
    out: dict = {"n_test_windows": runs[0]["n_test_windows"]}
    for name in [k for k in runs[0] if k != "n_test_windows"]:
        r0 = runs[0][name]
        res: dict = {}
        for m in ("L2Q", "L2P", "NPSS"):
            res[m] = {n: float(np.mean([r[name][m][n] for r in runs])) for n in r0[m]}
        if "per_window" in r0:
            res["per_window"] = {m: {n: np.mean([r[name]["per_window"][m][n] for r in runs], 0).tolist()
                                     for n in r0["per_window"][m]} for m in ("L2Q", "L2P")}
            res["discontinuity"] = {n: float(np.mean([r[name]["discontinuity"][n] for r in runs]))
                                    for n in r0["discontinuity"]}
        res["seeds"] = len(runs)
        out[name] = res
    return out


def bootstrap_improvement(model: list[float], baseline: list[float], num: int = 2000, seed: int = 0,
                          level: float = 0.95) -> tuple[float, float, float]:
    """Relative improvement ``1 - mean(model) / mean(baseline)`` over paired per-window errors, and its
    bootstrap interval (windows resampled with replacement): (estimate, low, high)."""
    a, b = np.asarray(model, dtype=np.float64), np.asarray(baseline, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired errors differ in shape: {a.shape} vs {b.shape}")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(a), size=(num, len(a)))
    boot = 1.0 - a[idx].mean(1) / b[idx].mean(1)
    lo, hi = np.quantile(boot, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(1.0 - a.mean() / b.mean()), float(lo), float(hi)


def markdown_table(results: dict, lengths=LENGTHS) -> str:
    methods = [k for k in results if k != "n_test_windows"]
    lengths = [n for n in lengths if n in results[methods[0]]["L2Q"]] if methods else lengths
    head = "| method | " + " | ".join(f"{m} n={n}" for m in ("L2Q", "L2P", "NPSS") for n in lengths) + " |"
    sep = "| --- |" + " --- |" * (3 * len(lengths))
    rows = [head, sep]
    for name in methods:
        r = results[name]
        rows.append(f"| {name} | " + " | ".join(f"{r[m][n]:.4f}" for m in ("L2Q", "L2P", "NPSS") for n in lengths) + " |")
    return "\n".join(rows) + f"\n\n{results['n_test_windows']} test windows"


def save_results(results: dict, json_path: str | None, md_path: str | None, lengths=LENGTHS) -> None:
    """The results as JSON and the markdown table, each written atomically (either path may be None)."""
    if json_path:
        atomic_write_text(json_path, json.dumps(results, indent=1))
    if md_path:
        atomic_write_text(md_path, markdown_table(results, lengths) + "\n")


def flat_metrics(results: dict) -> dict[str, float]:
    """``inbetween/<method>/<metric>_n<n>`` -> value, for the loggers' dashboards."""
    return {f"inbetween/{m}/{k}_n{n}": float(v) for m, r in results.items() if m != "n_test_windows"
            for k, per_n in r.items() if k in ("L2Q", "L2P", "NPSS", "discontinuity") for n, v in per_n.items()}


def write_report(results: dict, json_path: str | None, md_path: str | None, loggers=(), hparams: dict | None = None,
                 lengths=LENGTHS) -> str:
    """The one writer of in-betweening results, for ``mofusion row`` and ``benchmarks/inbetween.py``: JSON and
    markdown (atomic), and every Lightning logger in ``loggers`` gets ``hparams`` and the flat scores at
    step 0, so rows line up in a dashboard. Returns the markdown table."""
    save_results(results, json_path, md_path, lengths)
    flat = flat_metrics(results)
    log_rows(loggers, flat, hparams)
    return markdown_table(results, lengths)


def improvement_lines(results: dict, methods, lengths=(15, 30), baseline: str = "interp") -> str:
    """``method n=15 L2Q: +31.2% [27.0, 35.1] over interp`` lines: the relative improvement of the
    (seed-averaged) per-window errors and its bootstrap 95% interval over test windows."""
    lines = []
    for m in methods:
        for n in lengths:
            for metric in ("L2Q", "L2P"):
                pw = results[m]["per_window"][metric]
                if n not in pw:
                    continue
                est, lo, hi = bootstrap_improvement(pw[n], results[baseline]["per_window"][metric][n])
                lines.append(f"{m} n={n} {metric}: {100 * est:+.1f}% [{100 * lo:.1f}, {100 * hi:.1f}] over {baseline}")
    return "\n".join(lines)
