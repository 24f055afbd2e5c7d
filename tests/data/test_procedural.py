"""The built-in corpus: deterministic, physically plausible, and its sentences tell the truth."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mofusion.data import procedural as P
from mofusion.formats.audio import read_audio, write_wav

FPS = 30.0


def _gen(kind, index=0, **params):
    i = P.KINDS.index(kind) + len(P.KINDS) * index
    spec = P.clip_spec(i, seed=3)
    spec.params.update(params)
    return P.generate(spec, FPS)


@pytest.fixture(scope="module")
def corpus():
    return [P.generate(P.clip_spec(i, seed=1), FPS) for i in range(3 * len(P.KINDS))]


def test_deterministic_and_seeded():
    a, b = P.generate(P.clip_spec(5, 0)), P.generate(P.clip_spec(5, 0))
    assert torch.equal(a.motion.rotations, b.motion.rotations) and torch.equal(a.motion.translations, b.motion.translations)
    c = P.generate(P.clip_spec(5, 1))
    assert a.spec.kind == c.spec.kind and not torch.equal(a.motion.translations, c.motion.translations)


def test_feet_planted_in_stance_and_never_below_floor(corpus):
    for g in corpus:
        pos = g.motion.positions().numpy()
        for s, (ankle, toe) in enumerate(P.FEET):
            v = np.linalg.norm(np.diff(pos[:, ankle, [0, 2]], axis=0), axis=1) * FPS
            both = g.contact[1:, s] & g.contact[:-1, s]
            if both.any():
                assert np.percentile(v[both], 95) < 0.05, (g.text, s)
        assert pos[:, [P.L_ANKLE, P.R_ANKLE, P.L_FOOT, P.R_FOOT], 1].min() > -1e-6, g.text
        # a stance foot touches the floor
        for s, (ankle, toe) in enumerate(P.FEET):
            low = pos[:, [ankle, toe], 1].min(1)
            if g.contact[:, s].any() and g.spec.kind != "kick":
                assert np.median(low[g.contact[:, s]]) < 0.01, g.text


def test_no_self_penetration(corpus):
    for g in corpus:
        pos = g.motion.positions().numpy()
        # legs never cross: left and right knees, ankles and toes stay apart
        for a, b in ((P.L_KNEE, P.R_KNEE), (P.L_ANKLE, P.R_ANKLE), (P.L_FOOT, P.R_FOOT)):
            assert np.linalg.norm(pos[:, a] - pos[:, b], axis=1).min() > 0.08, g.text
        # hands stay outside the torso: a capsule of radius 0.1 m around pelvis -> spine3
        for w in (P.L_WRIST, P.R_WRIST, P.L_ELBOW, P.R_ELBOW):
            a, b = pos[:, P.PELVIS], pos[:, P.SPINE3]
            ab = b - a
            u = np.clip(((pos[:, w] - a) * ab).sum(1) / (ab * ab).sum(1), 0, 1)
            d = np.linalg.norm(pos[:, w] - (a + u[:, None] * ab), axis=1)
            assert d.min() > 0.1, (g.text, w)


def test_wave_left_moves_left_wrist_far_more():
    for kind, moving, still in (("wave_left", P.L_WRIST, P.R_WRIST), ("wave_right", P.R_WRIST, P.L_WRIST),
                                ("raise_left", P.L_WRIST, P.R_WRIST), ("raise_right", P.R_WRIST, P.L_WRIST)):
        g = _gen(kind)
        assert ("left" if moving == P.L_WRIST else "right") in g.text
        pos = g.motion.positions().numpy()
        travel = lambda j: np.linalg.norm(np.diff(pos[:, j], axis=0), axis=1).sum()  # noqa: E731
        assert travel(moving) > 5 * travel(still), kind
        assert pos[:, moving, 1].max() > pos[:, P.HEAD, 1].max() - 0.3, kind  # the hand goes up high


def _heading_travel(g):
    pos = g.motion.positions().numpy()
    d = pos[-1, 0] - pos[0, 0]
    fwd0 = g.motion.skeleton.forward(torch.as_tensor(pos[:5])).mean(0).numpy()
    return float(d[[0, 2]] @ fwd0[[0, 2]] / np.linalg.norm(fwd0[[0, 2]])), pos


def test_locomotion_matches_its_sentence():
    walk, _ = _heading_travel(_gen("walk"))
    back, _ = _heading_travel(_gen("walk_backwards"))
    run, _ = _heading_travel(_gen("run"))
    assert walk > 2.0 and back < -2.0 and run > walk
    slow = _gen("walk", pace="slowly", speed=0.75)
    quick = _gen("walk", pace="quickly", speed=1.3)
    v = lambda g: _heading_travel(g)[0] / g.spec.duration  # noqa: E731
    assert "slowly" in slow.text and "quickly" in quick.text and v(quick) > 1.4 * v(slow)
    for direction in ("left", "right"):
        g = _gen("turn", direction=direction, turn_degrees=120.0)
        assert g.text.endswith(f"turns {direction}")
        f = g.motion.skeleton.forward(g.motion.positions()).numpy()
        yaw = np.unwrap(np.arctan2(f[:, 0], f[:, 2]))
        turned = np.rad2deg(yaw[-10:].mean() - yaw[:10].mean())
        # positive yaw turns toward +x, the body's left
        assert (turned > 80) if direction == "left" else (turned < -80), turned


def test_jump_has_flight_and_squat_goes_down():
    g = _gen("jump", count=2)
    pos = g.motion.positions().numpy()
    air = ~g.contact.any(1)
    assert air.sum() > 5
    low = pos[:, [P.L_ANKLE, P.R_ANKLE, P.L_FOOT, P.R_FOOT], 1].min(1)
    assert low[air].max() > 0.1 and "twice" in g.text
    s = _gen("squat")
    sp = s.motion.positions().numpy()
    assert sp[:, 0, 1].min() < sp[0, 0, 1] - 0.3


def test_dance_moves_on_the_beat(tmp_path):
    g = _gen("dance", bpm=120.0, offset=0.5)
    assert g.audio is not None and g.beats is not None
    assert np.allclose(np.diff(g.beats), 0.5)
    pos = g.motion.positions().numpy()
    pelvis = pos[:, 0, 1]
    # the deepest bounces (pelvis minima) sit on beats
    mins = [i for i in range(1, len(pelvis) - 1) if pelvis[i] < pelvis[i - 1] and pelvis[i] <= pelvis[i + 1]]
    deep = np.percentile(pelvis, 30)
    inner = [i for i in mins if 1.0 < i / FPS < g.spec.duration - 1.0 and pelvis[i] < deep]
    assert len(inner) >= 4
    for i in inner:
        assert np.abs(g.beats - i / FPS).min() <= 1.0 / FPS + 1e-9
    # the audio has its energy right after each beat (the kick), not just before
    sr = g.audio_sr
    for b in g.beats[1:-1]:
        k = int(b * sr)
        after = np.abs(g.audio[k: k + sr // 20]).mean()
        before = np.abs(g.audio[k - sr // 20: k - sr // 100]).mean()
        assert after > 5 * before
    # a real WAV round trip
    write_wav(tmp_path / "beat.wav", g.audio, sr)
    wave, sr2 = read_audio(tmp_path / "beat.wav")
    assert sr2 == sr and np.abs(wave - g.audio).max() < 1e-4


def test_uniform_dance_tempos_cover_the_grids_range_and_change_nothing_else():
    grid = [P.clip_spec(i, 0, ("dance",)) for i in range(60)]
    uni = [P.clip_spec(i, 0, ("dance",), "uniform") for i in range(60)]
    bpm = np.array([u.params["bpm"] for u in uni])
    assert {g.params["bpm"] for g in grid} <= set(P.TEMPO_GRID)
    assert bpm.min() >= 90 and bpm.max() <= 140 and len(set(bpm)) == 60  # no tempo drawn twice
    assert np.mean(np.isin(bpm, P.TEMPO_GRID)) == 0  # off the grid
    assert np.histogram(bpm, bins=5, range=(90, 140))[0].min() >= 5  # spread over the range, not clumped
    for g, u in zip(grid, uni):  # every other parameter is the same draw
        assert {k: v for k, v in g.params.items() if k != "bpm"} == {k: v for k, v in u.params.items() if k != "bpm"}
        assert g.duration == u.duration
    assert P.clip_spec(3, 0, ("walk",), "uniform") == P.clip_spec(3, 0, ("walk",))
    g = P.generate(uni[0], fps=FPS)
    assert np.allclose(np.diff(g.beats), 60.0 / uni[0].params["bpm"])  # the music follows the drawn tempo
    with pytest.raises(ValueError, match="dance_tempo='free'"):
        P.clip_spec(0, 0, ("dance",), "free")


def test_band_music_keeps_the_beat_grid_and_varies_its_arrangement():
    clicks = _gen("dance", bpm=120.0, offset=0.5)
    spec = P.clip_spec(P.KINDS.index("dance"), seed=3)
    spec.params.update(bpm=120.0, offset=0.5)
    band = P.generate(spec, FPS, music="band", seed=3)
    # the same dance and beats; only the audio changes
    assert torch.equal(band.motion.rotations, clicks.motion.rotations) and np.array_equal(band.beats, clicks.beats)
    assert band.audio.shape == clicks.audio.shape and not np.allclose(band.audio, clicks.audio)
    assert np.array_equal(P.generate(spec, FPS, music="band", seed=3).audio, band.audio)  # a pure function
    # arrangements differ from seed to seed; each strikes an onset on (nearly) every beat: more energy just
    # after the beat than just before it
    sr = P.AUDIO_SR
    waves = [P.synth_band(6.0, 120.0, 0.5, seed=k)[0] for k in range(6)]
    assert min(np.abs(a - b).mean() for i, a in enumerate(waves) for b in waves[i + 1:]) > 1e-3
    for w in waves:
        assert 0.3 - 1e-6 <= np.abs(w).max() <= 0.9 + 1e-6 and w.dtype == np.float32
        starts = [int(b * sr) for b in np.arange(0.5, 6.0, 0.5)[1:-1]]
        rise = [np.abs(w[i: i + sr // 25]).mean() > 1.5 * np.abs(w[i - sr // 25: i - sr // 200]).mean() for i in starts]
        assert np.mean(rise) >= 0.8
    assert P.generate(P.clip_spec(0, seed=3), FPS, music="band").audio is None  # not a dance: no music
    with pytest.raises(ValueError, match="valid styles"):
        P.generate(spec, FPS, music="orchestra")


def test_every_kind_has_a_sentence():
    texts = {P.generate(P.clip_spec(i, 0)).text for i in range(2 * len(P.KINDS))}
    assert len(texts) >= len(P.KINDS)
    assert all(t.startswith("a person ") for t in texts)


def test_tempo_bands_draw_over_their_union_and_leave_the_gaps_empty():
    bands = ((55.0, 70.0), (90.0, 140.0), (170.0, 200.0))
    one = [P.clip_spec(i, 0, ("dance",), "uniform", tempo_bands=((90.0, 140.0),)) for i in range(40)]
    assert one == [P.clip_spec(i, 0, ("dance",), "uniform") for i in range(40)]  # the default band, exactly
    wide = [P.clip_spec(i, 0, ("dance",), "uniform", tempo_bands=bands) for i in range(600)]
    bpm = np.array([w.params["bpm"] for w in wide])
    counts = [int(((bpm >= lo) & (bpm <= hi)).sum()) for lo, hi in bands]
    assert sum(counts) == 600  # nothing in the gaps
    # each band's share follows its width (15 : 50 : 30), within a few standard deviations
    for c, (lo, hi) in zip(counts, bands):
        p = (hi - lo) / 95.0
        assert abs(c / 600 - p) < 4 * np.sqrt(p * (1 - p) / 600)
    for a, b in zip(one, wide):  # every other parameter is the same draw
        assert {k: v for k, v in a.params.items() if k != "bpm"} == {k: v for k, v in b.params.items() if k != "bpm"}
    grid = [P.clip_spec(i, 0, ("dance",), "grid", tempo_grid=(60.0, 180.0)) for i in range(40)]
    assert {g.params["bpm"] for g in grid} == {60.0, 180.0}
    assert [g.duration for g in grid] == [P.clip_spec(i, 0, ("dance",)).duration for i in range(40)]
    assert P.tempo_draws("grid") == tuple((float(b), float(b)) for b in P.TEMPO_GRID)
    assert P.tempo_draws("uniform", bands=bands) == bands
    for bad, msg in ((((70, 60),), r"tempo_bands\[0\] = \[70, 60\]: each band"),
                     (((55, 70), (65, 80)), r"tempo_bands\[1\] .* do not overlap \(the previous one ends at 70\)"),
                     ((), "tempo_bands is empty")):
        with pytest.raises(ValueError, match=msg):
            P.clip_spec(0, 0, ("dance",), "uniform", tempo_bands=bad)


def test_mixed_music_gives_each_dance_one_of_the_two_styles():
    styles = [P.music_of("mixed", i, seed=0) for i in range(200)]
    assert set(styles) == set(P.MUSIC_STYLES) and 70 < styles.count("band") < 130
    assert styles == [P.music_of("mixed", i, seed=0) for i in range(200)]  # a pure function of (seed, index)
    assert P.music_of("band", 5) == "band" and P.music_of("clicks", 5) == "clicks"
    spec = P.clip_spec(P.KINDS.index("dance"), seed=0)
    mixed = P.generate(spec, fps=FPS, music="mixed")
    same = P.generate(spec, fps=FPS, music=P.music_of("mixed", spec.index, 0))
    assert np.array_equal(mixed.audio, same.audio) and np.array_equal(mixed.beats, same.beats)
    with pytest.raises(ValueError, match="music='orchestra'"):
        P.music_of("orchestra", 0)


def test_beat_index_runs_through_each_beat_and_on_at_the_end_intervals():
    """By hand: beats at 0.5, 1 and 2 s; before the first at its interval (0.5 s), after the last at its (1 s)."""
    u = P.beat_index(np.array([0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0]), np.array([0.5, 1.0, 2.0]))
    assert np.allclose(u, [-1.0, -0.5, 0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0])
    for bad in ([1.0], [1.0, 1.0], [2.0, 1.0]):
        with pytest.raises(ValueError, match="strictly increasing"):
            P.beat_index(np.zeros(3), np.array(bad))


def test_a_held_dance_rests_outside_its_beats_and_pauses_only_on_them():
    """With ``hold``, a dance on given beats stands still (upright, arms down) up to half a beat before the
    first beat and from half a beat after the last, so its speed minima (the kinematic beats, Bailando's
    smoothing) all lie within two frames of a beat; without it, the same beats carried on past the last one
    give pauses there too."""
    from mofusion.metrics.dance import kinematic_beats

    spec = P.clip_spec(P.KINDS.index("dance"), seed=3)
    beats = 1.2 + 0.5 * np.arange(8)  # 1.2 .. 4.7 s in a 7 s clip
    params = {**spec.params, "beats": tuple(beats), "offset": beats[0]}
    held = P.animate(P.ClipSpec(spec.index, "dance", 7.0, {**params, "hold": True}), FPS)[0]
    R = held.rotations.numpy()
    t = np.arange(R.shape[0]) / FPS
    before, after = t < beats[0] - 0.25 - 1e-9, t > beats[-1] + 0.25 + 1e-9
    for rest in (before, after):
        assert np.abs(R[rest] - R[rest][:1]).max() < 1e-6  # still
    assert np.allclose(R[before][0], R[after][0], atol=1e-6)  # the same upright pose at both ends
    assert np.abs(R[(t > beats[0]) & (t < beats[-1])] - R[before][0]).max() > 0.3  # it dances between them
    kb = kinematic_beats(held.positions().numpy(), FPS)
    assert len(kb) >= 6 and all(np.abs(beats - k).min() <= 2 / FPS + 1e-9 for k in kb)
    free = P.animate(P.ClipSpec(spec.index, "dance", 7.0, params), FPS)[0]
    assert any(np.abs(beats - k).min() > 0.2 for k in kinematic_beats(free.positions().numpy(), FPS))


def test_a_dance_on_given_beats_is_the_grid_dance_when_they_are_the_grid():
    """A dance animated on explicit beat times that are a regular grid is the grid dance itself; on uneven
    beats its deepest bounces follow them."""
    spec = P.clip_spec(P.KINDS.index("dance"), seed=3)
    grid = P.animate(spec, FPS)[0]
    beat = 60.0 / spec.params["bpm"]
    on = P.ClipSpec(spec.index, "dance", spec.duration, {**spec.params, "beats": tuple(
        spec.params["offset"] + beat * np.arange(-2, spec.duration / beat + 1))})
    given = P.animate(on, FPS)[0]
    assert torch.allclose(given.rotations, grid.rotations, atol=1e-6)
    assert torch.allclose(given.translations, grid.translations, atol=1e-6)
    uneven = np.cumsum([0.3, 0.5, 0.45, 0.6, 0.4, 0.55, 0.5, 0.35, 0.6, 0.5])
    pelvis = P.animate(P.ClipSpec(0, "dance", 5.0, {**spec.params, "beats": tuple(uneven), "offset": uneven[0]}),
                       FPS)[0]
    y = pelvis.positions().numpy()[:, 0, 1]
    deep = [i for i in range(1, len(y) - 1) if y[i] < y[i - 1] and y[i] <= y[i + 1] and y[i] < np.percentile(y, 30)
            and 1.0 < i / FPS < 4.0]
    assert len(deep) >= 4
    for i in deep:
        assert np.abs(uneven - i / FPS).min() <= 1.0 / FPS + 1e-9
