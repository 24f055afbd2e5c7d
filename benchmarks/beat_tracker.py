"""How far the beat column's errors on the synthetic songs could be fixed from the audio alone: librosa's
beats against an accent-corrected variant, both scored against the songs' true beats.

The correction (a study, not used by any model or by beat refinement): from librosa's beats b with median
period P, four candidates are scored by the mean low-band (mel bands under --low-hz) onset strength at their
beats (each within one 30 fps frame): b itself, b shifted by P / 2 (librosa on the off-beats), and every other
beat of b, either phase (librosa at double tempo). The best candidate replaces b only where its strength
exceeds b's by more than a factor 1 + delta: kicks and bass notes mark the beat in the built-in songs, and in
much popular music. For the real songs (scored against librosa's own beats, so any change costs there) the
script lists which ones each delta would change.

Usage: python benchmarks/beat_tracker.py [--deltas 0.3,0.6,1.0] [--music-dir ../shared/data/music]
       [--out outputs/beat_tracker.md]
See benchmarks/README.md (stop 36).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

FPS = 30.0
HOP = 512


def low_band_onsets(song, low_hz: float = 200.0) -> np.ndarray:
    """(n,) onset strength of the mel bands under ``low_hz`` on the 30 fps analysis grid
    (:func:`mofusion.formats.music.low_band_onsets`)."""
    from mofusion.formats.music import _librosa, low_band_onsets as onsets

    sr = int(FPS * HOP)
    y = song.waveform if song.sr == sr else _librosa().resample(song.waveform, orig_sr=song.sr, target_sr=sr,
                                                                res_type="soxr_hq")
    return onsets(y, sr, HOP, low_hz)


def column_beats(song, bpm, phase: str) -> np.ndarray:
    """The beat column's times (s) at 30 fps with the tracker started at ``bpm`` (None: librosa's estimate)
    and ``phase`` (:attr:`mofusion.formats.music.MusicFeatureOptions.beat_phase`)."""
    from mofusion.formats.music import MusicFeatureOptions, beat_times, music_features

    f = music_features(song.waveform, song.sr, MusicFeatureOptions(fps=FPS, beat_phase=phase), song.name, bpm=bpm)
    return beat_times(f, FPS)


def strength_at(env: np.ndarray, times: np.ndarray) -> float:
    """Mean of ``env``'s maximum within one frame of each time (s); 0 for no time inside
    (:func:`mofusion.formats.music.onset_strength_at` on the 30 fps frames)."""
    from mofusion.formats.music import onset_strength_at

    return onset_strength_at(env, np.rint(np.asarray(times) * FPS).astype(int))


def accent_candidates(beats: np.ndarray, seconds: float) -> dict[str, np.ndarray]:
    """librosa's beats and the three alternatives the correction weighs."""
    period = float(np.median(np.diff(beats)))
    shifted = beats + period / 2
    return {"as tracked": beats, "off-beat shift": shifted[shifted <= seconds], "every other (even)": beats[0::2],
            "every other (odd)": beats[1::2]}


def strongest_alternative(beats: np.ndarray, env: np.ndarray, seconds: float) -> tuple[str, np.ndarray, float]:
    """(name, beats, strength over the tracked beats') of the strongest of the three alternatives; the tracked
    beats themselves (ratio 1) where there are fewer than four."""
    beats = np.asarray(beats, dtype=np.float64)
    if len(beats) < 4:
        return "as tracked", beats, 1.0
    cands = accent_candidates(beats, seconds)
    score = {k: strength_at(env, v) for k, v in cands.items()}
    best = max((k for k in cands if k != "as tracked"), key=score.get)
    return best, cands[best], score[best] / max(score["as tracked"], 1e-12)


def accent_corrected(beats: np.ndarray, env: np.ndarray, seconds: float, delta: float) -> tuple[np.ndarray, str, float]:
    """(beats, the candidate taken, the strongest alternative's strength over the tracked beats'): the tracked
    beats unless an alternative is more than ``1 + delta`` times as strong."""
    name, alt, ratio = strongest_alternative(beats, env, seconds)
    if ratio > 1 + delta:
        return alt, name, ratio
    return np.asarray(beats, dtype=np.float64), "as tracked", ratio


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--deltas", default="0.3,0.6,1.0")
    ap.add_argument("--low-hz", type=float, default=200.0)
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--music-dir", default=None, help="real songs (default: ../shared/data/music when present)")
    ap.add_argument("--out", default="outputs/beat_tracker.md")
    args = ap.parse_args(argv)
    from mofusion.evaluation import music_benchmark as mb
    from mofusion.metrics.dance import beat_alignment
    from mofusion.utils.io import atomic_write_text, table_json_paths

    deltas = [float(x) for x in args.deltas.split(",") if x.strip()]
    groups = {f"{split} {style}": mb.synthetic_songs(bpm, off, args.seconds, split, style, known_tempo=False)
              for split, bpm, off in (("validation", mb.VAL_BPM, mb.VAL_OFFSETS),
                                      ("held-out", mb.HELD_OUT_BPM, mb.HELD_OUT_OFFSETS))
              for style in ("clicks", "band")}
    envs = {s.name: low_band_onsets(s, args.low_hz) for songs in groups.values() for s in songs}
    lines = ["BAS (kinematic / music, sigma 0.1 s) of the beats themselves against the true beats; "
             f"low band < {args.low_hz:g} Hz.", "",
             "| songs | librosa (the reference's column) | from the known tempo | from the known tempo, phase "
             "from the low band (shipped) | " + " | ".join(f"corrected, delta {d:g}" for d in deltas) + " |",
             "| --- | --- | --- | --- | " + " | ".join("---" for _ in deltas) + " |"]
    results: dict = {"synthetic": {}, "real": {}}
    for name, songs in groups.items():
        cols = {"librosa": [], "known tempo": [], "known tempo, low-band phase": []} | {d: [] for d in deltas}
        for s in songs:
            true = s.true_beats[s.true_beats <= s.seconds + 1e-9]
            tracked = column_beats(s, None, "tracker")
            for col, bpm, phase in (("known tempo", s.bpm, "tracker"), ("known tempo, low-band phase", s.bpm, "low_band")):
                b = column_beats(s, bpm, phase)
                cols[col].append([beat_alignment(b, true, 0.1, v) for v in ("kinematic", "music")])
            _, alt, ratio = strongest_alternative(tracked, envs[s.name], s.seconds)  # once; each delta thresholds it
            cols["librosa"].append([beat_alignment(tracked, true, 0.1, v) for v in ("kinematic", "music")])
            for d in deltas:
                b = alt if ratio > 1 + d else tracked
                cols[d].append([beat_alignment(b, true, 0.1, v) for v in ("kinematic", "music")])
        means = {str(k): np.mean(v, axis=0).tolist() for k, v in cols.items()}
        results["synthetic"][name] = means
        lines.append(f"| {name} | " + " | ".join(f"{m[0]:.3f} / {m[1]:.3f}" for m in means.values()) + " |")
    root = Path(args.music_dir) if args.music_dir else Path(__file__).resolve().parents[1].parent / "shared" / "data" / "music"
    if root.is_dir():
        lines += ["", "Real songs (8 s from 10 s, silence trimmed): the candidate the correction weighs highest, its "
                  "strength over the tracked beats', and whether each delta changes the song's beats.", "",
                  "| song | tracked beats | shipped column (low-band phase) | best candidate | ratio | "
                  + " | ".join(f"delta {d:g}" for d in deltas) + " |",
                  "| --- | --- | --- | --- | --- | " + " | ".join("---" for _ in deltas) + " |"]
        for s in mb.shared_songs(root, args.seconds, trim_db=40.0):
            tracked = column_beats(s, None, "tracker")
            best, _, ratio = strongest_alternative(tracked, low_band_onsets(s, args.low_hz), s.seconds)
            changed = [ratio > 1 + d for d in deltas]
            shipped = column_beats(s, None, "low_band")
            same = shipped.shape == tracked.shape and bool(np.allclose(shipped, tracked))
            results["real"][s.name] = {"beats": len(tracked), "shipped_same": same, "best": best, "ratio": ratio,
                                       "changed": dict(zip(map(str, deltas), changed))}
            lines.append(f"| {s.name[:40]} | {len(tracked)} | {'the same' if same else 'moved'} | {best} | {ratio:.2f} | "
                         + " | ".join("changed" if c else "kept" for c in changed) + " |")
    table = "\n".join(lines)
    print(table)
    out, js = table_json_paths(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, table + "\n")
    atomic_write_text(js, json.dumps(results, indent=1))
    print(f"table: {out}, json: {js}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
