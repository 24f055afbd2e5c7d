"""The LaFAN1 in-betweening benchmark: L2Q, L2P and NPSS for n in {5, 15, 30, 45}, per method.

Default data: the shared Bandai-Namco corpus at 30 fps on its native skeleton, the test split
of conf/splits/bandai.yaml (dataset-2 take 006), statistics from its training split, facing from
the skeleton's hips and shoulders. ``--data NAME --root DIR`` reads any registered source with a
test split through the same code: ``--data lafan1 --root DIR`` a folder in the LaFAN1 layout
(``<name>_subjectK.bvh``; subject 5 test, the others statistics), with the reference code's facing
rule. See mofusion/evaluation/inbetween/ and benchmarks/README.md.

Fine-tuned models (``mofusion finetune`` or ``mofusion row``) join the table with ``--ckpt``:
``--ckpt runs/inbetween_skeleton_finetune/checkpoints/last.ckpt --post vanilla,repaint,delta``
scores each post-processor with the same model, sampler (``--steps``, default the checkpoint's)
and seeds (``--seeds``, scores averaged), then prints the improvement over Interp with a
bootstrap 95% interval over test windows, and the boundary discontinuity. A checkpoint without
an adapter (the manual-retargeting baseline) is scored through retargeting and back, as is a pretraining
checkpoint never fine-tuned (zero-shot in-betweening: in-painting with the known frames noised at every
step of the respaced sampler, ``--post delta`` or ``vanilla``, the chain started from the interpolation
at ``--strength``, default the task's; ``--samples K`` scores the mean of K fills). A prior pretrained with
``diffusion.clean_spans`` gets its known frames clean at step 0 instead of noised.
``--ckpt LABEL=PATH`` names the rows ``LABEL/post``. ``--methods ...,interp_blend`` adds Interp through the
border blend that ends zero-shot in-betweening (``--blend-s``), and the rows' intervals are then printed
against it too: what a zero-shot row gains over it is the model's.

Usage: python benchmarks/inbetween.py [--data bandai|lafan1] [--root DIR] [--methods zero_vel,interp,interp_blend]
       [--ckpt [LABEL=]PATH ...] [--post delta] [--seeds 0,1,2] [--steps K] [--strength 1,0.5]
       [--samples K] [--split val|test] [--lengths 5,15,30,45]
       [--json PATH] [--out table.md]
"""

from __future__ import annotations

import argparse
import time


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default="bandai", help="a registered source with a test split (bandai, lafan1, ...)")
    ap.add_argument("--root", default=None, help="its data folder (default: the source's, e.g. ../shared/data/bandai-namco)")
    ap.add_argument("--methods", default="zero_vel,interp")
    ap.add_argument("--facing", choices=["lafan1", "skeleton"], default=None)
    ap.add_argument("--json", default=None, help="write {method: {metric: {n: value}}, n_test_windows}")
    ap.add_argument("--out", default="outputs/inbetween.md", help="markdown table path")
    ap.add_argument("--loggers", default="csv", help="comma list of csv, tensorboard, wandb (offline unless WANDB_MODE), none")
    ap.add_argument("--log-dir", default="outputs/inbetween_logs")
    ap.add_argument("--ckpt", action="append", default=[], help="[LABEL=]PATH of a fine-tuned checkpoint (repeatable)")
    ap.add_argument("--post", default="delta", help="post-processors for --ckpt: vanilla,repaint,delta")
    ap.add_argument("--seeds", default="0,1,2", help="sampling seeds, scores averaged")
    ap.add_argument("--steps", type=int, default=None, help="respaced sampling steps (default: the checkpoint's)")
    ap.add_argument("--strength", default=None,
                    help="pretraining checkpoints (zero-shot): comma list of chain strengths, each its own rows "
                    "LABEL@s/post (1 starts from noise, below 1 from the interpolation noised part-way; default: "
                    "the zero-shot default)")
    ap.add_argument("--samples", type=int, default=None,
                    help="pretraining checkpoints (zero-shot): average this many fills per window (rows LABEL@s/post "
                    "become LABEL@s*K/post; default one fill)")
    ap.add_argument("--blend-s", type=float, default=None,
                    help="pretraining checkpoints (zero-shot): the border blend in seconds (0: off; default the "
                    "task's)")
    ap.add_argument("--lengths", default="5,15,30,45")
    ap.add_argument("--split", choices=["val", "test"], default="test",
                    help="the held-out take scored (val: Bandai-Namco take 005, to choose options such as --steps)")
    args = ap.parse_args()
    from mofusion.evaluation import inbetween as ib

    t0 = time.perf_counter()
    train, test, skel, fps = ib.source_clips(args.data, args.root, held_out=args.split)
    facing = args.facing or ib.facing_rule(args.data)
    bench = ib.Benchmark.build(train, test, skel, fps, facing=facing)
    unknown = [m for m in args.methods.split(",") if m not in ib.BASELINES]
    if unknown:
        raise SystemExit(f"unknown methods {unknown}; valid: {sorted(ib.BASELINES)}")
    lengths = tuple(int(v) for v in args.lengths.split(","))
    detail = bool(args.ckpt)
    results = bench.evaluate({m: ib.BASELINES[m] for m in args.methods.split(",")}, lengths, detail=detail)
    rows = []
    strengths = [None] if args.strength is None else [float(v) for v in args.strength.split(",") if v.strip()]
    for spec in args.ckpt:
        label, _, path = spec.rpartition("=")
        for st in strengths:
            name = label if st is None else f"{label or 'model'}@{st:g}"
            if args.samples is not None and args.samples > 1:
                name = f"{name or 'model'}*{args.samples}"
            rows += _score_checkpoint(bench, results, name, path, args, lengths, st)
    table = ib.markdown_table(results, lengths)
    print(f"{args.data}: {len(train)} statistics clips, {len(test)} test clips, {bench.num_windows} test windows, "
          f"{fps:g} fps, facing={facing}")
    print(table)
    if rows:
        for base in [m for m in ("interp", "interp_blend") if m in results]:
            print(ib.improvement_lines(results, rows, [n for n in (15, 30) if n in lengths], baseline=base))
        print("boundary discontinuity (m/s, jump in joint velocity at the gap's borders vs the truth's): " + "; ".join(
            f"{m} " + ", ".join(f"n={n} {results[m]['discontinuity'][n]:.3f}" for n in lengths)
            for m in ["interp", *rows]))
    from mofusion.evaluation.loggers import benchmark_loggers

    try:
        loggers = benchmark_loggers(args.loggers, args.log_dir, f"inbetween-{args.data}")
    except ValueError as e:
        raise SystemExit(str(e)) from None
    ib.write_report(results, args.json, args.out, loggers=loggers, lengths=lengths,
                    hparams={"data": args.data, "facing": facing, "n_test_windows": results["n_test_windows"]})
    if loggers:
        print(f"logged to {args.loggers} in {args.log_dir}")
    print(f"table: {args.out}" + (f", json: {args.json}" if args.json else "") + f" ({time.perf_counter() - t0:.1f} s)")


def _score_checkpoint(bench, results, label, path, args, lengths, strength=None) -> list[str]:
    """Score one fine-tuned checkpoint with each post-processor (mean of the seeds) into ``results``;
    ``strength``: a pretraining checkpoint's zero-shot chain strength (None: its default)."""
    from mofusion.evaluation import inbetween as ib
    from mofusion.errors import MoFusionError
    from mofusion.run.inbetween import load_inbetweener

    t0 = time.perf_counter()
    try:  # a pretraining checkpoint: the zero-shot row
        module = load_inbetweener(path, args.steps or 50, strength=strength, samples=args.samples,
                                  blend_s=args.blend_s)
    except MoFusionError as e:
        raise SystemExit(str(e)) from None
    plans = None
    if module.adapter is None and tuple(module.skeleton.joint_names) != tuple(bench.skeleton.joint_names):
        # the manual baseline: a model on the canonical skeleton, scored through retargeting and back
        from mofusion.data.config import compose_data

        plans = ib.manual_plans(compose_data(args.data, [f"data.root={args.root}"] if args.root else []))
    rows = ib.score_model(bench, module, args.post.split(","), [int(v) for v in args.seeds.split(",")], lengths,
                          args.steps, plans, label)
    results.update(rows)
    names = list(rows)
    print(f"{label or path}: {len(names)} post-processors x {len(args.seeds.split(','))} seeds in "
          f"{time.perf_counter() - t0:.0f} s")
    return names


if __name__ == "__main__":
    main()
