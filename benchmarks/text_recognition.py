"""The recognition protocol for text-to-motion on Bandai-Namco (ACTOR / MDM's action-to-motion scoring).

An independent classifier (content and style heads over rotation-invariant joint positions at 30 fps,
trained on conf/splits/bandai_evaluator.yaml's train clips, cached) scores generated motion: accuracy,
FID in its 16-d penultimate features with bootstrap intervals, diversity and multimodality. Rows: real
test clips, mean motion, nearest-text retrieval, and per checkpoint w=0 (the text ignored) and each
guidance scale; the scale marked (chosen) is picked on validation. See mofusion/evaluation/recognition.py,
mofusion/evaluation/text_benchmark.py and benchmarks/README.md.

Usage: python benchmarks/text_recognition.py --split bandai|bandai_compositional --ckpt [LABEL=]PATH ...
       [--k 10] [--steps 20] [--guidance 1,2.5,5] [--loggers csv] [--out outputs/text_recognition_SPLIT.md]
       [--wise-prior PRIOR --alphas 0.25,0.5,0.75]   (each checkpoint also merged with its prior, WiSE-FT)
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--split", default="bandai", help="a split file name: bandai or bandai_compositional")
    ap.add_argument("--ckpt", action="append", default=[], help="[LABEL=]PATH of a text-trained checkpoint")
    ap.add_argument("--k", type=int, default=10, help="samples per test clip")
    ap.add_argument("--steps", type=int, default=20, help="respaced sampling steps")
    ap.add_argument("--guidance", default="1,2.5,5", help="scales tried on validation and reported")
    ap.add_argument("--classifier-steps", type=int, default=None, help="evaluator training steps (tests)")
    ap.add_argument("--limit", type=int, default=None, help="at most this many test and validation clips (tests)")
    ap.add_argument("--compose", action="store_true",
                    help="composed guidance: sample each prompt from its content alone and its style alone")
    ap.add_argument("--contrast", default="0",
                    help="contrast guidance's scales, comma-separated, swept with --guidance on validation (0: plain "
                    "guidance): each prompt also guided away from its style alone")
    ap.add_argument("--style-contrast", default="0",
                    help="style contrast's scales, comma-separated, swept with the others on validation (0: none): "
                    "each prompt also guided away from its content alone")
    ap.add_argument("--contrast-span", default="0-1",
                    help="the steps --contrast applies at, LO-HI fractions of T (LO T < t <= HI T), comma-separated "
                    "and swept with the scales: 0.5-1 the noisier half of the chain, 0-0.5 the cleaner half")
    ap.add_argument("--style-contrast-span", default="0-1", help="the same for --style-contrast")
    ap.add_argument("--wise-prior", default=None,
                    help="a prior checkpoint: each --ckpt is also scored merged with it, (1 - a) prior + a ckpt for "
                    "each a of --alphas (WiSE-FT; mofusion merge), the merges written beside --out")
    ap.add_argument("--alphas", default="0.25,0.5,0.75", help="the fine-tuning's weights in the --wise-prior merges")
    ap.add_argument("--boots", type=int, default=200)
    ap.add_argument("--cache-dir", default=None, help="prepared-corpus cache")
    ap.add_argument("--classifier-cache", default=None)
    ap.add_argument("--loggers", default="csv", help="comma list of csv, tensorboard, wandb (offline), none")
    ap.add_argument("--log-dir", default="outputs/benchmarks")
    ap.add_argument("--out", default=None)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    from dataclasses import replace

    from mofusion.evaluation import recognition as R
    from mofusion.evaluation import text_benchmark as tb
    from mofusion.evaluation.loggers import benchmark_loggers, log_rows
    from mofusion.utils.io import atomic_write_text, table_json_paths

    ckpts = {}
    for spec in args.ckpt:
        label, _, path = spec.rpartition("=") if "=" in spec else ("", "", spec)
        label = label or Path(path).parent.parent.name or "model"
        if not Path(path).is_file():
            raise SystemExit(f"--ckpt {spec}: no checkpoint file {path}")
        ckpts[label] = path
    if args.wise_prior:
        from mofusion.errors import ConfigError
        from mofusion.stages.merge import merge_checkpoints

        try:
            alphas = [float(x) for x in args.alphas.split(",") if x.strip()]
        except ValueError:
            raise SystemExit(f"--alphas {args.alphas}: comma-separated numbers in [0, 1]") from None
        if not alphas or any(not 0 <= a <= 1 for a in alphas):
            raise SystemExit(f"--alphas {args.alphas}: comma-separated numbers in [0, 1]")
        merged_dir = Path(args.out or f"outputs/text_recognition_{args.split}.md").parent / "merged"
        for label, path in list(ckpts.items()):
            if Path(path).resolve() == Path(args.wise_prior).resolve():
                continue  # the prior itself (scored as it is): its merges with itself would all be the prior
            for a in alphas:
                dest = merged_dir / f"{label}_wise{a:g}.ckpt"
                try:
                    print(merge_checkpoints([args.wise_prior, path], dest, [1 - a, a]).summary())
                except ConfigError as e:
                    raise SystemExit(f"--wise-prior: {e}") from None
                ckpts[f"{label} a={a:g}"] = str(dest)
    try:
        guidance = [float(x) for x in args.guidance.split(",") if x.strip()]
        contrast = [float(x) for x in args.contrast.split(",") if x.strip()] or [0.0]
        style_contrast = [float(x) for x in args.style_contrast.split(",") if x.strip()] or [0.0]
        contrast_span = tb.parse_spans(args.contrast_span, "--contrast-span")
        style_contrast_span = tb.parse_spans(args.style_contrast_span, "--style-contrast-span")
        loggers = benchmark_loggers(args.loggers, args.log_dir, f"text_recognition-{args.split}")
    except ValueError as e:
        raise SystemExit(f"{e}") from None
    cls = R.ClassifierConfig() if args.classifier_steps is None else replace(R.ClassifierConfig(), steps=args.classifier_steps)
    opts = tb.BenchmarkOptions(k=args.k, steps=args.steps, guidance=guidance, boots=args.boots, classifier=cls,
                               cache_dir=args.cache_dir, classifier_cache=args.classifier_cache, limit=args.limit,
                               compose=args.compose, contrast=contrast,
                               style_contrast=style_contrast, contrast_span=contrast_span,
                               style_contrast_span=style_contrast_span)
    results = tb.recognition_benchmark(args.split, ckpts, opts)
    table = tb.markdown(results)
    print(table)
    out, js = table_json_paths(args.out or f"outputs/text_recognition_{args.split}.md")
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, table + "\n")
    js = Path(args.json) if args.json else js
    atomic_write_text(js, json.dumps(results, indent=1))
    log_rows(loggers, tb.flat_metrics(results), {"split": args.split, "k": args.k, "steps": args.steps,
                                                 "checkpoints": json.dumps(ckpts)})
    print(f"table: {out}, json: {js}" + (f", logged to {args.loggers} in {args.log_dir}" if loggers else "")
          + f" ({results['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
