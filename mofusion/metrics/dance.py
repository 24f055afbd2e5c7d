"""Dance metrics: the Beat Alignment Score (BAS), in the two variants the literature uses, and EDGE's
Physical Foot Contact score (PFC).

Kinematic beats are the local minima of the mean joint speed, smoothed by a Gaussian (Li et al. 2021,
AIST++ / FACT; Siyao et al. 2022, Bailando's ``calc_db``: ``gaussian_filter(speed, 5)`` on 30 fps
motion, ``argrelextrema(..., np.less)``). Each beat of one set scores ``exp(-d^2 / 2 sigma^2)`` with ``d``
the distance to the nearest beat of the other set, and the scores are averaged:

* ``variant="kinematic"`` (Li et al. 2021, eq. in sec. 5.1): over the **kinematic** beats: jittery
  motion, with many spurious minima, is penalised;
* ``variant="music"`` (Bailando's and EDGE's released code, ``BA``): over the **music** beats: every
  music beat near some kinematic beat scores, however many extra kinematic beats there are.

``sigma`` is stated in seconds: 0.1 s, the reference code's ``sigma^2 = 9`` frames^2 at 30 fps (3
frames; at 12.5 fps that is 1.25 frames, which is why motion is scored at 30 fps). Motion at another
rate is compared in seconds, so the score does not depend on it beyond the smoothing's sampling.
"""

from __future__ import annotations

import numpy as np
import torch
from torchmetrics import Metric

VARIANTS = ("kinematic", "music")


def kinematic_beats(positions: np.ndarray, fps: float, smooth_s: float = 5 / 30.0) -> np.ndarray:
    """Times (s) of the local minima of the mean joint speed of ``positions`` (N, J, 3), smoothed by a
    Gaussian of ``smooth_s`` seconds (Bailando: 5 frames at 30 fps); frame i is at time i / fps."""
    from scipy.ndimage import gaussian_filter1d
    from scipy.signal import argrelextrema

    P = np.asarray(positions, dtype=np.float64)
    if P.shape[0] < 3:
        return np.zeros(0)
    # central differences put the speed at the frames themselves (the reference's forward differences sit
    # half a frame late, and give two equal neighbours, no strict minimum, where a stop falls on a frame)
    speed = np.linalg.norm(np.gradient(P, axis=0), axis=-1).mean(-1)
    if smooth_s > 0:
        speed = gaussian_filter1d(speed, smooth_s * fps)
    return argrelextrema(speed, np.less)[0] / fps


def beat_alignment(motion_beats: np.ndarray, music_beats: np.ndarray, sigma: float = 0.1,
                   variant: str = "kinematic") -> float:
    """The score of one sequence (beats in seconds); 0 when the averaged-over set is empty."""
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    a, b = (np.asarray(motion_beats, float), np.asarray(music_beats, float))
    over, to = (a, b) if variant == "kinematic" else (b, a)
    if len(over) == 0 or len(to) == 0:
        return 0.0
    d = np.abs(over[:, None] - to[None]).min(1)
    return float(np.exp(-(d ** 2) / (2 * sigma ** 2)).mean())


class BeatAlignmentScore(Metric):
    """Mean BAS over sequences. ``update(positions, music_beats, fps)``: a list of (N, J, 3) joint tracks
    (any unit) with their music beat times (s); sums are sum-reduced, so DDP sync is exact."""

    higher_is_better = True
    full_state_update = False

    def __init__(self, variant: str = "kinematic", sigma: float = 0.1, smooth_s: float = 5 / 30.0, **kw):
        super().__init__(**kw)
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
        self.variant, self.sigma, self.smooth_s = variant, float(sigma), float(smooth_s)
        self.add_state("total", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, positions, music_beats, fps: float) -> None:
        for P, mb in zip(positions, music_beats):
            P = P.detach().cpu().numpy() if isinstance(P, torch.Tensor) else np.asarray(P)
            kb = kinematic_beats(P, fps, self.smooth_s)
            self.total += beat_alignment(kb, np.asarray(mb, float), self.sigma, self.variant)
            self.count += 1

    def compute(self) -> torch.Tensor:
        return (self.total / self.count.clamp_min(1)).float()


def physical_foot_contact(positions: np.ndarray, fps: float, feet: tuple[int, int, int, int],
                          up: int = 1) -> float:
    """EDGE's Physical Foot Contact score (Tseng et al. 2023, sec. 5.1 and ``calc_physical_score``) of one
    sequence (N, J, 3) in metres: the mean over frames of ``a_root * min(v_left) * min(v_right)``, where
    ``a_root`` is the root's acceleration (its vertical part clamped below at 0: falling needs no contact,
    being pushed up or sideways does) divided by its maximum over the sequence, and ``v_*`` the horizontal displacement per frame of
    each foot's two joints (``feet``: left ankle, left toe, right ankle, right toe), the slower one
    counting. Lower is better: whenever the body accelerates, some foot should be planted. ``up``: the
    vertical axis (Y here; EDGE's data is Z-up)."""
    P = np.asarray(positions, dtype=np.float64)
    if P.shape[0] < 3:
        return 0.0
    flat = [i for i in range(3) if i != up]
    v = (P[1:, 0] - P[:-1, 0]) * fps
    a = (v[1:] - v[:-1]) * fps
    a[:, up] = np.maximum(a[:, up], 0.0)
    a = np.linalg.norm(a, axis=-1)
    if a.max() <= 0:
        return 0.0
    a = a / a.max()
    f = P[:, list(feet)][:, :, flat]
    fv = np.linalg.norm(f[2:] - f[1:-1], axis=-1)  # (N - 2, 4), metres per frame
    left, right = np.minimum(fv[:, 0], fv[:, 1]), np.minimum(fv[:, 2], fv[:, 3])
    return float((left * right * a).mean())


class PhysicalFootContact(Metric):
    """Mean PFC over sequences (:func:`physical_foot_contact`); ``feet`` as there (canonical skeleton:
    L_ankle, L_foot, R_ankle, R_foot)."""

    higher_is_better = False
    full_state_update = False

    def __init__(self, feet: tuple[int, int, int, int] = (7, 10, 8, 11), up: int = 1, **kw):
        super().__init__(**kw)
        self.feet, self.up = tuple(feet), int(up)
        self.add_state("total", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, positions, fps: float) -> None:
        for P in positions:
            P = P.detach().cpu().numpy() if isinstance(P, torch.Tensor) else np.asarray(P)
            self.total += physical_foot_contact(P, fps, self.feet, self.up)
            self.count += 1

    def compute(self) -> torch.Tensor:
        return (self.total / self.count.clamp_min(1)).float()
