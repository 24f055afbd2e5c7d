"""Beat refinement's settings, chosen on validation songs: each setting's BAS against the songs' tracked
beats (what the refinement aims at), FID_k / FID_g against the built-in reference, and how far it retimes.

The validation songs are the mixing validation's synthetic ones (music_benchmark.VAL_BPM x VAL_OFFSETS, in
each --synthetic-music style), never the held-out test songs or the shared real ones. The chosen setting is
the one with the highest mean of the two BAS variants whose FID_k is no worse than the unrefined dances'.
See mofusion/tasks/beats.py and benchmarks/README.md (stop 35).

Usage: python benchmarks/beat_refine.py --ckpt PATH [--rate-weights 0.0003,0.001,0.003]
       [--smooth-weights 0.001,0.003,0.01] [--margins 0.02,0.05,0.1] [--iters 1000] [--k 4]
       [--synthetic-music clicks,band] [--out outputs/beat_refine.md]
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import asdict, replace
from pathlib import Path


def _floats(s: str) -> list[float]:
    return [float(x) for x in s.split(",") if x.strip()]


def _name(cfg) -> str:
    return f"rate {cfg.rate_weight:g}, smooth {cfg.smooth_weight:g}, margin {cfg.margin:g}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", required=True, help="a music-trained checkpoint")
    ap.add_argument("--rate-weights", default="0.0003,0.001,0.003")
    ap.add_argument("--smooth-weights", default="0.001,0.003,0.01")
    ap.add_argument("--margins", default="0.02,0.05,0.1")
    ap.add_argument("--iters", type=int, default=None, help="Adam steps (default: BeatRefineConfig's)")
    ap.add_argument("--k", type=int, default=4, help="samples per song")
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--steps", type=int, default=20, help="respaced sampling steps")
    ap.add_argument("--reference", type=int, default=48, help="size of FID's synthetic reference set")
    ap.add_argument("--synthetic-music", default="clicks,band")
    ap.add_argument("--out", default="outputs/beat_refine.md")
    args = ap.parse_args(argv)
    if not Path(args.ckpt).is_file():
        raise SystemExit(f"--ckpt {args.ckpt}: no checkpoint file")
    import numpy as np

    from mofusion.evaluation import music_benchmark as mb
    from mofusion.tasks.beats import BeatRefineConfig
    from mofusion.utils.io import atomic_write_text, table_json_paths

    t0 = time.perf_counter()
    base = BeatRefineConfig() if args.iters is None else BeatRefineConfig(iters=args.iters)
    grid = [replace(base, rate_weight=a, smooth_weight=b, margin=m) for a in _floats(args.rate_weights)
            for b in _floats(args.smooth_weights) for m in _floats(args.margins)]
    sampler = mb.DanceSampler(args.ckpt, steps=args.steps)
    songs = [s for m in args.synthetic_music.split(",") if m.strip()
             for s in mb.synthetic_songs(mb.VAL_BPM, mb.VAL_OFFSETS, args.seconds, "validation", m.strip())]
    tracked = [s.tracked_beats() for s in songs]
    reference = mb.reference_dances(args.reference, args.seconds, sampler.fps)

    # one sampling, every setting refining the same dances
    variants, moved = sampler.generate_variants(songs, args.k, 0, (None, *grid))
    rows = {}
    for cfg, dances, disp in zip((None, *grid), variants, moved):
        r = mb.summarize_dances(mb.score_dances(dances, tracked), reference, boots=200)
        r = {k: v for k, v in r.items() if isinstance(v, float)}
        if cfg is not None:
            r["displacement_cm"] = 100 * float(np.mean(disp))
        rows["as sampled" if cfg is None else _name(cfg)] = r
    print(f"{len(grid)} settings ({time.perf_counter() - t0:.0f} s)", flush=True)
    fid0 = rows["as sampled"]["fid_k"]
    ok = {name: r for name, r in list(rows.items())[1:] if r["fid_k"] <= fid0}
    pool = ok or dict(list(rows.items())[1:])
    chosen = max(pool, key=lambda n: pool[n]["bas_kinematic"] + pool[n]["bas_music"])
    lines = [f"Validation songs: {len(songs)} ({', '.join(s.name for s in songs)}), {args.k} samples each, "
             f"{args.seconds:g} s; BAS against their tracked beats; {base.iters} Adam steps.", "",
             "| setting | BAS (kinematic) | BAS (music) | FID_k | FID_g | moved (cm) |",
             "| --- | --- | --- | --- | --- | --- |"]
    for name, r in rows.items():
        mark = " (chosen)" if name == chosen else ""
        lines.append(f"| {name}{mark} | {r['bas_kinematic']:.3f} | {r['bas_music']:.3f} | {r['fid_k']:.1f} | "
                     f"{r['fid_g']:.0f} | {r.get('displacement_cm', 0.0):.1f} |")
    if not ok:
        lines += ["", "No setting kept FID_k at or below the unrefined dances': the highest BAS is chosen."]
    table = "\n".join(lines)
    print(table)
    out, js = table_json_paths(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, table + "\n")
    cfgs = {_name(c): asdict(c) for c in grid}
    atomic_write_text(js, json.dumps(
        {"ckpt": args.ckpt, "songs": [s.name for s in songs], "rows": rows, "settings": cfgs, "chosen": chosen,
         "chosen_config": cfgs[chosen], "wall_s": time.perf_counter() - t0}, indent=1))
    print(f"chosen: {chosen}; table: {out} ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
