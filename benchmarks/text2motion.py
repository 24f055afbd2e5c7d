"""The TEMOS text-to-motion protocol: APE and AVE (root, trajectory, local, global) at @1 and @10.

Default: Bandai-Namco's labelled clips on the canonical skeleton at 30 fps, the test split of
conf/splits/bandai.yaml (70 clips), baselines fitted on the training split. ``--data kit`` reads
KIT-ML (MMM motions at 100 Hz, TEMOS's comparison rate) when the user has it. Methods generate at
12.5 fps with the ground truth's length; the output is upsampled linearly to the ground truth's rate.
Baseline: "mean motion", the average training clip resampled to the length (deterministic, so
@10 = @1). See mofusion/evaluation/text2motion.py and benchmarks/README.md.

Usage: python benchmarks/text2motion.py [--data bandai|kit] [--root DIR] [--annotations DIR] [--k 10]
"""

from __future__ import annotations

import argparse
import time


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", choices=["bandai", "kit"], default="bandai")
    ap.add_argument("--root", default=None)
    ap.add_argument("--annotations", default=None)
    ap.add_argument("--k", type=int, default=10)
    ap.add_argument("--test-ids", default=None, help="KIT: a file of test ids (TEMOS's kit-splits/test)")
    ap.add_argument("--temos-literal", action="store_true",
                    help="KIT: copy TEMOS's published code exactly (heading from the joints after hips and "
                    "shoulders; best of k by APE root) to reproduce its tables")
    ap.add_argument("--out", default="outputs/text2motion.md")
    args = ap.parse_args()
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
    literal = args.temos_literal and args.data == "kit"
    res = t2m.evaluate(t2m.MeanMotion(train, skel), test, skel, k=args.k, floor_unit=floor_unit,
                       heading="temos" if literal else "hips_shoulders", select="APE_root" if literal else None)
    table = t2m.markdown(res, "mean motion")
    print(f"{args.data}: {len(train)} training clips, {len(test)} test clips")
    print(table)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(table + "\n")
    print(f"table: {args.out} ({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
