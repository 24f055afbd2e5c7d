"""Is the random-phase control (``music_benchmark.phase_chance``) a null? Dances that ignore the music, simulated.

Each simulated dance's kinematic beats are a jittered regular train (period uniform in 0.4-1.0 s, a random phase,
30 ms of jitter), independent of the song. Matched minus random phase should then be 0 on average. A train kept
out of the window's first and last ``edge`` seconds is not uniform over the window, while its shifted copies are:
the random phase then differs from matched by how the song's beats cover its edges. Real kinematic beats are local
minima of a speed smoothed over 5 frames at 30 fps (0.17 s, ``metrics.dance.kinematic_beats``), so they rarely
fall that close to a window's ends.

Usage: python benchmarks/phase_null.py [--songs DIR] [--edges 0,0.033,0.17] [--trains 200] [--seed 0]
       --songs: a folder of audio, cropped and trimmed as the benchmark's real songs (default: the shared songs);
       without one (none found), the held-out synthetic click songs.
Prints, per edge, each song's mean matched minus random phase (kinematic variant) and their mean.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np


def simulated_bias(song, edge: float, trains: int, rng: np.random.Generator) -> float:
    """Mean over ``trains`` simulated music-blind dances of matched minus random-phase kinematic BAS on ``song``."""
    from mofusion.evaluation import music_benchmark as mb

    beats = song.beats()
    frames = int(np.floor(song.seconds * mb.FPS + 1e-9)) + 1
    x = np.zeros((frames, 1, 3))  # only its length is read: the beats are given
    span = (frames - 1) / mb.FPS
    out = []
    for _ in range(trains):
        period = rng.uniform(0.4, 1.0)
        t = np.arange(rng.uniform(0.0, period), span, period)
        t = np.sort(t + rng.normal(0.0, 0.03, len(t)))
        t = t[(t >= edge) & (t <= span - edge)]
        out.append(mb.bas_on(x, beats, song.seconds, 0.1, t)["kinematic"]
                   - mb.phase_chance(x, beats, song.seconds, 0.1, t)["kinematic"])
    return float(np.mean(out))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--songs", default=None, help="folder of audio (default: the shared songs, else synthetic)")
    ap.add_argument("--edges", default="0,0.033,0.17", help="seconds kept free of beats at each end")
    ap.add_argument("--trains", type=int, default=200, help="simulated dances per song and edge")
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    from mofusion.evaluation import music_benchmark as mb

    try:
        edges = [float(e) for e in args.edges.split(",") if e.strip()]
    except ValueError:
        raise SystemExit(f"--edges {args.edges!r}: give seconds, e.g. 0,0.17") from None
    if not edges or any(e < 0 for e in edges) or args.trains < 1:
        raise SystemExit("--edges: at least one non-negative edge; --trains: at least 1")
    root = args.songs
    if root is None:
        default = Path(os.environ.get("MOFUSION_SHARED_DATA", Path(__file__).resolve().parents[1] / ".." / "shared"
                                      / "data")) / "music"
        root = str(default) if default.is_dir() else None
    if root is not None:
        if not Path(root).is_dir():
            raise SystemExit(f"--songs {root}: no such folder")
        songs = mb.shared_songs(root, args.seconds, mb.MusicBenchmarkOptions.real_start, 60.0)
    else:
        songs = mb.synthetic_songs(mb.HELD_OUT_BPM, mb.HELD_OUT_OFFSETS, args.seconds, "synthetic", "clicks")
    print(f"{len(songs)} songs ({root or 'held-out synthetic clicks'}), {args.trains} simulated dances each; "
          "kinematic BAS, matched minus random phase:\n")
    print("| edge (s) | " + " | ".join(s.name for s in songs) + " | mean |")
    print("| --- |" + " --- |" * (len(songs) + 1))
    for edge in edges:
        rng = np.random.default_rng(args.seed)
        per = [simulated_bias(s, edge, args.trains, rng) for s in songs]
        print(f"| {edge:g} | " + " | ".join(f"{v:+.3f}" for v in per) + f" | {np.mean(per):+.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
