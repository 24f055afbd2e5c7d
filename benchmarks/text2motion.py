"""The TEMOS text-to-motion protocol: APE and AVE (root, trajectory, local, global) at @1 and @10.

Default: Bandai-Namco's labelled clips on the canonical skeleton at 30 fps, the test split of
conf/splits/bandai.yaml (70 clips), baselines fitted on the training split. ``--data kit`` reads
KIT-ML (MMM motions at 100 Hz, TEMOS's comparison rate) when the user has it. Methods generate at
12.5 fps with the ground truth's length; the output is upsampled linearly to the ground truth's rate.
Baselines: "mean motion", the average training clip resampled to the length (deterministic, so
@10 = @1), and "retrieval", the training clip whose sentence embedding (the text encoder's mean-pooled
token states) is nearest. ``--ckpt [LABEL=]PATH`` adds a model row per text-trained checkpoint (at
``--guidance`` with ``--steps`` respaced steps). See mofusion/evaluation/text2motion.py and
benchmarks/README.md.

Usage: python benchmarks/text2motion.py [--data bandai|kit] [--root DIR] [--annotations DIR] [--k 10]
       [--ckpt [LABEL=]PATH ...] [--guidance 1,2.5,5] [--steps 20] [--loggers csv]
"""

from __future__ import annotations

import argparse
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", choices=["bandai", "kit"], default="bandai")
    ap.add_argument("--root", default=None)
    ap.add_argument("--annotations", default=None)
    ap.add_argument("--k", type=int, default=10)
    ap.add_argument("--test-ids", default=None, help="KIT: a file of test ids (TEMOS's kit-splits/test)")
    ap.add_argument("--temos-literal", action="store_true",
                    help="KIT: copy TEMOS's published code exactly (heading from the joints after hips and "
                    "shoulders; best of k by APE root) to reproduce its tables")
    ap.add_argument("--ckpt", action="append", default=[], help="[LABEL=]PATH of a text-trained checkpoint")
    ap.add_argument("--guidance", default="2.5", help="comma list of guidance scales: a model row each")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--limit", type=int, default=None, help="at most this many test clips (tests)")
    ap.add_argument("--loggers", default="csv", help="comma list of csv, tensorboard, wandb (offline), none")
    ap.add_argument("--log-dir", default="outputs/benchmarks")
    ap.add_argument("--out", default="outputs/text2motion.md")
    args = ap.parse_args(argv)
    from pathlib import Path

    from mofusion.evaluation import text2motion as t2m

    t0 = time.perf_counter()
    if args.data == "bandai":
        train, test, skel = t2m.bandai_text_clips()
        floor_unit = 0.01  # the soft-min floor in Bandai-Namco's native unit (cm)
    else:
        train, test, skel = t2m.kit_text_clips(args.root, args.annotations, args.test_ids)
        floor_unit = 0.001  # millimetres, as TEMOS on KIT
    if not test or not train:
        raise SystemExit(f"{args.data}: {len(train)} training and {len(test)} test clips; both are needed "
                         "(the shared KIT sample has one training motion: point --root at the KIT-ML release)")
    test = test[: args.limit]
    literal = args.temos_literal and args.data == "kit"
    kw = dict(k=args.k, floor_unit=floor_unit, heading="temos" if literal else "hips_shoulders",
              select="APE_root" if literal else None)
    from mofusion.evaluation.loggers import benchmark_loggers, log_rows

    try:
        loggers = benchmark_loggers(args.loggers, args.log_dir, f"text2motion-{args.data}")
    except ValueError as e:
        raise SystemExit(str(e)) from None
    methods = {"mean motion": t2m.MeanMotion(train, skel), "retrieval": t2m.Retrieval(train, t2m.text_embedder())}
    for spec in args.ckpt:
        label, _, path = spec.rpartition("=") if "=" in spec else ("", "", spec)
        if not Path(path).is_file():
            raise SystemExit(f"--ckpt {spec}: no checkpoint file {path}")
        from mofusion.stages.checkpoint import load_stage

        module = load_stage(path, expect=("pretrain", "finetune_text2motion"))
        from mofusion.evaluation.text_benchmark import sentence_mode

        if sentence_mode(module) != "full":
            raise SystemExit(f"--ckpt {spec}: trained with data.sources.bandai.sentences={sentence_mode(module)}, but "
                             "this protocol prompts with the data's own sentences; score it with "
                             "benchmarks/text_recognition.py, which writes its prompts that way")
        for w in [float(x) for x in args.guidance.split(",") if x.strip()]:
            methods[f"{label or Path(path).parent.parent.name} w={w:g}"] = t2m.ModelMethod(module, w, args.steps).temos()
    tables, flat = [], {}
    for name, method in methods.items():
        res = t2m.evaluate(method, test, skel, **kw)
        tables.append(t2m.markdown(res, name))
        flat.update({f"text2motion/{args.data}/{name}/{m}@{kk.lstrip('@')}": v for kk, r in res.items()
                     for m, v in r.items()})
    table = "\n".join([tables[0], *[t.split("\n", 2)[2] for t in tables[1:]]])
    print(f"{args.data}: {len(train)} training clips, {len(test)} test clips")
    print(table)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(table + "\n")
    log_rows(loggers, flat, {"data": args.data, "k": args.k, "guidance": args.guidance, "steps": args.steps})
    print(f"table: {args.out} ({time.perf_counter() - t0:.1f} s)")
    return 0

if __name__ == "__main__":
    raise SystemExit(main())
