"""Long sequences in overlapping windows, and how smooth their joins are.

A song or a text longer than one window is generated window by window; each window after the first
starts with ``overlap`` frames in-painted from the previous one (:meth:`CanonicalSampling.sample_long`),
so joins do not jump. :func:`join_discontinuity` measures it: the joint acceleration at the joins
against inside the windows (and against independent windows, the naive baseline).
"""

from __future__ import annotations

import numpy as np

#: the window (s) and overlap (s) that music-driven dances are sampled in when they are longer than the window
#: (``mofusion generate --music``, ``benchmarks/music2dance.py``'s dance rows): chosen on the validation songs by
#: ``benchmarks/dance_window.py``. In one window of the training windows' longest length, a dance's last second
#: falls off its beats (benchmarks/README.md, stop 39)
DANCE_WINDOW_S = 5.0
DANCE_OVERLAP_S = 2.0
#: the classifier-free guidance scale of a dance to music alone (``mofusion generate --music`` without a prompt,
#: :class:`~mofusion.evaluation.music_benchmark.DanceSampler`): chosen on the validation songs by
#: ``benchmarks/dance_guidance.py``. Larger scales align within 0.01 of it there, and their dances lie further
#: from the built-in dances in FID_k: 1.6-1.9x at 1.5, 4-6x at 2.5 (benchmarks/README.md, stop 51)
DANCE_GUIDANCE = 1.0
#: the respaced sampling steps of such a dance: the steps every dance table samples with. On the validation songs 10,
#: 20 and 50 steps are within 0.007 of each other in mean BAS, FID_k 42-76 at each (benchmarks/README.md, stop 51)
DANCE_STEPS = 20


def check_window(window: int, overlap: int) -> None:
    """A ValueError unless ``window`` (frames) is at least 2 and 0 < ``overlap`` < ``window``."""
    if window < 2 or not 0 < overlap < window:
        raise ValueError(f"window {window} and overlap {overlap}: need 0 < overlap < window")


def window_starts(frames: int, window: int, overlap: int) -> list[int]:
    """First frames of the windows covering ``frames``: steps of ``window - overlap``; the last window ends at
    the last frame (so it may overlap its predecessor by more than ``overlap``)."""
    check_window(window, overlap)
    if frames <= window:
        return [0]
    starts = [0]
    while starts[-1] + window < frames:
        starts.append(min(starts[-1] + window - overlap, frames - window))
    return starts


def joins(frames: int, window: int, overlap: int) -> list[int]:
    """The frames where a window's own frames begin (its predecessor's last frame + 1)."""
    s = window_starts(frames, window, overlap)
    return [s[k - 1] + window for k in range(1, len(s))]


def join_discontinuity(positions: np.ndarray, fps: float, at: list[int]) -> tuple[float, float]:
    """(mean joint acceleration at the frames ``at`` +- 1, mean elsewhere), m/s^2, of (N, J, 3) positions
    in metres: a jump at a join shows as a spike in the second difference there."""
    P = np.asarray(positions, dtype=np.float64)
    acc = np.linalg.norm(P[2:] - 2 * P[1:-1] + P[:-2], axis=-1).mean(-1) * fps * fps  # at frames 1..N-2
    near = np.zeros(len(acc), dtype=bool)
    for j in at:
        for f in (j - 1, j):
            if 1 <= f <= len(acc):
                near[f - 1] = True
    if not near.any() or near.all():
        raise ValueError("join_discontinuity needs join frames inside the sequence and frames away from them")
    return float(acc[near].mean()), float(acc[~near].mean())
