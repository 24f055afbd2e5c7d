"""Best of K on the beats, on validation songs: BAS against the songs' true beats and FID_k when each dance
is the one of its first K samples whose pauses lie best on its song's tracked beats
(mofusion.tasks.beats.select_on_beats; nothing is moved), for each K, from one sampling of the largest K.

The validation songs are the mixing validation's synthetic ones (music_benchmark.VAL_BPM x VAL_OFFSETS, in
each --synthetic-music style), never the held-out test songs or the shared real ones. The choice reads the
tracked beats (librosa's column, as a user's song has); the scores use the true beats. A larger K can only
help on average and costs K times the sampling, so the rule is a cost rule: the smallest K whose mean of the
four BAS numbers is within --tolerance of the largest K's. See benchmarks/README.md (stop 41).

Usage: python benchmarks/best_of.py --ckpt PATH [--best-of 1,2,4,8,16] [--k 4] [--seconds 8] [--steps 20]
       [--synthetic-music clicks,band] [--tolerance 0.01] [--out outputs/best_of.md]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", required=True, help="a music-trained checkpoint")
    ap.add_argument("--best-of", default="1,2,4,8,16", help="candidates per dance, comma-separated")
    ap.add_argument("--k", type=int, default=4, help="dances per song")
    ap.add_argument("--seconds", type=float, default=8.0, help="dance length, as the benchmark's")
    ap.add_argument("--steps", type=int, default=20, help="respaced sampling steps")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reference", type=int, default=48, help="size of FID's synthetic reference set")
    ap.add_argument("--synthetic-music", default="clicks,band")
    ap.add_argument("--tolerance", type=float, default=0.01, help="the cost rule's margin (mean BAS)")
    ap.add_argument("--out", default="outputs/best_of.md")
    args = ap.parse_args(argv)
    if not Path(args.ckpt).is_file():
        raise SystemExit(f"--ckpt {args.ckpt}: no checkpoint file")
    try:
        ks = sorted({int(v) for v in args.best_of.split(",") if v.strip()})
    except ValueError:
        raise SystemExit(f"--best-of {args.best_of!r}: give whole numbers, e.g. 1,2,4,8") from None
    if not ks or ks[0] < 1:
        raise SystemExit(f"--best-of {args.best_of!r}: each at least 1")
    import numpy as np
    import torch

    from mofusion.evaluation import music_benchmark as mb
    from mofusion.tasks.beats import positions_objective
    from mofusion.utils.io import atomic_write_text, table_json_paths

    styles = [m.strip() for m in args.synthetic_music.split(",") if m.strip()]
    songs = {m: mb.synthetic_songs(mb.VAL_BPM, mb.VAL_OFFSETS, args.seconds, "validation", m) for m in styles}
    sampler = mb.DanceSampler(args.ckpt, steps=args.steps)  # the benchmark's dance window, one sample a call
    sampler.use_window(mb.window_frames(mb.DANCE_WINDOW_S, mb.DANCE_OVERLAP_S, sampler.fps))
    reference = mb.reference_dances(args.reference, args.seconds, sampler.fps)
    top = ks[-1]
    rows: dict[str, dict] = {f"best of {K}": {} for K in ks}
    wall = {}
    for m in styles:
        t0 = time.perf_counter()
        dances = sampler.generate(songs[m], args.k * top, args.seed)  # candidate c of dance j: sample j top + c
        wall[m] = (time.perf_counter() - t0) / (len(songs[m]) * args.k * top)
        objective = []  # per song: (k, top)
        for s, group in zip(songs[m], dances):
            P = torch.from_numpy(np.stack(group))
            objective.append(positions_objective(P, mb.FPS, [s.tracked_beats()] * len(group)).reshape(args.k, top))
        true = [np.asarray(s.true_beats) for s in songs[m]]
        for K in ks:
            picked = [[group[j * top + int(o[j, :K].argmin())] for j in range(args.k)]
                      for group, o in zip(dances, objective)]
            sc = mb.score_dances(picked, true)
            summary = mb.summarize_dances(sc, reference, boots=200, seed=args.seed)
            rows[f"best of {K}"][m] = {"bas_kinematic": float(sc.bas_kinematic.mean()),
                                       "bas_music": float(sc.bas_music.mean()), "fid_k": summary["fid_k"]}
        print(f"{m}: {len(songs[m])} songs x {args.k} dances x {top} candidates, {wall[m]:.2f} s a candidate",
              flush=True)
    for r in rows.values():
        r["mean"] = float(np.mean([r[m][v] for m in styles for v in ("bas_kinematic", "bas_music")]))
    best = rows[f"best of {top}"]["mean"]
    chosen = next(n for n in rows if rows[n]["mean"] >= best - args.tolerance)
    lines = [f"Validation songs: {', '.join(s.name for m in styles for s in songs[m])}; {args.k} dances each, seed "
             f"{args.seed}, {args.seconds:g} s, {args.steps} respaced steps, in the benchmark's "
             f"{mb.DANCE_WINDOW_S:g} s windows; each dance the best of its first K of {top} samples on the tracked "
             "beats; BAS against the true beats, kinematic / music; FID_k against the built-in reference.", "",
             "| K | " + " | ".join(styles) + " | mean | FID_k (" + ", ".join(styles) + ") |",
             "| --- | " + " | ".join("---" for _ in styles) + " | --- | --- |"]
    for name, r in rows.items():
        cells = [f"{r[m]['bas_kinematic']:.3f} / {r[m]['bas_music']:.3f}" for m in styles]
        fid = ", ".join(f"{r[m]['fid_k']:.0f}" for m in styles)
        lines.append(f"| {name + ' (chosen)' if name == chosen else name} | " + " | ".join(cells)
                     + f" | {r['mean']:.3f} | {fid} |")
    lines += ["", f"Chosen: {chosen} (the smallest K within {args.tolerance:g} of best of {top}'s mean). Sampling: "
              + ", ".join(f"{m} {wall[m]:.2f} s" for m in styles) + " a candidate on this machine."]
    text = "\n".join(lines) + "\n"
    print(text)
    out, js = table_json_paths(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, text)
    atomic_write_text(js, json.dumps(
        {"ckpt": args.ckpt, "songs": {m: [s.name for s in songs[m]] for m in styles}, "rows": rows,
         "chosen": chosen, "seconds_per_candidate": wall}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
