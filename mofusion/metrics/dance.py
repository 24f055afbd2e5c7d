"""Dance metrics: the Beat Alignment Score (BAS), in the two variants the literature uses, EDGE's
Physical Foot Contact score (PFC), and the AIST++ kinetic and geometric features with their FID and
diversity (FID_k, FID_g, Div_k, Div_g).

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

from mofusion.metrics.distributions import frechet_distance, mean_pairwise_distance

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


def beat_scores(motion_beats: np.ndarray, music_beats: np.ndarray, sigma: float = 0.1,
                variant: str = "kinematic") -> np.ndarray:
    """Each beat of the averaged-over set (the motion's for ``kinematic``, the music's for ``music``; beats in
    seconds) scored exp(-d^2 / 2 sigma^2) by its distance d to the nearest beat of the other set, in its
    order; empty when either set is."""
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    a, b = (np.asarray(motion_beats, float), np.asarray(music_beats, float))
    over, to = (a, b) if variant == "kinematic" else (b, a)
    if len(over) == 0 or len(to) == 0:
        return np.zeros(0)
    d = np.abs(over[:, None] - to[None]).min(1)
    return np.exp(-(d ** 2) / (2 * sigma ** 2))


def beat_alignment(motion_beats: np.ndarray, music_beats: np.ndarray, sigma: float = 0.1,
                   variant: str = "kinematic") -> float:
    """The score of one sequence (beats in seconds): the mean of :func:`beat_scores`; 0 when the
    averaged-over set is empty."""
    s = beat_scores(motion_beats, music_beats, sigma, variant)
    return float(s.mean()) if len(s) else 0.0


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


# ---------------------------------------------------------------------------------------------- features
#: the SMPL body joints the features name, in the canonical skeleton's order (SMPL's first 22)
FEATURE_JOINTS = ("root", "lhip", "rhip", "belly", "lknee", "rknee", "spine", "lankle", "rankle", "chest", "ltoes",
                  "rtoes", "neck", "linshoulder", "rinshoulder", "head", "lshoulder", "rshoulder", "lelbow", "relbow",
                  "lwrist", "rwrist")
#: the reference code's body scales (metres, SMPL's mean shape): humerus length, shoulder width, hip width
_HL = float(np.linalg.norm(np.subtract([1.99113488e-01, 2.36807942e-01, -1.80702247e-02],
                                       [4.54445392e-01, 2.21158922e-01, -4.10167128e-02])))
_SW = float(np.linalg.norm(np.subtract([1.99113488e-01, 2.36807942e-01, -1.80702247e-02],
                                       [-1.91692337e-01, 2.36928746e-01, -1.23055102e-02])))
_HW = float(np.linalg.norm(np.subtract([5.64076714e-02, -3.23069185e-01, 1.09197125e-02],
                                       [-6.24834076e-02, -3.31302464e-01, 1.50412619e-02])))


def _window_mean(X: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Mean of rows ``X[lo[i]:hi[i]]`` for each i (rows of X: (M, ...)); 0 where the window is empty."""
    c = np.concatenate([np.zeros((1,) + X.shape[1:]), np.cumsum(X, axis=0)])
    n = np.maximum(hi - lo, 0)
    s = c[np.maximum(hi, lo)] - c[lo]
    return s / np.maximum(n, 1).reshape((-1,) + (1,) * (X.ndim - 1))


def kinetic_features(positions: np.ndarray, fps: float, window: int = 2, up: int = 1) -> np.ndarray:
    """AIST++'s kinetic features (Li et al. 2021; the fairmotion ``KineticFeatures`` that AIST++ and
    Bailando's ``extract_kinetic_features`` call, ``sliding_window=2``): per joint of ``positions``
    (N, J, 3) in metres, the mean over frames 1..N-1 of the squared horizontal and of the squared vertical
    speed (each from the displacements in a window of +-``window`` frames), and of the acceleration's
    magnitude (second differences in the same window): (3 J,), joint-major, m^2/s^2 and m/s^2.

    The acceleration uses ``(p[k+1] - 2 p[k] + p[k-1]) / dt^2``; the reference code divides only the
    earlier position by the frame time (an operator-precedence slip), which makes that feature a scaled
    position rather than an acceleration."""
    P = np.asarray(positions, dtype=np.float64)
    N = P.shape[0]
    if N < 3:
        raise ValueError(f"kinetic features need at least 3 frames, got {N}")
    dt = 1.0 / float(fps)
    i = np.arange(1, N)
    D = P[1:] - P[:-1]  # displacement k ends at frame k + 1
    # frame i averages displacements i + j - 1 for j in -w..w that exist: k in [i-1-w, i-1+w] n [0, N-2]
    v = _window_mean(D, np.clip(i - 1 - window, 0, N - 1), np.clip(i + window, 0, N - 1)) / dt
    flat = [a for a in range(3) if a != up]
    kh = (np.linalg.norm(v[..., flat], axis=-1) ** 2).mean(0)
    kv = (np.abs(v[..., up]) ** 2).mean(0)
    A = P[2:] - 2 * P[1:-1] + P[:-2]  # second difference k is centred on frame k + 1
    acc = _window_mean(A, np.clip(i - window - 1, 0, N - 2), np.clip(i + window, 0, N - 2)) / dt ** 2
    ke = np.linalg.norm(acc, axis=-1).mean(0)
    return np.stack([kh, kv, ke], axis=-1).reshape(-1).astype(np.float32)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def geometric_features(positions: np.ndarray, fps: float) -> np.ndarray:
    """AIST++'s 32 geometric (boolean, Mueller et al. 2005) features, each averaged over frames 1..N-1,
    as Bailando's ``extract_manual_features`` lists them (``utils/features/manual_new.py``), on the
    canonical skeleton's 22 SMPL joints (``positions`` (N, 22, 3), metres, Y up). Thresholds scale with
    the reference code's SMPL humerus length, shoulder width and hip width. As there, ``f_move``'s moving
    point is its third joint. Velocities use the motion's own frame time (the reference code passes
    1/120 s whatever the data's rate). Returns (32,) in [0, 1]."""
    P = np.asarray(positions, dtype=np.float64)
    if P.ndim != 3 or P.shape[1] != len(FEATURE_JOINTS) or P.shape[0] < 2:
        raise ValueError(f"geometric features need (N >= 2, {len(FEATURE_JOINTS)}, 3) positions, got {P.shape}")
    dt = 1.0 / float(fps)
    cur, prev = P[1:], P[:-1]
    F = cur.shape[0]
    y_min = np.zeros((F, 3))
    y_min[:, 1] = cur[..., 1].min(-1)
    virtual = {"zero": np.zeros((F, 3)), "y_unit": np.tile([0.0, 1.0, 0.0], (F, 1)),
               "minus_y_unit": np.tile([0.0, -1.0, 0.0], (F, 1)), "y_min": y_min}

    def at(name, frames=cur):
        return virtual[name] if name in virtual else frames[:, FEATURE_JOINTS.index(name)]

    def dot(a, b):
        return (a * b).sum(-1)

    def move(j1, j2, j3, j4, thr):  # velocity of j3 relative to j1 along j1 -> j2
        vel = (at(j3) - at(j1)) - (at(j3, prev) - at(j1, prev))
        return dot(vel, _unit(at(j2) - at(j1))) / dt > thr

    def nmove(j1, j2, j3, j4, thr):  # velocity of j4 relative to j1 along the normal of plane (j1, j2, j3)
        vel = (at(j4) - at(j1)) - (at(j4, prev) - at(j1, prev))
        n = np.cross(at(j3) - at(j1), at(j2) - at(j1))
        return dot(vel, _unit(n)) / dt > thr

    def plane(j1, j2, j3, j4, thr):  # j4's signed distance to the plane through j1, j2, j3
        n = np.cross(at(j3) - at(j1), at(j2) - at(j1))
        return dot(_unit(n), at(j4) - at(j1)) > thr

    def nplane(j1, j2, j3, j4, thr):  # j4's signed distance to the plane through j3 with normal j1 -> j2
        return dot(_unit(at(j2) - at(j1)), at(j4) - at(j3)) > thr

    def angle(j1, j2, j3, j4, rng):  # the angle between j1 -> j2 and j3 -> j4, in degrees, inside rng
        c = dot(_unit(at(j2) - at(j1)), _unit(at(j4) - at(j3)))
        a = np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))
        return (a > rng[0]) & (a < rng[1])

    def fast(j, thr):
        return np.linalg.norm(at(j) - at(j, prev), axis=-1) / dt > thr

    hl, sw, hw = _HL, _SW, _HW
    f = [
        nmove("neck", "rhip", "lhip", "rwrist", 1.8 * hl), nmove("neck", "lhip", "rhip", "lwrist", 1.8 * hl),
        nplane("chest", "neck", "neck", "rwrist", 0.2 * hl), nplane("chest", "neck", "neck", "lwrist", 0.2 * hl),
        move("belly", "chest", "chest", "rwrist", 1.8 * hl), move("belly", "chest", "chest", "lwrist", 1.8 * hl),
        angle("relbow", "rshoulder", "relbow", "rwrist", (0, 110)),
        angle("lelbow", "lshoulder", "lelbow", "lwrist", (0, 110)),
        nplane("lshoulder", "rshoulder", "lwrist", "rwrist", 2.5 * sw),
        move("lwrist", "rwrist", "rwrist", "lwrist", 1.4 * hl), move("rwrist", "root", "lwrist", "root", 1.4 * hl),
        move("lwrist", "root", "rwrist", "root", 1.4 * hl),
        fast("rwrist", 2.5 * hl), fast("lwrist", 2.5 * hl),
        plane("root", "lhip", "ltoes", "rankle", 0.38 * hl), plane("root", "rhip", "rtoes", "lankle", 0.38 * hl),
        nplane("zero", "y_unit", "y_min", "rankle", 1.2 * hl), nplane("zero", "y_unit", "y_min", "lankle", 1.2 * hl),
        nplane("lhip", "rhip", "lankle", "rankle", 2.1 * hw),
        angle("rknee", "rhip", "rknee", "rankle", (0, 110)), angle("lknee", "lhip", "lknee", "lankle", (0, 110)),
        fast("rankle", 2.5 * hl), fast("lankle", 2.5 * hl),
        angle("neck", "root", "rshoulder", "relbow", (25, 180)), angle("neck", "root", "lshoulder", "lelbow", (25, 180)),
        angle("neck", "root", "rhip", "rknee", (50, 180)), angle("neck", "root", "lhip", "lknee", (50, 180)),
        plane("rankle", "neck", "lankle", "root", 0.5 * hl),
        angle("neck", "root", "zero", "y_unit", (70, 110)),
        nplane("zero", "minus_y_unit", "y_min", "rwrist", -1.2 * hl),
        nplane("zero", "minus_y_unit", "y_min", "lwrist", -1.2 * hl),
        fast("root", 2.3 * hl),
    ]
    return np.stack(f, axis=-1).astype(np.float32).mean(0)


FEATURE_KINDS = {"kinetic": kinetic_features, "geometric": geometric_features}


def normalise_features(real: np.ndarray, *others: np.ndarray, floor: float = 0.1, eps: float = 1e-3) -> list[np.ndarray]:
    """Standardise every set by the real set's mean and standard deviation, as Bailando's ``normalize``
    does before FID and diversity, with the deviation floored at ``floor * |mean| + eps``: a feature that
    barely varies over the real set (a synthetic reference; the boolean features that are always 0)
    would otherwise scale any departure from it by up to the reference's ``1 / (std + 1e-10)``."""
    mu, sd = real.mean(0), real.std(0)
    sd = np.maximum(sd, floor * np.abs(mu) + eps)
    return [(x - mu) / sd for x in (real, *others)]


class _DanceFeatures(Metric):
    """Feature sets of real and generated dances. ``update(positions, fps, real=False)``: a list of
    (N, 22, 3) canonical joint tracks in metres; the features are kept per sequence (cat-reduced)."""

    full_state_update = False

    def __init__(self, kind: str = "kinetic", **kw):
        super().__init__(**kw)
        if kind not in FEATURE_KINDS:
            raise ValueError(f"kind must be one of {sorted(FEATURE_KINDS)}, got {kind!r}")
        self.kind = kind
        self.add_state("real", default=[], dist_reduce_fx="cat")
        self.add_state("fake", default=[], dist_reduce_fx="cat")

    def update(self, positions, fps: float, real: bool = False) -> None:
        fn = FEATURE_KINDS[self.kind]
        for P in positions:
            P = P.detach().cpu().numpy() if isinstance(P, torch.Tensor) else np.asarray(P)
            (self.real if real else self.fake).append(torch.from_numpy(fn(P, fps)).double()[None])

    def _sets(self) -> tuple[np.ndarray, np.ndarray]:
        def cat(x):
            return (torch.cat(x) if isinstance(x, list) else x).cpu().numpy() if len(x) else np.zeros((0, 1))
        return cat(self.real), cat(self.fake)


class DanceFID(_DanceFeatures):
    """FID_k (``kind="kinetic"``) or FID_g (``"geometric"``) of the generated set against the real one,
    both standardised by the real set's statistics (:func:`normalise_features`)."""

    higher_is_better = False

    def compute(self) -> torch.Tensor:
        real, fake = self._sets()
        if len(real) < 2 or len(fake) < 2:
            raise ValueError(f"FID_{self.kind[0]} needs at least 2 real and 2 generated sequences, got "
                             f"{len(real)} and {len(fake)}")
        r, f = normalise_features(real, fake)
        return torch.tensor(frechet_distance(f, r))


class DanceDiversity(_DanceFeatures):
    """Div_k / Div_g: the mean pairwise distance of the generated set's features, standardised by the
    real set's statistics when there is one (Bailando's ``calculate_avg_distance``)."""

    higher_is_better = True

    def compute(self) -> torch.Tensor:
        real, fake = self._sets()
        if len(real) >= 2:
            fake = normalise_features(real, fake)[1]
        return torch.tensor(mean_pairwise_distance(fake))
