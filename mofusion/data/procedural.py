"""The built-in corpus: procedural motions on the canonical skeleton, with sentences and beats.

Every clip is a pure function of ``(seed, index)``: :func:`clip_spec` draws the
parameters, :func:`generate` animates them. The generator works like a puppeteer
with foot locks:

1. joint angles are analytic functions of time (gait phase, beat phase, ...);
   a leg's sagittal angles are *world* angles (thigh and shin from vertical),
   turned into local rotations, with the ankle keeping a stance foot flat;
2. the generator knows when each foot is in contact (stance); the root's
   horizontal position is then solved so the stance ankle stays where it landed
   (blended over double support), and its height so the stance foot touches the
   floor (y = 0); no foot is ever below the floor;
3. flight phases (runs, jumps) follow a ballistic arc (g = 9.81 m/s^2).

Axes follow the canonical skeleton: Y up, the body faces +Z, its left is +X,
metres, radians inside, degrees in parameters. A positive rotation about X
swings a hanging limb backwards; positive yaw turns left.

Dance clips carry a synthesised click-and-kick track, or with ``music="band"`` a
randomised arrangement on the same beats (a real waveform, written as WAV by the
cache), whose beats fall exactly where the knees bend deepest and the arms reach
their widest; ``labels["beats"]`` lists the beat times (s).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from mofusion.skeleton.canonical import canonical_skeleton
from mofusion.skeleton.motion import Motion
from mofusion.skeleton.kinematics import forward_kinematics

#: bump when generated motions change (caches key on it)
GENERATOR_VERSION = 1
GRAVITY = 9.81
AUDIO_SR = 22050

KINDS = (
    "walk", "run", "walk_backwards", "turn", "wave_left", "wave_right", "wave_both",
    "raise_left", "raise_right", "raise_both", "jump", "squat", "kick", "dance",
)  # fmt: skip

# canonical joint indices
PELVIS, L_HIP, R_HIP, SPINE1, L_KNEE, R_KNEE, SPINE2, L_ANKLE, R_ANKLE, SPINE3 = range(10)
L_FOOT, R_FOOT, NECK, L_COLLAR, R_COLLAR, HEAD, L_SHOULDER, R_SHOULDER = range(10, 18)
L_ELBOW, R_ELBOW, L_WRIST, R_WRIST = range(18, 22)
FEET = ((L_ANKLE, L_FOOT), (R_ANKLE, R_FOOT))
#: resting arm: lowered this far from the T-pose (degrees)
ARM_DOWN = 72.0


# ----------------------------------------------------------------------------- rotations (numpy, batched)
def _rx(a):
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def _smooth(x):
    """Smoothstep on [0, 1] (clamped): 0 -> 0, 1 -> 1, zero slope at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _bump(x):
    """0 at x <= 0 and x >= 1, 1 at x = 0.5, smooth (sin^2)."""
    x = np.clip(x, 0.0, 1.0)
    return np.sin(np.pi * x) ** 2


def _envelope(t, duration, ramp=0.5):
    """Ease in over the first ``ramp`` seconds and out over the last."""
    return _smooth(t / ramp) * _smooth((duration - t) / ramp)


# ----------------------------------------------------------------------------- specs
@dataclass
class ClipSpec:
    """Parameters of one generated clip. ``params`` depend on ``kind``; ``duration`` in seconds."""

    index: int
    kind: str
    duration: float
    params: dict = field(default_factory=dict)


#: how a dance's tempo is drawn (:func:`clip_spec`): one of a grid of tempos, or uniform over bands
DANCE_TEMPOS = ("grid", "uniform")
#: the six tempos (bpm) of ``grid`` by default
TEMPO_GRID = (90, 100, 110, 120, 128, 140)
#: the band (bpm, inclusive) ``uniform`` draws from by default: the grid's range
TEMPO_BANDS = ((90.0, 140.0),)


def check_tempo_bands(bands) -> tuple[tuple[float, float], ...]:
    """``bands`` as sorted ``(lo, hi)`` pairs in bpm; a ValueError names the first bad one (not a pair,
    not 0 < lo < hi, or overlapping the previous band)."""
    out: list[tuple[float, float]] = []
    for i, b in enumerate(bands):
        if len(b) != 2 or not 0 < float(b[0]) < float(b[1]):
            raise ValueError(f"tempo_bands[{i}] = {list(b)}: each band is [lo, hi] bpm with 0 < lo < hi")
        lo, hi = float(b[0]), float(b[1])
        if out and lo <= out[-1][1]:
            raise ValueError(f"tempo_bands[{i}] = {list(b)}: bands are in increasing order and do not overlap "
                             f"(the previous one ends at {out[-1][1]:g})")
        out.append((lo, hi))
    if not out:
        raise ValueError("tempo_bands is empty: give at least one [lo, hi] band in bpm")
    return tuple(out)


def tempo_draws(dance_tempo: str = "grid", grid=TEMPO_GRID, bands=TEMPO_BANDS) -> tuple[tuple[float, float], ...]:
    """The tempos (bpm) dances are drawn from, as closed intervals: a grid's tempos as ``(b, b)``,
    ``uniform``'s bands as they are. What a benchmark checks its held-out tempos against."""
    if dance_tempo == "grid":
        return tuple((float(b), float(b)) for b in sorted(grid))
    return check_tempo_bands(bands)


def clip_spec(index: int, seed: int = 0, kinds: tuple[str, ...] = KINDS, dance_tempo: str = "grid",
              tempo_grid=TEMPO_GRID, tempo_bands=TEMPO_BANDS) -> ClipSpec:
    """The parameters of clip ``index``: the kinds cycle, everything else is drawn from ``(seed, index)``.
    ``dance_tempo``: a dance's bpm is one of ``tempo_grid`` (``grid``), or uniform over the union of
    ``tempo_bands`` (``uniform``: a model cannot learn a few tempos by heart, it has to follow the beat,
    and bands with gaps leave tempos between them that no training dance has). The other parameters are
    the same draws whatever the tempo options."""
    if dance_tempo not in DANCE_TEMPOS:
        raise ValueError(f"dance_tempo={dance_tempo!r}; valid: {', '.join(DANCE_TEMPOS)}")
    rng = np.random.default_rng([seed, index, GENERATOR_VERSION])
    kind = kinds[index % len(kinds)]
    pace = rng.choice(["slowly", "normal", "quickly"])
    speed = {"slowly": 0.75, "normal": 1.0, "quickly": 1.3}[pace]
    p: dict = {"pace": str(pace), "speed": float(speed * rng.uniform(0.92, 1.08))}
    duration = float(rng.uniform(4.0, 8.0))
    if kind == "turn":
        p["direction"] = str(rng.choice(["left", "right"]))
        p["turn_degrees"] = float(rng.uniform(60, 150))
        p["turn_start"] = float(rng.uniform(0.3, 0.5))
    elif kind in ("jump", "squat"):
        p["count"] = int(rng.integers(1, 4))
        duration = 1.0 + 1.6 * p["count"] * (1.0 / speed) + rng.uniform(0.3, 1.0)
    elif kind == "kick":
        p["side"] = str(rng.choice(["left", "right"]))
        duration = float(rng.uniform(2.5, 4.0))
    elif kind == "dance":
        p["bpm"] = float(rng.choice(TEMPO_GRID))  # drawn even when unused, so every later draw stays the same
        if dance_tempo == "grid" and tuple(tempo_grid) != TEMPO_GRID:  # its own stream, for the same reason
            g = sorted(float(b) for b in tempo_grid)
            p["bpm"] = float(np.random.default_rng([seed, index, GENERATOR_VERSION, 2]).choice(g))
        elif dance_tempo == "uniform":
            p["bpm"] = _uniform_over(check_tempo_bands(tempo_bands),
                                     np.random.default_rng([seed, index, GENERATOR_VERSION, 1]))
        p["offset"] = float(rng.uniform(0.2, 0.6))
        duration = float(rng.uniform(6.0, 10.0))
    elif kind.startswith(("wave", "raise")):
        p["hold"] = float(rng.uniform(0.6, 1.4))
    p["sway"] = float(rng.uniform(0.5, 1.5))  # small idle body sway amplitude scale
    p["phase"] = float(rng.uniform(0, 1))
    return ClipSpec(index, kind, round(duration, 3), p)


def _uniform_over(bands: tuple[tuple[float, float], ...], rng: np.random.Generator) -> float:
    """A tempo uniform over the union of ``bands`` (bpm, rounded to 0.001): one draw over their total
    width, mapped into its band. One band [lo, hi] gives exactly ``rng.uniform(lo, hi)``."""
    widths = np.array([hi - lo for lo, hi in bands])
    u = float(rng.uniform(0.0, float(widths.sum())))
    for (lo, hi), w in zip(bands, widths):
        if u <= w:
            return round(lo + u, 3)
        u -= w
    return round(bands[-1][1], 3)


_HANDS = {"left": "the left hand", "right": "the right hand", "both": "both hands"}
_TIMES = {1: "once", 2: "twice", 3: "three times"}
#: sentence templates per kind, filled from the parameters (``pace`` is "", " slowly" or " quickly")
_SENTENCES = {
    "walk": "a person walks forward{pace}",
    "run": "a person runs forward{pace}",
    "walk_backwards": "a person walks backwards{pace}",
    "turn": "a person walks forward{pace}, then turns {direction}",
    "wave": "a person waves {hand}{pace}",
    "raise": "a person raises {hand}{pace}",
    "jump": "a person jumps in place {times}",
    "squat": "a person squats down and stands up {times}",
    "kick": "a person kicks forward with the {side} leg",
    "dance": "a person dances to a {tempo} beat, bouncing and swinging the arms",
}


def describe(spec: ClipSpec) -> str:
    """The sentence of a clip, from its parameters."""
    k, p = spec.kind, spec.params
    base, _, which = k.partition("_")
    template = _SENTENCES.get(k) or _SENTENCES[base]
    bpm = p.get("bpm", 0)
    return template.format(
        pace={"slowly": " slowly", "normal": "", "quickly": " quickly"}[p["pace"]],
        direction=p.get("direction", ""), hand=_HANDS.get(which, ""), times=_TIMES.get(p.get("count"), ""),
        side=p.get("side", ""), tempo="slow" if bpm < 105 else ("fast" if bpm >= 125 else "steady"))


# ----------------------------------------------------------------------------- the pose program
@dataclass
class _Pose:
    """Angle tracks over N frames (radians)."""

    N: int
    yaw: np.ndarray = None  # root heading
    pitch: np.ndarray = None  # pelvis forward tilt (+: trunk forward)
    roll: np.ndarray = None
    thigh: np.ndarray = None  # (N, 2) world forward angle of each thigh (L, R)
    knee: np.ndarray = None  # (N, 2) flexion (+)
    foot: np.ndarray = None  # (N, 2) extra toe-up angle on top of "flat"
    hip_out: np.ndarray = None  # (N, 2) abduction (+: away from the midline)
    spine: np.ndarray = None  # (N,) forward bend spread over the three spine joints
    arm_raise: np.ndarray = None  # (N, 2) shoulder elevation from the T-pose (+ up); -ARM_DOWN hangs
    arm_swing: np.ndarray = None  # (N, 2) forward swing (+ forward)
    elbow: np.ndarray = None  # (N, 2) flexion forward (+)
    elbow_up: np.ndarray = None  # (N, 2) forearm lift in the frontal plane (+ up), for waving
    contact: np.ndarray = None  # (N, 2) bool stance
    flight: np.ndarray = None  # (N,) bool: no foot on the ground
    #: jumps in place land where they took off: the horizontal foot locks hold through the flight
    hold_anchors: bool = False

    def __post_init__(self):
        z1, z2 = np.zeros(self.N), np.zeros((self.N, 2))
        for name in ("yaw", "pitch", "roll", "spine"):
            if getattr(self, name) is None:
                setattr(self, name, z1.copy())
        for name in ("thigh", "knee", "foot", "hip_out", "arm_swing", "elbow", "elbow_up"):
            if getattr(self, name) is None:
                setattr(self, name, z2.copy())
        if self.arm_raise is None:
            self.arm_raise = np.full((self.N, 2), -np.deg2rad(ARM_DOWN))
        if self.contact is None:
            self.contact = np.ones((self.N, 2), dtype=bool)
        if self.flight is None:
            self.flight = np.zeros(self.N, dtype=bool)


def _leg_lengths() -> tuple[float, float, float]:
    """(thigh, shin, ankle height over the floor with the foot flat), metres, from the canonical rest pose."""
    off = canonical_skeleton().offsets
    return float(np.linalg.norm(off[L_KNEE])), float(np.linalg.norm(off[L_ANKLE])), float(-off[L_FOOT][1])


def _leg_ik(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two-link sagittal IK: (thigh forward angle from vertical, knee flexion) placing the ankle at
    ``(x forward, y up)`` relative to the hip (y < 0)."""
    l1, l2, _ = _leg_lengths()
    d = np.clip(np.hypot(x, y), 0.2, l1 + l2 - 1e-6)
    knee = np.pi - np.arccos(np.clip((l1 * l1 + l2 * l2 - d * d) / (2 * l1 * l2), -1, 1))
    alpha = np.arccos(np.clip((l1 * l1 + d * d - l2 * l2) / (2 * l1 * d), -1, 1))
    return np.arctan2(x, -y) + alpha, knee


def _gait(t: np.ndarray, p: dict, run: bool, backwards: bool, T: float, pose: "_Pose") -> None:
    """Fill a walking or running gait by IK of the ankle paths.

    Per leg, the phase (cycles) is in stance for its first ``beta`` fraction: the
    ankle sweeps back under the hip at constant speed (so the body moves at a
    constant speed over the locked foot); in swing it travels to the next
    footfall along a smoothstep path, lifted by ``lift * sin(pi w)``. The hip
    height keeps the stance leg at 97 % (walk) or 92 % (run) extension; in a run's
    flight phase it follows a ballistic arc.
    """
    l1, l2, ah = _leg_lengths()
    L = l1 + l2
    sp = p["speed"]
    cadence = (1.35 if run else 0.95) * (0.8 + 0.25 * sp)  # gait cycles per second
    beta = 0.36 if run else 0.5
    ext = 0.92 if run else 0.97
    env = _envelope(t, T, ramp=0.7)
    sweep = (0.75 if run else 0.55) * sp * env  # stance sweep of the ankle under the hip (m)
    lift = (0.14 if run else 0.07) * env
    cycle = 1.0 / cadence
    phase = p["phase"] + t * cadence
    v = sweep / (beta * cycle)  # body speed (m/s)
    flight_T = max(0.0, (0.5 - beta)) * cycle
    # hip height over the ankle level
    x_st, in_st, w_sw = np.zeros((len(t), 2)), np.zeros((len(t), 2), bool), np.zeros((len(t), 2))
    for s in range(2):
        f = np.mod(phase + 0.5 * s, 1.0)
        in_st[:, s] = f < beta
        x_st[:, s] = sweep / 2 - sweep * np.clip(f / beta, 0, 1)
        w_sw[:, s] = np.clip((f - beta) / (1 - beta), 0, 1)
    h_stance = np.sqrt(np.maximum((ext * L) ** 2 - x_st ** 2, 0.04))
    hip = np.where(in_st.any(1), np.where(in_st, h_stance, np.inf).min(1), 0.0)
    fl = ~in_st.any(1)
    if fl.any():
        h_edge = np.sqrt(np.maximum((ext * L) ** 2 - (sweep / 2) ** 2, 0.04))
        tau = np.mod(phase, 0.5) / cadence - beta * cycle
        hip = np.where(fl, h_edge + 0.5 * GRAVITY * np.clip(tau, 0, None) * np.clip(flight_T - tau, 0, None), hip)
    sign = -1.0 if backwards else 1.0
    for s in range(2):
        w = w_sw[:, s]
        D = v * (1 - beta) * cycle  # how far the hip travels during a swing
        x_sw = -sweep / 2 + (sweep + D) * _smooth(w) - D * w
        x = np.where(in_st[:, s], x_st[:, s], x_sw) * sign
        y = -(hip - np.where(in_st[:, s], 0.0, lift * np.sin(np.pi * w)))
        pose.thigh[:, s], pose.knee[:, s] = _leg_ik(x, y)
        pose.foot[:, s] = np.where(in_st[:, s], 0.0, np.deg2rad(10) * np.sin(np.pi * w))
        pose.contact[:, s] = in_st[:, s] | (env < 0.02)
        # arms swing against the leg of the other side
        pose.arm_swing[:, 1 - s] = 1.1 * np.arctan2(x, hip) * env
    pose.flight = ~pose.contact.any(1)


def _idle(pose: _Pose, t: np.ndarray, p: dict):
    """Breathing and a small weight shift, so standing clips are not frozen."""
    a = 0.015 * p["sway"]
    pose.roll += a * np.sin(2 * np.pi * 0.4 * t + 6.28 * p["phase"])
    pose.spine += 0.02 * np.sin(2 * np.pi * 0.25 * t + 3.0 * p["phase"])


def beat_index(t: np.ndarray, beats: np.ndarray) -> np.ndarray:
    """Beats since the first beat at times ``t`` (s): piecewise linear through ``(beats[k], k)``, carried
    on before the first beat and after the last at the first and last intervals, so a dance on irregular
    beats (a real song's) bounces deepest on each of them. ``beats``: (B >= 2,) strictly increasing s."""
    beats = np.asarray(beats, dtype=np.float64)
    if beats.ndim != 1 or beats.size < 2 or not np.all(np.diff(beats) > 0):
        raise ValueError(f"beat_index: beats must be 2 or more strictly increasing times, got {beats.tolist()}")
    k = np.arange(beats.size, dtype=np.float64)
    u = np.interp(t, beats, k)
    first, last = beats[1] - beats[0], beats[-1] - beats[-2]
    u = np.where(t < beats[0], (t - beats[0]) / first, u)
    return np.where(t > beats[-1], k[-1] + (t - beats[-1]) / last, u)


def _program(spec: ClipSpec, t: np.ndarray) -> _Pose:
    k, p, T = spec.kind, spec.params, spec.duration
    N = len(t)
    pose = _Pose(N)
    sp = p["speed"]
    if k in ("walk", "walk_backwards", "turn", "run"):
        run = k == "run"
        _gait(t, p, run, k == "walk_backwards", T, pose)
        env = _envelope(t, T, ramp=0.7)
        pose.elbow[:] = np.deg2rad(75 if run else 18)
        pose.pitch += np.deg2rad(9 if run else 3) * env * (1 if k != "walk_backwards" else -0.5)
        if k == "turn":
            total = np.deg2rad(p["turn_degrees"]) * (1 if p["direction"] == "left" else -1)
            t0 = p["turn_start"] * T
            pose.yaw = total * _smooth((t - t0) / max(1.2, 0.35 * T))
    elif k.startswith("wave"):
        sides = {"wave_left": [0], "wave_right": [1], "wave_both": [0, 1]}[k]
        up = _smooth((t - 0.3) / 0.5) * _smooth((T - 0.3 - t) / 0.5)
        freq = 1.6 * sp
        for s in sides:
            pose.arm_raise[:, s] = -np.deg2rad(ARM_DOWN) + up * np.deg2rad(ARM_DOWN + 15)
            pose.elbow_up[:, s] = up * (np.deg2rad(75) + np.deg2rad(28) * np.sin(2 * np.pi * freq * t))
        _idle(pose, t, p)
    elif k.startswith("raise"):
        sides = {"raise_left": [0], "raise_right": [1], "raise_both": [0, 1]}[k]
        rise = 0.9 / sp
        hold = p["hold"]
        t_up = 0.4
        up = _smooth((t - t_up) / rise) * _smooth((t_up + rise + hold + rise - t) / rise)
        for s in sides:
            pose.arm_raise[:, s] = -np.deg2rad(ARM_DOWN) + up * np.deg2rad(ARM_DOWN + 80)
            pose.elbow[:, s] = np.deg2rad(10) * up
        _idle(pose, t, p)
    elif k in ("jump", "squat"):
        period = 1.6 / sp
        start = 0.5
        local = (t - start) / period
        cyc = np.floor(local)
        u = local - cyc
        active = (cyc >= 0) & (cyc < p["count"])
        if k == "squat":
            d = np.where(active, _bump(u), 0.0)
            pose.thigh[:] = (np.deg2rad(95) * d)[:, None]
            pose.knee[:] = (np.deg2rad(115) * d)[:, None]
            pose.pitch += np.deg2rad(25) * d
            pose.spine += np.deg2rad(10) * d
            pose.arm_swing[:] = (np.deg2rad(70) * d)[:, None]
        else:
            # crouch (0-0.35), push (0.35-0.45), flight (0.45-0.7), land and absorb (0.7-1)
            crouch = np.where(u < 0.35, _bump(u / 0.7), np.where(u < 0.45, _bump(0.5) * (0.45 - u) / 0.1, 0.0))
            land = np.where(u >= 0.7, _bump((u - 0.7) / 0.3) * 0.8, 0.0)
            tuck = np.where((u >= 0.45) & (u < 0.7), _bump((u - 0.45) / 0.25), 0.0)
            d = np.where(active, crouch + land, 0.0)
            tk = np.where(active, tuck, 0.0)
            pose.thigh[:] = (np.deg2rad(60) * d + np.deg2rad(25) * tk)[:, None]
            pose.knee[:] = (np.deg2rad(80) * d + np.deg2rad(35) * tk)[:, None]
            pose.foot[:] = (-np.deg2rad(25) * tk)[:, None]  # toes point down in the air
            pose.pitch += np.deg2rad(20) * d
            pose.arm_swing[:] = (np.deg2rad(-35) * d + np.deg2rad(120) * tk)[:, None]
            air = active & (u >= 0.45) & (u < 0.7)
            pose.contact[:] = ~air[:, None]
            pose.flight = air
            pose.hold_anchors = True
        _idle(pose, t, p)
    elif k == "kick":
        s = 0 if p["side"] == "left" else 1
        t0, dur = 0.8, 0.9 / sp
        u = (t - t0) / dur
        lift = _bump(u)
        snap = _bump(np.clip((u - 0.25) / 0.5, 0, 1))
        pose.thigh[:, s] = np.deg2rad(75) * lift
        pose.knee[:, s] = np.deg2rad(80) * lift * (1 - snap) + np.deg2rad(8) * lift
        pose.foot[:, s] = -np.deg2rad(20) * snap
        pose.contact[:, s] = ~((u > 0.02) & (u < 0.98))
        pose.pitch -= np.deg2rad(8) * lift
        pose.arm_swing[:, 1 - s] = np.deg2rad(30) * lift
        pose.arm_raise[:, :] += np.deg2rad(20) * lift[:, None]
        pose.hip_out[:, 1 - s] = np.deg2rad(3) * lift
    elif k == "dance":
        if "beats" in p:  # a song's tracked beats (mofusion.data.sources.music_folder); u = 0 at the offset
            b = np.asarray(p["beats"], dtype=np.float64)
            u = beat_index(t, b) - beat_index(np.array([p["offset"]]), b)[0]
            if p.get("hold", False):  # rest upright (the bounce's top, arms lowered) from half a beat outside them
                ends = beat_index(b[[0, -1]], b) - beat_index(np.array([p["offset"]]), b)[0]
                u = np.clip(u, ends[0] - 0.5, ends[1] + 0.5)
        else:
            u = (t - p["offset"]) / (60.0 / p["bpm"])  # beats since the first beat
        # a held dance eases neither in nor out: its rests are still, so no pause lies where no beat does
        env = np.ones_like(t) if p.get("hold", False) else _envelope(t, T, ramp=0.4)
        # deepest knee bend exactly on each beat: cos^2 peaks at integer u
        bounce = env * np.cos(np.pi * u) ** 2 * (u > -0.5)
        pose.thigh[:] = (np.deg2rad(22) * bounce)[:, None]
        pose.knee[:] = (np.deg2rad(40) * bounce)[:, None]
        pose.pitch += np.deg2rad(10) * bounce
        # arms reach their widest on beats, alternating sides every beat: cos(pi u) is +-1 on beats
        swing = env * np.cos(np.pi * u) * (u > -0.5)
        pose.arm_raise[:, 0] = -np.deg2rad(ARM_DOWN) + np.deg2rad(55) * np.clip(swing, 0, None)
        pose.arm_raise[:, 1] = -np.deg2rad(ARM_DOWN) + np.deg2rad(55) * np.clip(-swing, 0, None)
        pose.elbow[:] = (np.deg2rad(35) * env)[:, None]
        pose.roll += np.deg2rad(5) * swing
    else:
        raise ValueError(f"unknown kind {k!r}")
    return pose


def _local_rotations(pose: _Pose) -> np.ndarray:
    """(N, 22, 3, 3) local rotations of the canonical skeleton from the angle tracks."""
    N = pose.N
    R = np.broadcast_to(np.eye(3), (N, 22, 3, 3)).copy()
    R[:, PELVIS] = _ry(pose.yaw) @ _rx(pose.pitch) @ _rz(pose.roll)
    for j in (SPINE1, SPINE2, SPINE3):
        R[:, j] = _rx(pose.spine / 3)
    # leaning the trunk by `pitch` also tilts the legs: the hip removes it so thigh angles are world angles
    for s, (hip, knee, ankle) in enumerate(((L_HIP, L_KNEE, L_ANKLE), (R_HIP, R_KNEE, R_ANKLE))):
        sign = 1.0 if s == 0 else -1.0
        q_hip = -pose.thigh[:, s] - pose.pitch
        q_knee = pose.knee[:, s]
        R[:, hip] = _rx(q_hip) @ _rz(sign * pose.hip_out[:, s])
        R[:, knee] = _rx(q_knee)
        # flat foot: cancel the chain's accumulated pitch; then lift the toes by `foot`
        R[:, ankle] = _rx(-(pose.pitch + q_hip + q_knee) - pose.foot[:, s])
    # neck and head keep the gaze level: undo half of the trunk tilt each
    R[:, NECK] = _rx(-(pose.pitch + pose.spine) / 2)
    R[:, HEAD] = _rx(-(pose.pitch + pose.spine) / 2)
    for s, (sh, el) in enumerate(((L_SHOULDER, L_ELBOW), (R_SHOULDER, R_ELBOW))):
        sign = 1.0 if s == 0 else -1.0
        # elevate in the frontal plane (about z, mirrored), then swing about the lateral axis
        R[:, sh] = _rx(-pose.arm_swing[:, s]) @ _rz(sign * pose.arm_raise[:, s])
        # forward flexion about the upper arm's y, then the frontal-plane lift used for waving
        R[:, el] = _rz(sign * pose.elbow_up[:, s]) @ _ry(-sign * pose.elbow[:, s])
    return R


def _solve_root(G: np.ndarray, P: np.ndarray, pose: _Pose, fps: float) -> np.ndarray:
    """Root trajectory (N, 3) that keeps stance ankles in place and feet on the floor.

    ``G``, ``P``: global rotations and positions with the root at the origin.
    """
    N = pose.N
    rel_ankle = np.stack([P[:, L_ANKLE], P[:, R_ANKLE]], 1)  # (N, 2, 3)
    low = np.stack([P[:, list(f)].min(1)[:, 1] for f in FEET], 1)  # (N, 2) lowest foot joint height
    root = np.zeros((N, 3))
    anchors: list[np.ndarray | None] = [None, None]
    since = [0, 0]
    vel = np.zeros(3)
    prev = np.zeros(3)
    lock = np.ones_like(pose.contact) if pose.hold_anchors else pose.contact
    for i in range(N):
        c = lock[i]
        guess = prev + vel if i else np.zeros(3)
        for s in range(2):
            if c[s] and anchors[s] is None:
                anchors[s] = guess + rel_ankle[i, s]
                since[s] = 0
            elif not c[s]:
                anchors[s] = None
            if c[s]:
                since[s] += 1
        live = [s for s in range(2) if anchors[s] is not None]
        if live:
            # the foot planted longest carries the body; the other joins over a few frames
            ws = np.array([min(since[s], max(3, int(0.12 * fps))) for s in live], dtype=float)
            ws = ws / ws.sum()
            pos = sum(w * (anchors[s] - rel_ankle[i, s]) for w, s in zip(ws, live))
            root[i, [0, 2]] = pos[[0, 2]]
        else:
            root[i, [0, 2]] = guess[[0, 2]]
        if i:
            vel = root[i] - root[i - 1]
            vel[1] = 0.0
        prev = root[i]
    # height: stance feet on the floor; ballistic arcs in flight; never below the floor
    y = np.full(N, np.nan)
    for i in range(N):
        c = pose.contact[i]
        if c.any():
            y[i] = -low[i, c].min()
    flight = np.isnan(y)
    if flight.all():
        y[:] = -low.min(1)
    else:
        idx = np.flatnonzero(flight)
        runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1) if idx.size else []
        for r in runs:
            a, b = r[0] - 1, r[-1] + 1
            ya = y[a] if a >= 0 else y[b]
            yb = y[b] if b < N else ya
            n = b - a
            tau = (np.arange(1, n) / fps)
            Tf = n / fps
            y[r] = ya + (yb - ya) * np.arange(1, n) / n + 0.5 * GRAVITY * tau * (Tf - tau)
    root[:, 1] = np.maximum(y, -low.min(1))
    return root


def synth_beats(duration: float, bpm: float, offset: float, sr: int = AUDIO_SR) -> tuple[np.ndarray, np.ndarray]:
    """(waveform (S,) float32, beat times (B,) s): a kick drum every beat and a click on the off-beats."""
    S = int(round(duration * sr))
    t = np.arange(S) / sr
    wave = np.zeros(S)
    beat = 60.0 / bpm
    beats = np.arange(offset, duration, beat)
    for k, b in enumerate(beats):
        i = int(round(b * sr))
        n = min(S - i, int(0.25 * sr))
        if n <= 0:
            continue
        tt = t[:n]
        # kick: a falling 110 -> 45 Hz sine with an exponential decay; accent on the downbeat
        f = 45 + 65 * np.exp(-tt * 30)
        kick = np.sin(2 * np.pi * np.cumsum(f) / sr) * np.exp(-tt * 12) * (1.0 if k % 4 == 0 else 0.7)
        wave[i: i + n] += 0.6 * kick
        j = int(round((b + beat / 2) * sr))
        m = min(S - j, int(0.03 * sr))
        if m > 0:
            wave[j: j + m] += 0.25 * np.sin(2 * np.pi * 2000 * t[:m]) * np.exp(-t[:m] * 150)
    return np.clip(wave, -1, 1).astype(np.float32), beats


#: the built-in dances' music: ``clicks`` (:func:`synth_beats`, the default) or ``band`` (:func:`synth_band`)
MUSIC_STYLES = ("clicks", "band")
#: what a corpus's dances can carry: one style for all, or ``mixed``, each dance either style (even odds,
#: drawn from ``(seed, index)``), so a model hears both timbres on every tempo
CORPUS_MUSIC = (*MUSIC_STYLES, "mixed")


def music_of(music: str, index: int, seed: int = 0) -> str:
    """The style of dance ``index``'s music in a corpus whose ``music`` is one of :data:`CORPUS_MUSIC`."""
    if music not in CORPUS_MUSIC:
        raise ValueError(f"music={music!r}: valid styles are {list(CORPUS_MUSIC)}")
    if music != "mixed":
        return music
    return MUSIC_STYLES[int(np.random.SeedSequence([seed, index, 3]).generate_state(1)[0]) % 2]


_MAJOR, _MINOR = (0, 2, 4, 5, 7, 9, 11), (0, 2, 3, 5, 7, 8, 10)


def _tone(f: float, n: int, sr: int, harmonics: np.ndarray, attack: float, decay: float) -> np.ndarray:
    """``n`` samples of a note at ``f`` Hz: harmonics k with amplitudes ``harmonics[k-1]`` (those above
    Nyquist dropped), a linear attack (s) and an exponential decay (1/s)."""
    tt = np.arange(n) / sr
    out = np.zeros(n)
    for k, a in enumerate(harmonics, start=1):
        if a and k * f < sr / 2:
            out += a * np.sin(2 * np.pi * k * f * tt)
    return out * np.minimum(1.0, tt / max(attack, 1e-4)) * np.exp(-tt * decay)


def synth_band(duration: float, bpm: float, offset: float, seed: int, sr: int = AUDIO_SR) -> tuple[np.ndarray, np.ndarray]:
    """(waveform (S,) float32, beat times (B,) s): a randomised arrangement on :func:`synth_beats`' beat grid,
    so a model cannot learn the beat from one drum's timbre (domain randomisation toward real songs).

    From ``seed``: a key (major or minor, root E2-D#3) and a four-bar chord progression, then each layer
    on or off with its own gain and timbre (harmonic amplitudes, attack, decay): a kick with a random pitch
    sweep on every beat, a noise snare on beats 2 and 4, hi-hats on the eighths, a bass note and
    a chord struck on every beat (so pitched onsets carry the beat where no drum does), a lead on random
    eighths, and a noise floor. At least one of kick, bass and chord plays; the peak is scaled to 0.3-0.9."""
    rng = np.random.default_rng(seed)
    S = int(round(duration * sr))
    wave = np.zeros(S)
    beat = 60.0 / bpm
    beats = np.arange(offset, duration, beat)
    scale = np.array(_MAJOR if rng.random() < 0.5 else _MINOR)
    root = int(rng.integers(40, 52))  # MIDI E2-D#3
    prog = rng.choice(7, size=4)  # one chord degree per bar
    on = {k: rng.random() < p for k, p in (("kick", 0.7), ("snare", 0.6), ("hats", 0.6), ("bass", 0.7),
                                           ("chord", 0.8), ("lead", 0.5))}
    if not (on["kick"] or on["bass"] or on["chord"]):
        on[str(rng.choice(["kick", "bass", "chord"]))] = True
    gain = {k: float(rng.uniform(0.15, 0.6)) for k in on}
    timbre = {k: rng.uniform(0, 1, 8) ** rng.uniform(1, 4) for k in ("bass", "chord", "lead")}
    decay = {k: float(rng.uniform(*r)) for k, r in (("bass", (2, 8)), ("chord", (1, 6)), ("lead", (3, 12)))}
    k0, k1, kdec = float(rng.uniform(70, 150)), float(rng.uniform(35, 60)), float(rng.uniform(8, 20))
    hz = lambda m: 440.0 * 2 ** ((m - 69) / 12)  # noqa: E731

    def put(i: int, x: np.ndarray) -> None:
        if 0 <= i < S:
            n = min(S - i, x.size)
            wave[i: i + n] += x[:n]

    def degree(d: int, octave: int = 0) -> int:
        return root + 12 * (octave + d // 7) + int(scale[d % 7])

    for k, b in enumerate(beats):
        i = int(round(b * sr))
        bar = prog[(k // 4) % 4]
        accent = 1.0 if k % 4 == 0 else 0.75
        if on["kick"]:
            n = int(0.25 * sr)
            tt = np.arange(n) / sr
            f = k1 + (k0 - k1) * np.exp(-tt * 30)
            put(i, gain["kick"] * accent * np.sin(2 * np.pi * np.cumsum(f) / sr) * np.exp(-tt * kdec))
        if on["snare"] and k % 2 == 1:
            n = int(0.15 * sr)
            put(i, gain["snare"] * rng.standard_normal(n) * np.exp(-np.arange(n) / sr * 25))
        if on["bass"]:
            put(i, gain["bass"] * accent * _tone(hz(degree(int(bar), -1)), int(beat * sr), sr, timbre["bass"], 0.005,
                                                 decay["bass"]))
        if on["chord"]:
            n = int(beat * sr)
            ch = sum(_tone(hz(degree(int(bar) + d, 1)), n, sr, timbre["chord"], 0.01, decay["chord"]) for d in (0, 2, 4))
            put(i, gain["chord"] * accent * ch / 3)
        for h in range(2 if on["hats"] else 0):
            n = int(0.03 * sr)
            put(int(round((b + h * beat / 2) * sr)),
                0.5 * gain["hats"] * np.diff(rng.standard_normal(n + 1)) * np.exp(-np.arange(n) / sr * 120))
        if on["lead"]:
            for h in range(2):
                if rng.random() < 0.6:
                    m = degree(int(rng.integers(0, 7)), 2)
                    put(int(round((b + h * beat / 2) * sr)),
                        0.5 * gain["lead"] * _tone(hz(m), int(beat / 2 * sr), sr, timbre["lead"], 0.01, decay["lead"]))
    wave += float(rng.uniform(0, 0.01)) * rng.standard_normal(S)
    peak = np.abs(wave).max()
    if peak > 0:
        wave *= float(rng.uniform(0.3, 0.9)) / peak
    return wave.astype(np.float32), beats


@dataclass
class GeneratedClip:
    """A generated clip: the motion (canonical skeleton, metres), its sentence, labels,
    stance flags (N, 2) (left, right), and the audio (dance only)."""

    spec: ClipSpec
    motion: Motion
    text: str
    labels: dict
    contact: np.ndarray
    audio: np.ndarray | None = None
    audio_sr: int = AUDIO_SR
    beats: np.ndarray | None = None


def generate(spec: ClipSpec, fps: float = 30.0, music: str = "clicks", seed: int = 0) -> GeneratedClip:
    """Animate ``spec`` at ``fps`` on the canonical skeleton. A dance's ``music`` is one of
    :data:`CORPUS_MUSIC` (:func:`music_of`); ``band`` draws its arrangement from ``(seed, spec.index)``."""
    music = music_of(music, spec.index, seed)
    motion, contact = animate(spec, fps)
    labels = {"kind": spec.kind, **{k: (f"{v:.3f}" if isinstance(v, float) else str(v)) for k, v in spec.params.items()}}
    audio = beats = None
    if spec.kind == "dance":
        if music == "band":
            audio, beats = synth_band(spec.duration, spec.params["bpm"], spec.params["offset"],
                                      seed=int(np.random.SeedSequence([seed, spec.index, 2]).generate_state(1)[0]))
        else:
            audio, beats = synth_beats(spec.duration, spec.params["bpm"], spec.params["offset"])
        labels["beats"] = " ".join(f"{b:.4f}" for b in beats)
    return GeneratedClip(spec, motion, describe(spec), labels, contact, audio, AUDIO_SR, beats)


def animate(spec: ClipSpec, fps: float = 30.0) -> tuple[Motion, np.ndarray]:
    """(the motion of ``spec`` at ``fps`` on the canonical skeleton, its stance flags (N, 2) (left, right)),
    with no music: what :func:`generate` animates. A dance whose ``params["beats"]`` (s) are given bounces
    on those beats (:func:`beat_index`) instead of on a grid from ``bpm``, starting, as on the grid, half a
    beat before its first beat, ``offset`` (one of ``beats``); with ``params["hold"]`` it also stops half a
    beat after the last of them, and stands still outside them, upright, arms lowered."""
    skel = canonical_skeleton()
    N = int(round(spec.duration * fps)) + 1
    t = np.arange(N) / fps
    pose = _program(spec, t)
    Rt = torch.as_tensor(_local_rotations(pose))
    trans = skel.translations(N)
    G, P = forward_kinematics(Rt, trans, skel.parents)
    trans[:, 0] = torch.as_tensor(_solve_root(G.numpy(), P.numpy(), pose, fps))
    return Motion(skel, Rt, trans, fps=fps, name=f"{spec.kind}_{spec.index:05d}"), pose.contact.copy()
