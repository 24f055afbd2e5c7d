"""Sampler steps against quality for a fine-tuned in-betweening model: L2Q and L2P at each gap length
with the wall time of the sampling, per sampler x post-processor, over seeds.

Samplers: ancestral over all T = 200 steps, respaced (Nichol and Dhariwal 2021) and DDIM (eta = 0) at a
few step counts; post-processors: vanilla and delta in-painting. Each configuration is scored on the same
windows with the same seeds (one generator per seed and gap length), so rows differ only in the chain.
Scores are the mean over seeds with a 95% t interval over seeds (``mean +- t_{k-1} sd / sqrt(k)``), and
the paired ratio to the ancestral chain with the same post-processor (its 95% bootstrap interval over
windows, seeds averaged first).

``--split val`` scores the validation take (Bandai-Namco dataset-2 take 005) to choose the shipped
default; ``--split test`` (take 006) reports it. ``--choose`` prints the configuration with the lowest
L2Q at the longest gap among those that take at most a tenth of the ancestral chain's time (same
post-processor) and stay within 5% of its L2Q there.

Usage: python benchmarks/sampler_steps.py --ckpt runs/inbetween_skeleton_finetune/checkpoints/last.ckpt
       [--split val|test] [--samplers ancestral:200,respaced:10,...] [--post vanilla,delta]
       [--seeds 0,1,2] [--lengths 15,30] [--json PATH] [--out table.md] [--choose]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from dataclasses import replace

import numpy as np

DEFAULT_SAMPLERS = "ancestral:200,respaced:10,respaced:20,respaced:50,ddim:10,ddim:20,ddim:50"
#: two-sided 95% Student t quantiles by degrees of freedom (k seeds give k - 1)
T95 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262}


def seed_interval(values) -> tuple[float, float]:
    """(mean, half-width of the 95% t interval over seeds); half-width nan for one seed."""
    v = np.asarray(values, dtype=np.float64)
    if len(v) < 2:
        return float(v.mean()), float("nan")
    return float(v.mean()), float(T95.get(len(v) - 1, 1.96) * v.std(ddof=1) / math.sqrt(len(v)))


def paired_ratio(model, reference, num: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """``mean(model) / mean(reference)`` over paired per-window errors, with a 95% bootstrap interval."""
    a, b = np.asarray(model, np.float64), np.asarray(reference, np.float64)
    idx = np.random.default_rng(seed).integers(0, len(a), size=(num, len(a)))
    boot = a[idx].mean(1) / b[idx].mean(1)
    lo, hi = np.quantile(boot, [0.025, 0.975])
    return float(a.mean() / b.mean()), float(lo), float(hi)


def choose(rows: dict, longest: int, margin: float = 0.05, time_share: float = 0.1) -> str | None:
    """The row with the lowest L2Q at ``longest`` among those within ``margin`` of their ancestral
    reference's L2Q there and at most ``time_share`` of its time; None when none qualifies."""
    ok = [k for k, r in rows.items() if r.get("ratio_L2Q") and r["ratio_L2Q"][0] <= 1 + margin
          and r["seconds"] <= time_share * rows[r["reference"]]["seconds"]]
    return min(ok, key=lambda k: rows[k]["L2Q"][longest][0]) if ok else None


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--ckpt", required=True, help="an in-betweening fine-tuned checkpoint")
    ap.add_argument("--data", default="bandai")
    ap.add_argument("--root", default=None)
    ap.add_argument("--split", choices=["val", "test"], default="test")
    ap.add_argument("--samplers", default=DEFAULT_SAMPLERS, help="kind:steps list (kind: ancestral, respaced, ddim)")
    ap.add_argument("--post", default="vanilla,delta")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--lengths", default="15,30")
    ap.add_argument("--json", default=None)
    ap.add_argument("--out", default=None, help="markdown table path")
    ap.add_argument("--choose", action="store_true", help="print the cheapest configuration within 5%% of ancestral")
    args = ap.parse_args()
    import torch

    from mofusion.diffusion.samplers import SAMPLERS
    from mofusion.evaluation import inbetween as ib
    from mofusion.run.inbetween import load_finetuned
    from mofusion.utils.io import atomic_write_text

    samplers = []
    for spec in args.samplers.split(","):
        kind, _, steps = spec.partition(":")
        if kind not in SAMPLERS or not steps.isdigit():
            raise SystemExit(f"--samplers: {spec!r} is not kind:steps with kind in {sorted(SAMPLERS)}")
        samplers.append((kind, int(steps)))
    posts = args.post.split(",")
    seeds = [int(s) for s in args.seeds.split(",")]
    lengths = tuple(int(n) for n in args.lengths.split(","))
    longest = max(lengths)

    module = load_finetuned(args.ckpt)
    train, test, skel, fps = ib.source_clips(args.data, args.root, held_out=args.split)
    bench = ib.Benchmark.build(train, test, skel, fps, facing=ib.facing_rule(args.data))
    print(f"{args.data} {args.split}: {len(test)} clips, {bench.num_windows} windows; torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads, {platform.processor() or platform.machine()}", flush=True)
    base = module.task
    rows: dict = {}
    for post in posts:
        for kind, steps in samplers:
            name = f"{kind}-{200 if kind == 'ancestral' else steps}/{post}"
            module.task = replace(base, sampler=kind, sample_steps=steps)
            runs, secs = [], []
            for seed in seeds:
                t0 = time.perf_counter()
                runs.append(bench.evaluate({name: ib.model_method(module, post, seed)}, lengths, detail=True)[name])
                secs.append(time.perf_counter() - t0)
            row = {m: {n: seed_interval([r[m][n] for r in runs]) for n in lengths} for m in ("L2Q", "L2P")}
            row["per_window"] = {m: {n: np.mean([r["per_window"][m][n] for r in runs], 0).tolist() for n in lengths}
                                 for m in ("L2Q", "L2P")}
            row.update(seconds=float(np.mean(secs)), sampler=kind, steps=200 if kind == "ancestral" else steps,
                       post=post, seeds=len(seeds))
            rows[name] = row
            print(f"{name}: " + ", ".join(f"n={n} L2Q {row['L2Q'][n][0]:.3f} L2P {row['L2P'][n][0]:.3f}"
                                          for n in lengths) + f" ({row['seconds']:.0f} s per seed)", flush=True)
    module.task = base
    for name, row in rows.items():
        ref = f"ancestral-200/{row['post']}"
        row["reference"] = ref if ref in rows else None
        if row["reference"] and ref != name:
            row["ratio_L2Q"] = paired_ratio(row["per_window"]["L2Q"][longest], rows[ref]["per_window"]["L2Q"][longest])
        else:
            row["ratio_L2Q"] = None

    def cell(v):
        m, h = v
        return f"{m:.3f}" if math.isnan(h) else f"{m:.3f} ± {h:.3f}"

    head = (["sampler", "steps", "post"] + [f"L2Q@{n}" for n in lengths] + [f"L2P@{n}" for n in lengths]
            + [f"L2Q@{longest} / ancestral", "s per seed", "time / ancestral"])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, r in rows.items():
        ref = rows.get(r["reference"]) if r["reference"] else None
        ratio = "" if not r["ratio_L2Q"] else "{:.3f} [{:.3f}, {:.3f}]".format(*r["ratio_L2Q"])
        share = f"{r['seconds'] / ref['seconds']:.3f}" if ref else ""
        lines.append("| " + " | ".join([r["sampler"], str(r["steps"]), r["post"]]
                                        + [cell(r["L2Q"][n]) for n in lengths] + [cell(r["L2P"][n]) for n in lengths]
                                        + [ratio, f"{r['seconds']:.1f}", share]) + " |")
    table = "\n".join(lines)
    caption = (f"{args.data} {args.split} split, {bench.num_windows} windows, seeds {args.seeds} (mean ± 95% t "
               f"interval over seeds); wall time of scoring every gap length once, on "
               f"{os.cpu_count()} CPU threads ({platform.processor() or platform.machine()})")
    print(caption)
    print(table)
    pick = choose(rows, longest) if args.choose else None
    if args.choose:
        print(f"choice ({args.split}): {pick or 'none qualifies'}")
    if args.out:
        atomic_write_text(args.out, caption + "\n\n" + table + "\n" + (f"\nchoice: {pick}\n" if args.choose else ""))
    if args.json:
        out = {k: {kk: vv for kk, vv in v.items() if kk != "per_window"} for k, v in rows.items()}
        atomic_write_text(args.json, json.dumps({"split": args.split, "windows": bench.num_windows, "rows": out,
                                                 "choice": pick}, indent=1, default=str))


if __name__ == "__main__":
    main()
