"""The LaFAN1 in-betweening benchmark: L2Q, L2P and NPSS for n in {5, 15, 30, 45}, per method.

Default data: the shared Bandai-Namco corpus at 30 fps on its native skeleton, the test split
of conf/splits/bandai.yaml (dataset-2 take 006), statistics from its training split, facing from
the skeleton's hips and shoulders. ``--data lafan1 --root DIR`` reads any folder in the LaFAN1
layout (``<name>_subjectK.bvh``; subject 5 test, the others statistics) and follows the
reference code's facing rule. See mofusion/evaluation/inbetween.py and benchmarks/README.md.

Usage: python benchmarks/inbetween.py [--data bandai|lafan1] [--root DIR] [--methods zero_vel,interp]
       [--json PATH] [--out table.md]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", choices=["bandai", "lafan1"], default="bandai")
    ap.add_argument("--root", default=None, help="data folder (default: ../shared/data/bandai-namco)")
    ap.add_argument("--methods", default="zero_vel,interp")
    ap.add_argument("--facing", choices=["lafan1", "skeleton"], default=None)
    ap.add_argument("--json", default=None, help="write {method: {metric: {n: value}}, n_test_windows}")
    ap.add_argument("--out", default="outputs/inbetween.md", help="markdown table path")
    ap.add_argument("--loggers", default="csv", help="comma list of csv, wandb (offline unless WANDB_MODE), none")
    ap.add_argument("--log-dir", default="outputs/inbetween_logs")
    args = ap.parse_args()
    from mofusion.data.source import default_data_root
    from mofusion.evaluation import inbetween as ib

    t0 = time.perf_counter()
    if args.data == "bandai":
        root = Path(args.root) if args.root else default_data_root() / "bandai-namco"
        train, test, skel, fps = ib.bandai_clips(root)
    else:
        if not args.root:
            raise SystemExit("--data lafan1 needs --root DIR (a folder of <name>_subjectK.bvh files)")
        train, test, skel, fps = ib.lafan1_clips(Path(args.root))
    facing = args.facing or ("lafan1" if args.data == "lafan1" else "skeleton")
    bench = ib.Benchmark.build(train, test, skel, fps, facing=facing)
    unknown = [m for m in args.methods.split(",") if m not in ib.METHODS]
    if unknown:
        raise SystemExit(f"unknown methods {unknown}; valid: {sorted(ib.METHODS)}")
    results = bench.evaluate({m: ib.METHODS[m] for m in args.methods.split(",")})
    table = ib.markdown_table(results)
    print(f"{args.data}: {len(train)} statistics clips, {len(test)} test clips, {bench.num_windows} test windows, "
          f"{fps:g} fps, facing={facing}")
    print(table)
    ib.save_results(results, args.json, args.out)
    flat = {f"inbetween/{m}/{k}_n{n}": v for m, r in results.items() if m != "n_test_windows"
            for k, per_n in r.items() for n, v in per_n.items()}
    for name in [x for x in args.loggers.split(",") if x and x != "none"]:
        if name == "csv":
            from lightning.pytorch.loggers import CSVLogger

            lg = CSVLogger(args.log_dir, name="csv", version="")
        elif name == "wandb":
            import os

            from lightning.pytorch.loggers import WandbLogger

            mode = os.environ.get("WANDB_MODE", "offline")
            lg = WandbLogger(project="mofusion", name=f"inbetween-{args.data}", save_dir=args.log_dir, mode=mode,
                             offline=mode == "offline")
        else:
            raise SystemExit(f"unknown logger {name!r}; valid: csv, wandb, none")
        lg.log_hyperparams({"data": args.data, "facing": facing, "n_test_windows": results["n_test_windows"]})
        lg.log_metrics(flat, step=0)
        lg.save()
        if hasattr(lg, "finalize"):
            lg.finalize("success")
        print(f"logged to {name} in {args.log_dir}")
    print(f"table: {args.out}" + (f", json: {args.json}" if args.json else "") + f" ({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
