"""The dance benchmark's sampling window, chosen on validation songs: BAS against the songs' true beats for
dances sampled in one window, or in overlapping windows each in-painted from the last
(CanonicalSampling.sample_long), with each second's kinematic BAS so that a weak stretch shows where it lies.

The validation songs are the mixing validation's synthetic ones (music_benchmark.VAL_BPM x VAL_OFFSETS, in
each --synthetic-music style), never the held-out test songs or the shared real ones. The chosen window is the
one with the highest mean of the two BAS variants over styles and seeds. See benchmarks/README.md (stop 39).

Usage: python benchmarks/dance_window.py --ckpt PATH [--windows 0,5,6,7] [--overlap 2] [--seeds 0,1]
       [--seconds 8] [--k 4] [--synthetic-music clicks,band] [--out outputs/dance_window.md]
(a window of 0 s: one window for the whole dance)
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


def _floats(s: str) -> list[float]:
    return [float(x) for x in s.split(",") if x.strip()]


def per_second(samples, beats, sigma: float = 0.1) -> dict[int, float]:
    """Each kinematic beat's score to the nearest music beat (metrics.dance.beat_scores, the kinematic BAS of
    one beat), averaged by the second of the dance it falls in: {second: mean}. ``samples``: per song, its
    dances (M, J, 3) at 30 fps; ``beats``: per song, its music beats (s)."""
    import numpy as np

    from mofusion.evaluation.music_benchmark import FPS, beats_within
    from mofusion.metrics.dance import beat_scores, kinematic_beats

    acc: dict[int, list[float]] = {}
    for group, b in zip(samples, beats):
        for x in group:
            kb = kinematic_beats(x, FPS)
            for t, v in zip(kb, beat_scores(kb, beats_within(b, x), sigma)):
                acc.setdefault(int(t), []).append(float(v))
    return {s: float(np.mean(v)) for s, v in sorted(acc.items())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", required=True, help="a music-trained checkpoint")
    ap.add_argument("--windows", default="0,5,6,7", help="window lengths (s); 0: one window")
    ap.add_argument("--overlap", type=float, default=2.0, help="the in-painted overlap (s)")
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--k", type=int, default=4, help="samples per song and seed")
    ap.add_argument("--seconds", type=float, default=8.0, help="dance length, as the benchmark's")
    ap.add_argument("--steps", type=int, default=20, help="respaced sampling steps")
    ap.add_argument("--synthetic-music", default="clicks,band")
    ap.add_argument("--out", default="outputs/dance_window.md")
    args = ap.parse_args(argv)
    if not Path(args.ckpt).is_file():
        raise SystemExit(f"--ckpt {args.ckpt}: no checkpoint file")
    import numpy as np

    from mofusion.evaluation import music_benchmark as mb
    from mofusion.utils.io import atomic_write_text, table_json_paths

    styles = [m.strip() for m in args.synthetic_music.split(",") if m.strip()]
    songs = {m: mb.synthetic_songs(mb.VAL_BPM, mb.VAL_OFFSETS, args.seconds, "validation", m) for m in styles}
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    rows: dict[str, dict] = {}
    base = mb.DanceSampler(args.ckpt, steps=args.steps)
    for w in _floats(args.windows):
        t0 = time.perf_counter()
        try:
            base.use_window(mb.window_frames(w, args.overlap, base.fps))
        except ValueError as e:
            raise SystemExit(f"--windows {w:g} --overlap {args.overlap:g}: {e}") from None
        name = f"{w:g} s windows, {args.overlap:g} s overlap" if w > 0 else "one window"
        row: dict = {}
        for m in styles:
            true = [np.asarray(s.true_beats) for s in songs[m]]
            kin, mus, secs = [], [], []
            for seed in seeds:
                d = base.generate(songs[m], args.k, seed)
                sc = mb.score_dances(d, true)
                kin.append(float(sc.bas_kinematic.mean()))
                mus.append(float(sc.bas_music.mean()))
                secs.append(per_second(d, true))
            row[m] = {"bas_kinematic": float(np.mean(kin)), "bas_music": float(np.mean(mus)),
                      "per_seed_kinematic": kin,
                      "per_second_kinematic": {s: float(np.mean([p[s] for p in secs if s in p]))
                                               for s in sorted({s for p in secs for s in p})}}
        row["mean"] = float(np.mean([row[m][v] for m in styles for v in ("bas_kinematic", "bas_music")]))
        row["seconds_wall"] = time.perf_counter() - t0
        rows[name] = row
        print(f"{name}: mean BAS {row['mean']:.3f} ({row['seconds_wall']:.0f} s)", flush=True)
    chosen = max(rows, key=lambda n: rows[n]["mean"])
    lines = [f"Validation songs: {', '.join(s.name for m in styles for s in songs[m])}; {args.k} samples each, "
             f"seeds {', '.join(map(str, seeds))}, {args.seconds:g} s, {args.steps} respaced steps; BAS against their "
             "true beats, kinematic / music.", "",
             "| sampling | " + " | ".join(styles) + " | mean | kinematic BAS by second (" + ", ".join(styles) + ") |",
             "| --- | " + " | ".join("---" for _ in styles) + " | --- | --- |"]
    for name, r in rows.items():
        cells = [f"{r[m]['bas_kinematic']:.3f} / {r[m]['bas_music']:.3f}" for m in styles]
        by_s = "; ".join(" ".join(f"{v:.2f}" for v in r[m]["per_second_kinematic"].values()) for m in styles)
        lines.append(f"| {'**' + name + '**' if name == chosen else name} | " + " | ".join(cells)
                     + f" | {r['mean']:.3f} | {by_s} |")
    lines += ["", f"Chosen: {chosen}."]
    text = "\n".join(lines) + "\n"
    print(text)
    out, js = table_json_paths(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, text)
    atomic_write_text(js, json.dumps({"ckpt": args.ckpt, "rows": rows, "chosen": chosen}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
