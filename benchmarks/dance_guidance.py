"""The dance's classifier-free guidance scale, chosen on validation songs: BAS (both variants) and FID_k of each
scale's dances, as sampled, in the benchmark's windows.

The validation songs are the mixing validation's synthetic ones (music_benchmark.VAL_BPM x VAL_OFFSETS, in each
--synthetic-music style), scored against their true beats, and with --val-music a folder of real songs (none a
test song, none a song the checkpoint trained on), cropped and scored as the benchmark's real test songs are. FID_k
is against the built-in reference dances, as the benchmark's. Guidance pushes a dance away from what the model
would sample unguided, and its FID_k rises with the scale (benchmarks/README.md, stop 51), so the rule prefers the
smaller scale: the smallest scale whose mean of the BAS numbers (every group, both variants) is within --tolerance
of the best scale's. `mofusion generate --music` takes its default from the scale this chose
(mofusion.tasks.long.DANCE_GUIDANCE).

Usage: python benchmarks/dance_guidance.py --ckpt PATH [--guidance 1,2.5,4] [--val-music DIR] [--k 4]
       [--seconds 8] [--steps 20] [--synthetic-music clicks,band] [--tolerance 0.01] [--out outputs/dance_guidance.md]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path


def choose_scale(means: dict[float, float], tolerance: float) -> float:
    """The smallest scale whose mean BAS is within ``tolerance`` (>= 0) of the largest mean; a ValueError when
    no mean is a number."""
    scored = {w: m for w, m in means.items() if math.isfinite(m)}
    if not scored:
        raise ValueError(f"no scale has a mean BAS: {means}")
    best = max(scored.values())
    return min(w for w, m in scored.items() if m >= best - tolerance)


def main(argv=None) -> int:
    from mofusion.tasks.long import DANCE_STEPS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", required=True, help="a music-trained checkpoint")
    ap.add_argument("--guidance", default="1,2.5,4", help="the scales to compare, comma-separated")
    ap.add_argument("--val-music", default=None,
                    help="a folder of real validation songs (none of them a test song or a training song)")
    ap.add_argument("--real-root", default=None,
                    help="the real test songs, which --val-music must not share (default: ../shared/data/music, "
                         "checked when it is there)")
    ap.add_argument("--k", type=int, default=4, help="dances per song")
    ap.add_argument("--seconds", type=float, default=8.0, help="dance length, as the benchmark's")
    ap.add_argument("--steps", type=int, default=DANCE_STEPS, help="respaced sampling steps (default: generate's)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reference", type=int, default=48, help="size of FID's synthetic reference set")
    ap.add_argument("--synthetic-music", default="clicks,band")
    ap.add_argument("--tolerance", type=float, default=0.01, help="the rule's margin (mean BAS)")
    ap.add_argument("--out", default="outputs/dance_guidance.md")
    args = ap.parse_args(argv)
    if not Path(args.ckpt).is_file():
        raise SystemExit(f"--ckpt {args.ckpt}: no checkpoint file")
    try:
        scales = sorted({float(v) for v in args.guidance.split(",") if v.strip()})
    except ValueError:
        raise SystemExit(f"--guidance {args.guidance!r}: give numbers, e.g. 1,2.5,4") from None
    if not scales or not all(math.isfinite(w) and w > 0 for w in scales):
        raise SystemExit(f"--guidance {args.guidance!r}: each scale a finite number above 0 (0 is no music)")
    if args.val_music and not Path(args.val_music).is_dir():
        raise SystemExit(f"--val-music {args.val_music}: no such folder")
    if args.real_root and not Path(args.real_root).is_dir():
        raise SystemExit(f"--real-root {args.real_root}: no such folder")
    for flag, v, lo in (("--k", args.k, 1), ("--steps", args.steps, 1), ("--reference", args.reference, 2)):
        if v < lo:
            raise SystemExit(f"{flag} {v}: at least {lo}")
    if not (math.isfinite(args.seconds) and args.seconds > 0):
        raise SystemExit(f"--seconds {args.seconds:g}: give a length above 0")
    if not (math.isfinite(args.tolerance) and args.tolerance >= 0):
        raise SystemExit(f"--tolerance {args.tolerance:g}: give a margin of at least 0")
    import numpy as np

    from mofusion.data.procedural import MUSIC_STYLES
    from mofusion.data.source import default_data_root
    from mofusion.errors import ConfigError
    from mofusion.evaluation import music_benchmark as mb
    from mofusion.formats.audio import AudioError, audio_files
    from mofusion.stages.checkpoint import read_checkpoint
    from mofusion.utils.io import atomic_write_text, table_json_paths

    styles = [m.strip() for m in args.synthetic_music.split(",") if m.strip()]
    if set(styles) - set(MUSIC_STYLES):
        raise SystemExit(f"--synthetic-music {args.synthetic_music!r}: valid styles are {list(MUSIC_STYLES)}")
    songs = {f"validation {m}": mb.synthetic_songs(mb.VAL_BPM, mb.VAL_OFFSETS, args.seconds, "validation", m)
             for m in styles}
    try:
        meta = read_checkpoint(args.ckpt).meta
        sampler = mb.DanceSampler(args.ckpt, steps=args.steps)  # refuses a checkpoint without music
        sampler.use_window(mb.window_frames(mb.DANCE_WINDOW_S, mb.DANCE_OVERLAP_S, sampler.fps))
        mb.check_held_out_tempos(mb.training_tempos(meta), mb.VAL_BPM, f"--ckpt {args.ckpt}: validation")
        if args.val_music:
            real_root = args.real_root
            if real_root is None:  # the shared test songs, where they are
                default = default_data_root() / "music"
                real_root = str(default) if default.is_dir() else None
            mb.check_disjoint_songs(args.val_music, real_root)
            mb.check_untrained_songs(meta, {"validation": args.val_music}, f"--ckpt {args.ckpt}")
            if not audio_files(args.val_music):
                raise ValueError(f"--val-music {args.val_music}: no audio files")
            songs["validation real"] = mb.shared_songs(args.val_music, args.seconds, mb.MusicBenchmarkOptions.real_start,
                                                       mb.MusicBenchmarkOptions.real_trim_db, group="validation")
    except (ValueError, ConfigError, AudioError) as e:
        raise SystemExit(str(e)) from None
    groups = list(songs)
    reference = mb.reference_dances(args.reference, args.seconds, float(meta["fps"]))
    rows: dict[float, dict] = {}
    wall: dict[float, float] = {}
    for w in scales:
        sampler.guidance = w
        t0, row = time.perf_counter(), {}
        for g in groups:
            dances = sampler.generate(songs[g], args.k, args.seed)
            sc = mb.score_dances(dances, [s.beats() for s in songs[g]])
            summary = mb.summarize_dances(sc, reference, boots=200, seed=args.seed)
            row[g] = {"bas_kinematic": summary["bas_kinematic"], "bas_music": summary["bas_music"],
                      "fid_k": summary.get("fid_k")}  # None (JSON null) for fewer than two dances
        row["mean"] = float(np.mean([row[g][v] for g in groups for v in ("bas_kinematic", "bas_music")]))
        rows[w], wall[w] = row, time.perf_counter() - t0
        print(f"w={w:g}: mean BAS {row['mean']:.3f} ({wall[w]:.0f} s)", flush=True)
    chosen = choose_scale({w: r["mean"] for w, r in rows.items()}, args.tolerance)
    lines = [f"Validation songs: {', '.join(s.name for g in groups for s in songs[g])}; {args.k} dances each, seed "
             f"{args.seed}, {args.seconds:g} s, {args.steps} respaced steps, in the benchmark's "
             f"{mb.DANCE_WINDOW_S:g} s windows, as sampled. BAS kinematic / music (the synthetic songs on their true "
             "beats, real ones on their tracked beats); FID_k against the built-in reference.", "",
             "| w | " + " | ".join(groups) + " | mean BAS | FID_k (" + ", ".join(groups) + ") |",
             "| --- | " + " | ".join("---" for _ in groups) + " | --- | --- |"]
    for w, r in rows.items():
        cells = [f"{r[g]['bas_kinematic']:.3f} / {r[g]['bas_music']:.3f}" for g in groups]
        fid = ", ".join("-" if r[g]["fid_k"] is None else f"{r[g]['fid_k']:.0f}" for g in groups)
        lines.append(f"| {f'{w:g} (chosen)' if w == chosen else f'{w:g}'} | " + " | ".join(cells)
                     + f" | {r['mean']:.3f} | {fid} |")
    lines += ["", f"Chosen: w = {chosen:g} (the smallest scale within {args.tolerance:g} of the best mean BAS). "
              "Wall time a scale on this machine: " + ", ".join(f"w={w:g} {t:.0f} s" for w, t in wall.items()) + "."]
    text = "\n".join(lines) + "\n"
    print(text)
    out, js = table_json_paths(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, text)
    atomic_write_text(js, json.dumps(
        {"ckpt": args.ckpt, "songs": {g: [s.name for s in songs[g]] for g in groups},
         "rows": {f"{w:g}": r for w, r in rows.items()}, "chosen": chosen, "tolerance": args.tolerance,
         "seconds_per_scale": {f"{w:g}": t for w, t in wall.items()}}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
