"""The music-to-dance and mixing benchmarks: scoring by hand on ground-truth dances, and tiny end-to-end
runs of every row and of the command on a tiny text-and-music checkpoint."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from mofusion.evaluation import music_benchmark as mb


def test_songs_are_outside_the_training_draws_and_carry_their_beats():
    from mofusion.data.procedural import synth_beats

    songs = mb.synthetic_songs(mb.HELD_OUT_BPM, mb.HELD_OUT_OFFSETS, 4.0, "synthetic")
    assert len(songs) == 8 and all(not 90 <= s.bpm <= 140 and not 0.2 <= s.offset <= 0.6 for s in songs)
    val = mb.synthetic_songs(mb.VAL_BPM, mb.VAL_OFFSETS, 4.0, "validation")
    assert not {(s.bpm, s.offset) for s in val} & {(s.bpm, s.offset) for s in songs}
    np.testing.assert_allclose(songs[0].beats(), synth_beats(4.0, songs[0].bpm, songs[0].offset)[1])
    assert songs[0].features(12.5).shape == (int(4.0 * 12.5) + 1, 35)
    band = mb.synthetic_songs(mb.HELD_OUT_BPM, mb.HELD_OUT_OFFSETS, 4.0, "synthetic", music="band")
    assert [s.name for s in band][0] == "synthetic_band_75bpm_0.05s"
    np.testing.assert_allclose(band[0].beats(), songs[0].beats())  # the same beat grid, another arrangement
    # two songs on one grid differ by their arrangement's seed alone
    twins = mb.synthetic_songs((80.0, 80.0), (0.05,), 4.0, "t", music="band")
    np.testing.assert_allclose(twins[0].beats(), twins[1].beats())
    assert not np.allclose(twins[0].waveform, twins[1].waveform)
    with pytest.raises(ValueError, match="valid styles"):
        mb.synthetic_songs((80.0,), (0.05,), 4.0, "t", music="orchestra")


def test_ground_truth_dances_score_on_their_own_beats_and_not_on_shuffled_ones():
    songs = mb.synthetic_songs((80.0, 150.0), (0.05,), 6.0, "t")
    gt = mb.ground_truth(songs, 2)
    assert gt[0][0].shape == (181, 22, 3)  # 6 s at 12.5 fps (76 frames), upsampled to 30 fps
    beats = [s.beats() for s in songs]
    own = mb.score_dances(gt, beats)
    other = mb.score_dances(gt, beats, mb.shuffled(len(songs)))
    assert own.bas_kinematic.min() > 0.95  # speed minima on the beats, within sigma
    assert own.bas_kinematic.mean() > other.bas_kinematic.mean() + 0.3
    # at a random phase on their own songs the dances score the songs' chance level, far under their own
    phase = mb.score_dances(gt, beats, phase=True)
    assert own.bas_kinematic.mean() > phase.bas_kinematic.mean() + 0.3 and own.bas_music.mean() > phase.bas_music.mean()
    x = gt[1][0]
    assert phase.bas_kinematic[2] == mb.phase_chance(x, beats[1])["kinematic"]
    s = mb.summarize_dances(own, mb.reference_dances(4, 6.0), boots=20)
    assert s["songs"] == 2 and s["samples"] == 4 and s["bas_kinematic_ci"][0] <= s["bas_kinematic"] <= s["bas_kinematic_ci"][1]
    assert np.isfinite([s["fid_k"], s["fid_g"], s["div_k"], s["div_g"]]).all()
    assert s["bas_kinematic_per_song"] == pytest.approx([own.bas_kinematic[own.song == i].mean() for i in (0, 1)])
    d = mb.paired_song_difference(own, other, "bas_kinematic", boots=20)
    assert d["diff"] == pytest.approx(own.bas_kinematic.mean() - other.bas_kinematic.mean())
    with pytest.raises(ValueError, match="at least 2 songs"):
        mb.shuffled(1)
    with pytest.raises(ValueError, match="onto itself"):
        mb.shuffled(4, 4)


def test_shuffled_music_never_pairs_a_song_with_one_of_a_related_tempo():
    """The held-out songs come two offsets per tempo; at 80 bpm 0.05 s and 0.8 s lie one beat apart, so the
    next song would share the grid. The partner is then two songs on (the next tempo); real songs (no tempo)
    take the next one; where no cyclic shift avoids related tempos, a general derangement does."""
    held = mb.synthetic_songs(mb.HELD_OUT_BPM, mb.HELD_OUT_OFFSETS, 8.0, "t")
    assert [s.bpm for s in held] == [75.0, 75.0, 80.0, 80.0, 150.0, 150.0, 160.0, 160.0]
    part = mb.shuffle_partners(held)
    assert part == [2, 3, 4, 5, 6, 7, 0, 1] and sorted(part) == list(range(8))
    assert not any(mb.related_tempos(held[i].bpm, held[j].bpm) for i, j in enumerate(part))
    b80 = [held[2].beats(), held[3].beats()]  # why: the same grid, one beat apart
    assert np.allclose(b80[1][:5], b80[0][1:6])
    assert mb.related_tempos(75.0, 150.0) and mb.related_tempos(80.0, 80.0) and mb.related_tempos(160.0, 79.5)
    assert not mb.related_tempos(75.0, 80.0) and not mb.related_tempos(80.0, 150.0) and not mb.related_tempos(None, 80.0)

    def songs(bpms):
        return [mb.Song(f"s{i}", "t", np.zeros(100), 100, bpm=b) for i, b in enumerate(bpms)]

    assert mb.shuffle_partners(songs([None, None, None])) == [1, 2, 0]
    # every cyclic shift of these pairs two songs of one tempo (shifts 1 and 4: 90 -> 90; 2 and 3: 100 -> 100)
    odd = songs([90.0, 90.0, 100.0, 110.0, 100.0])
    assert all(any(mb.related_tempos(odd[i].bpm, odd[(i + k) % 5].bpm) for i in range(5)) for k in range(1, 5))
    part = mb.shuffle_partners(odd)
    assert sorted(part) == list(range(5)) and all(i != j for i, j in enumerate(part))
    assert not any(mb.related_tempos(odd[i].bpm, odd[j].bpm) for i, j in enumerate(part))
    with pytest.warns(UserWarning, match="no pairing of these 3 songs avoids related tempos"):
        assert mb.shuffle_partners(songs([80.0, 80.0, 160.0])) == [1, 2, 0]
    # 40 songs, 25 at one tempo: no pairing exists, and an assignment says so at once (no search over 40!)
    with pytest.warns(UserWarning, match="no pairing of these 40 songs"):
        assert mb.shuffle_partners(songs([90.0] * 25 + [101.0 + i for i in range(15)])) == mb.shuffled(40)


def test_the_beat_tracker_is_scored_against_the_true_beats_by_hand():
    from mofusion.formats.music import BEATS

    song = mb.Song("double", "synthetic", np.zeros(22050 * 4, np.float32), 22050, 75.0, 0.0,
                   true_beats=np.arange(0.0, 4.0, 0.8))  # 75 bpm, 4 s: beats at 0, 0.8, ..., 3.2
    feats = np.zeros((51, 35), np.float32)
    feats[0:51:5, BEATS] = 1  # a tracker at double tempo: a beat every 0.4 s, on the true ones and halfway between
    song._cache[12.5] = feats
    t = mb.tracker_scores([song], 12.5)
    off = np.exp(-0.4 ** 2 / (2 * 0.1 ** 2))  # 0.4 s from the nearest true beat
    # kinematic: each of the 11 tracked beats (0-4 s) by its nearest true beat (the one at 4.0 s is 0.8 s past 3.2 s)
    want = (5 * 1.0 + 5 * off + np.exp(-0.8 ** 2 / (2 * 0.1 ** 2))) / 11
    assert t["bas_kinematic"] == pytest.approx(want) and t["bas_music"] == pytest.approx(1.0)
    assert t["bas_kinematic_per_song"] == [pytest.approx(want)]
    with pytest.raises(ValueError, match="real: no true beats"):
        mb.tracker_scores([mb.Song("real", "real", np.zeros(100, np.float32), 22050)], 12.5)


def test_the_music_benchmark_command_on_a_tiny_checkpoint(tmp_path, tiny_music_ckpt):
    from benchmarks.music2dance import main

    out = tmp_path / "m2d.md"
    assert main(["--ckpt", str(tiny_music_ckpt), "--k", "1", "--guidance", "1", "--steps", "2", "--reference", "3",
                 "--seconds", "3", "--no-real", "--long-seconds", "6", "--window-seconds", "3", "--overlap-seconds",
                 "1", "--boots", "10", "--loggers", "csv", "--log-dir", str(tmp_path / "logs"), "--out", str(out)]) == 0
    res = json.loads(out.with_suffix(".json").read_text())
    rows = res["synthetic"]["rows"]
    assert set(rows) == {"ground truth", "unconditioned (w=0)", "model w=1", "model w=1, shuffled music",
                         "model w=1, random phase"}
    assert "w=1 minus random phase, bas_kinematic" in res["synthetic"]["diffs"]
    assert rows["model w=1"]["samples"] == 8 and "fid_k" in rows["model w=1"]
    # the control rows rescore the model's dances: no FID of their own, a dash in the table
    assert "fid_k" not in rows["model w=1, shuffled music"] and "fid_k" not in rows["model w=1, random phase"]
    assert rows["model w=1, random phase"]["pfc"] == rows["model w=1"]["pfc"]
    assert "| model w=1, random phase |" in out.read_text() and "| - | - | - | - |" in out.read_text()
    assert res["long"]["joins"] == 2 and res["long"]["inpainted"]["at_joins"] > 0
    assert "| ground truth |" in out.read_text()
    tr = res["synthetic"]["tracker"]  # the beat column's own score against the true beats, per song too
    songs = mb.synthetic_songs(mb.HELD_OUT_BPM, mb.HELD_OUT_OFFSETS, 3.0, "synthetic")
    assert tr == pytest.approx(mb.tracker_scores(songs, 12.5))  # the file holds the held-out songs' own scores
    assert "the beat column the model reads (librosa's beats)" in out.read_text()
    from mofusion.data.procedural import TEMPO_GRID

    assert res["training_tempos"] == [[float(b), float(b)] for b in TEMPO_GRID]  # the tiny run's built-in dances
    assert "this checkpoint's training dances (with its parents'): 90, 100, 110, 120, 128, 140 bpm." in out.read_text()
    assert (tmp_path / "logs" / "csv" / "music2dance" / "version_0" / "metrics.csv").exists()
    flat = mb.flat_metrics(res)  # what the loggers get: rows, and each difference with its interval
    d = res["synthetic"]["diffs"]["w=1 minus shuffled, bas_kinematic"]
    assert flat["synthetic/diffs/w=1 minus shuffled, bas_kinematic/ci_low"] == d["ci"][0]
    assert flat["synthetic/model w=1/bas_music"] == rows["model w=1"]["bas_music"]
    import csv

    logged = next(csv.DictReader(open(tmp_path / "logs" / "csv" / "music2dance" / "version_0" / "metrics.csv")))
    assert float(logged["synthetic/diffs/w=1 minus random phase, bas_music/diff"]) == pytest.approx(
        res["synthetic"]["diffs"]["w=1 minus random phase, bas_music"]["diff"])
    js = tmp_path / "m2d2.json"
    out = js.with_suffix(".md")
    assert main(["--ckpt", str(tiny_music_ckpt), "--k", "1", "--guidance", "1", "--steps", "2", "--reference", "3",
                 "--seconds", "3", "--no-real", "--long-seconds", "0", "--boots", "10", "--loggers", "csv",
                 "--synthetic-music", "clicks,band", "--log-dir", str(tmp_path / "logs"), "--out", str(js),
                 "--beat-refine", "--refine-iters", "2", "--best-of", "2"]) == 0
    # --out X.json: the JSON stays at X.json and the table goes beside it, X.md (the asserts below read both)
    assert out.read_text().startswith("## ")
    res = json.loads(js.read_text())  # one group per style, each with its ground truth
    refined = {"unconditioned (w=0), beat-refined", "model w=1, beat-refined", "model w=1, beat-refined, shuffled music",
               "model w=1, beat-refined, random phase"}
    chosen = {f"{r}, best of 2{t}" for r in ("unconditioned (w=0)", "model w=1") for t in ("", ", beat-refined")}
    chosen |= {f"model w=1, best of 2{t}, {c}" for t in ("", ", beat-refined") for c in ("shuffled music", "random phase")}
    assert set(res["synthetic band"]["rows"]) == set(rows) | refined | chosen
    assert res["options"]["best_of"] == 2 and "model w=1, best of 2" not in res["synthetic"]["displacement_cm"]
    assert res["synthetic"]["displacement_cm"]["model w=1, best of 2, beat-refined"] >= 0
    for d in ("w=1, best of 2 minus unconditioned, best of 2, bas_music", "w=1, best of 2 minus unconditioned, bas_music",
              "w=1, best of 2 minus shuffled, bas_kinematic"):
        assert d in res["synthetic"]["diffs"]
    assert res["synthetic band"]["songs"][0].startswith("synthetic_band_")
    assert res["options"]["beat_refine"]["iters"] == 2 and res["synthetic"]["displacement_cm"]["model w=1, beat-refined"] > 0
    assert "w=1, beat-refined minus unconditioned, beat-refined, bas_kinematic" in res["synthetic"]["diffs"]
    assert "| model w=1, beat-refined |" in out.read_text()
    assert "**synthetic band songs**" in out.read_text()
    with pytest.raises(SystemExit, match="valid styles"):
        main(["--ckpt", str(tiny_music_ckpt), "--synthetic-music", "clicks,orchestra", "--out", str(out)])
    with pytest.raises(SystemExit, match="--best-of 0: at least 1"):
        main(["--ckpt", str(tiny_music_ckpt), "--best-of", "0", "--out", str(out)])
    with pytest.raises(SystemExit, match="--mix-only keeps the mixing rows alone: give --mix-ckpt"):
        main(["--ckpt", str(tiny_music_ckpt), "--mix-only", "--out", str(out)])
    ck = str(tiny_music_ckpt)
    with pytest.raises(SystemExit, match="needs --mix-ckpt and --mix-coarse music"):
        main(["--ckpt", ck, "--mix-ckpt", ck, "--mix-music-ckpt", ck, "--out", str(out)])  # the text coarse
    with pytest.raises(SystemExit, match="--mix-music-ckpt .*: no checkpoint file"):
        main(["--ckpt", ck, "--mix-ckpt", ck, "--mix-coarse", "music", "--mix-music-ckpt", str(tmp_path / "x.ckpt")])
    # a rerun logs beside the first run, never over it
    assert (tmp_path / "logs" / "csv" / "music2dance" / "version_0" / "metrics.csv").exists()
    assert (tmp_path / "logs" / "csv" / "music2dance" / "version_1" / "metrics.csv").exists()


def _with_tempos(src, dst, **builtin):
    """A copy of checkpoint ``src`` whose run config says its built-in dances had the tempo options ``builtin``."""
    import torch

    ck = torch.load(src, map_location="cpu", weights_only=False)
    ck["mofusion"]["run_config"]["data"]["sources"]["builtin"].update(builtin)
    torch.save(ck, dst)
    return dst


def test_held_out_tempos_inside_a_checkpoints_training_draws_are_refused(tmp_path, tiny_music_ckpt):
    from benchmarks.music2dance import main
    from mofusion.stages.checkpoint import read_checkpoint

    wide = _with_tempos(tiny_music_ckpt, tmp_path / "wide.ckpt", dance_tempo="uniform",
                        tempo_bands=[[55, 70], [170, 200]])
    assert mb.training_tempos(read_checkpoint(wide).meta) == ((55.0, 70.0), (170.0, 200.0))
    mb.check_held_out_tempos(((55.0, 70.0), (170.0, 200.0)), mb.HELD_OUT_BPM + mb.VAL_BPM, "held-out")  # the gaps
    # a fine-tuning inherits its parent's dances while the parent's file is there
    meta = {"run_config": {"data": {"sources": {}}}, "parent": {"path": str(wide)}}
    assert mb.training_tempos(meta) == ((55.0, 70.0), (170.0, 200.0))
    assert mb.training_tempos(meta, parents=False) == ()
    assert mb.training_tempos({**meta, "parent": {"path": str(tmp_path / "gone.ckpt")}}) == ()
    assert mb.tempos_text(((90.0, 90.0), (170.0, 200.0))) == "90, 170-200 bpm" and mb.tempos_text(()) == "none"
    slow = _with_tempos(tiny_music_ckpt, tmp_path / "slow.ckpt", dance_tempo="uniform", tempo_bands=[[70, 82]])
    with pytest.raises(SystemExit, match=r"--ckpt .*slow.ckpt: held-out tempos 75, 80 bpm lie inside this "
                                         r"checkpoint's training draws \(70-82 bpm\)"):
        main(["--ckpt", str(slow), "--no-real", "--out", str(tmp_path / "m.md")])
    with pytest.raises(SystemExit, match=r"mixing: validation tempos 145 bpm lie inside"):
        main(["--ckpt", str(tiny_music_ckpt), "--no-real", "--mix-ckpt",
              str(_with_tempos(tiny_music_ckpt, tmp_path / "fast.ckpt", tempo_grid=[145.0])),
              "--out", str(tmp_path / "m.md")])
    with pytest.raises(ValueError, match="held-out tempos 75, 80 bpm lie inside"):
        mb.music_benchmark(str(slow), mb.MusicBenchmarkOptions(k=1, steps=2))


def test_a_song_a_checkpoint_trained_on_is_never_a_test_or_validation_song(tmp_path, tiny_music_ckpt):
    """The music_folder source's songs (read from a checkpoint's run config and its parents') against the test
    and validation folders: a copy under another name is refused, naming both files, in the library and by
    the benchmark's command before any sampling; disjoint folders pass; a training folder gone is skipped."""
    import shutil
    import torch

    from benchmarks.music2dance import main
    from mofusion.formats.audio import write_wav

    train, test, val = (tmp_path / n for n in ("train", "test", "val"))
    for d, offset in ((train, 0.1), (test, 0.2), (val, 0.3)):
        d.mkdir()
        write_wav(d / f"{d.name}_song.wav", mb.synthetic_songs((120.0,), (offset,), 3.0, d.name)[0].waveform, 22050)
    ck = torch.load(tiny_music_ckpt, map_location="cpu", weights_only=False)
    ck["mofusion"]["run_config"]["data"]["sources"]["music_folder"] = {"root": str(train)}
    trained = tmp_path / "trained.ckpt"
    torch.save(ck, trained)
    child = {"run_config": {"data": {"sources": {}}}, "parent": {"path": str(trained)}}
    assert mb.training_music_folders(child) == [train] and mb.training_music_folders({"run_config": {}}) == []
    assert (90.0, 140.0) in mb.training_tempos(child)  # its segments' tempo band joins the held-out check
    mb.check_untrained_songs(child, {"test": test, "validation": val, "other": None})
    shutil.copy(test / "test_song.wav", train / "renamed.wav")
    with pytest.raises(ValueError, match=r"ft: training song .*renamed.wav is the test song .*test_song.wav: "
                                         r"no test song may train"):
        mb.check_untrained_songs(child, {"test": test, "validation": val}, "ft")
    with pytest.raises(SystemExit, match=r"--ckpt .*trained.ckpt: training song .*renamed.wav is the test song"):
        main(["--ckpt", str(trained), "--real-root", str(test), "--out", str(tmp_path / "m.md")])
    (train / "renamed.wav").unlink()
    shutil.copy(val / "val_song.wav", train / "v.wav")
    with pytest.raises(SystemExit, match=r"--mix-ckpt .*: training song .*v.wav is the validation song"):
        main(["--ckpt", str(tiny_music_ckpt), "--mix-ckpt", str(trained), "--mix-coarse", "music",
              "--real-root", str(test), "--mix-val-music", str(val), "--out", str(tmp_path / "m.md")])
    shutil.rmtree(train)
    mb.check_untrained_songs(child, {"test": test, "validation": val})


def test_dances_are_as_long_as_their_songs_and_scored_on_the_beats_they_span(tiny_music_ckpt):
    long, short = mb.synthetic_songs((120.0,), (0.05,), 4.0, "t") + mb.synthetic_songs((120.0,), (0.05,), 2.0, "u")
    sampler = mb.DanceSampler(str(tiny_music_ckpt), steps=2, bf16=False)
    out = sampler.generate([long, short, long], 2, seed=0)
    frames = [len(g[0]) for g in out]
    assert frames[0] == frames[2] > frames[1] and abs(frames[1] / 30 - 2.0) < 0.2  # each its own length
    # a dance shorter than the song it is scored against is scored on the beats inside its span only
    gt = mb.ground_truth([short], 1)[0]
    own = mb.score_dances([gt], [short.beats()])
    against_long = mb.score_dances([gt], [long.beats()])  # the same beat grid, twice as long
    assert against_long.bas_music[0] == pytest.approx(own.bas_music[0])
    assert len(mb.beats_within(long.beats(), gt[0])) == len(mb.beats_within(short.beats(), gt[0])) < len(long.beats())


def test_a_sampling_window_puts_long_dances_in_in_painted_windows_and_leaves_the_rest_alone(tiny_music_ckpt):
    song = mb.synthetic_songs((120.0,), (0.05,), 4.0, "t")[0]  # 51 frames at 12.5 fps
    one = mb.DanceSampler(str(tiny_music_ckpt), steps=2, bf16=False)
    windowed = mb.DanceSampler(str(tiny_music_ckpt), steps=2, bf16=False, window=(30, 10))
    calls = []
    real = windowed.module.sample_long

    def spy(num, frames, window, overlap, **kw):
        calls.append((num, frames, window, overlap, kw["music"] is not None))
        return real(num, frames, window, overlap, **kw)

    windowed.module.sample_long = spy
    long_ = windowed.generate([song], 2, seed=0)
    uncond = windowed.generate([song], 2, seed=0, use_music=False)
    assert calls == [(2, 51, 30, 10, True), (2, 51, 30, 10, False)]  # the music rows and the unconditioned one
    plain = one.generate([song], 2, seed=0)
    assert long_[0][0].shape == plain[0][0].shape and not np.allclose(long_[0][0], plain[0][0])
    assert uncond[0][0].shape == plain[0][0].shape
    # a dance no longer than the window is sampled in one, exactly as without a window
    windowed.use_window((60, 10))
    np.testing.assert_array_equal(windowed.generate([song], 2, seed=0)[0][0], plain[0][0])
    # prompted dances stay one window (alternating control has no windowed sampler)
    windowed.use_window((30, 10))
    windowed.generate([song], 1, seed=0, text=["a person walks"])
    assert len(calls) == 2
    assert mb.window_frames(5.0, 2.0, 12.5) == (62, 25) and mb.window_frames(0, 2.0, 12.5) is None
    with pytest.raises(ValueError, match="need 0 < overlap < window"):
        windowed.use_window((20, 20))


def test_shared_songs_are_cropped_and_then_lose_their_silent_ends(tmp_path):
    from mofusion.formats.audio import write_wav

    sr = 22050
    t = np.arange(3 * sr) / sr
    tone = (0.3 * np.sin(2 * np.pi * 330 * t)).astype(np.float32)
    write_wav(tmp_path / "a_loop.wav", np.concatenate([tone, np.zeros(2 * sr, np.float32)]), sr)  # 3 s, 2 s silent
    write_wav(tmp_path / "b_long.wav", np.tile(tone, 8), sr)  # 24 s of sound: cropped from 10 s, nothing trimmed
    (tmp_path / "notes.txt").write_text("not audio")
    kept = {s.name: s for s in mb.shared_songs(tmp_path, 8.0)}
    trimmed = {s.name: s for s in mb.shared_songs(tmp_path, 8.0, trim_db=60.0)}
    assert set(kept) == set(trimmed) == {"a_loop", "b_long"}
    assert kept["a_loop"].seconds == pytest.approx(5.0, abs=1e-3)
    assert abs(trimmed["a_loop"].seconds - 3.0) < 0.1  # the silent tail is gone, the sound kept
    assert kept["b_long"].seconds == trimmed["b_long"].seconds == pytest.approx(8.0, abs=1e-3)
    assert np.array_equal(kept["b_long"].waveform, trimmed["b_long"].waveform)
    assert mb.MusicBenchmarkOptions().real_trim_db == 60.0  # the benchmark's default


class _FirstContent:
    """A recognizer double: every motion is recognised as ``content`` (the bookkeeping under test)."""

    def __init__(self, content):
        self.content = content

    def __call__(self, motions):
        n = len(motions)
        return np.zeros((n, 2)), np.array([self.content] * n), np.array(["normal"] * n)


def test_mixing_rows_bookkeeping_and_the_bars(tiny_music_ckpt):
    sampler = mb.DanceSampler(str(tiny_music_ckpt), steps=2, bf16=False)
    prompts = mb.mixing_prompts(["walk", "run"], ["happy", "sad"])
    assert prompts == [("a person walks happily", "walk"), ("a person runs sadly", "run")]
    songs = mb.synthetic_songs((80.0, 150.0), (0.05,), 3.0, "t")
    res = mb.mixing_rows(sampler, _FirstContent("walk"), prompts, songs, [1.0], boots=20)
    assert res["pairs"] == 4 and set(res["rows"]) == {"text only", "music only", "gamma=1"}
    r = res["rows"]["gamma=1"]
    assert r["content_acc"] == pytest.approx(0.5)  # half the prompts are walks
    assert r["content_of_text_only"] == pytest.approx(1.0)
    assert res["rows"]["music only"]["bas_kinematic_of_music_only"] == pytest.approx(1.0)
    # per song: the row's means are the means of its songs' means (the song-clustered estimate)
    b = r["by_song"]
    assert b["songs"] == [sg.name for sg in songs] and b["pairs"] == [2, 2] and b["shuffled_against"] == b["songs"][::-1]
    for v in ("kinematic", "music"):
        assert np.mean(b[f"bas_{v}"]) == pytest.approx(r[f"bas_{v}"])
        assert np.mean(b[f"bas_{v}_shuffled"]) == pytest.approx(r[f"bas_{v}_shuffled"])
        assert np.mean(np.subtract(b[f"bas_{v}"], b[f"bas_{v}_shuffled"])) == \
            pytest.approx(r[f"matched_minus_shuffled_{v}"]["diff"])
        assert np.mean(np.subtract(b[f"bas_{v}"], b[f"bas_{v}_chance"])) == \
            pytest.approx(r[f"matched_minus_chance_{v}"]["diff"])
        # two songs: the other songs are the next one, so both controls agree
        o, m = r[f"matched_minus_others_{v}"], r[f"matched_minus_shuffled_{v}"]
        assert o["diff"] == pytest.approx(m["diff"]) and o["ci"] == pytest.approx(m["ci"])
        assert [m[j] for j, m in enumerate(b[f"against_{v}"])] == pytest.approx(b[f"bas_{v}"])
    # the music as the coarse signal, the prompt as the fine one: other dances, the same bookkeeping
    flipped = mb.mixing_rows(sampler, _FirstContent("walk"), prompts, songs, [1.0], boots=20, coarse="music")
    assert flipped["coarse"] == "music" and res["coarse"] == "text"
    assert flipped["rows"]["text only"] == res["rows"]["text only"]  # the single signals do not change
    # with the music coarse, gamma = 0 is the music alone and gamma = inf the prompt alone, exactly
    text = prompts[0][:1]
    music_only = sampler.generate(songs[:1], 1, 0)[0][0]
    text_only = sampler.generate(songs[:1], 1, 0, text=text, use_music=False)[0][0]
    assert np.array_equal(sampler.generate(songs[:1], 1, 0, text=text, gamma=0.0, coarse="music")[0][0], music_only)
    assert np.array_equal(sampler.generate(songs[:1], 1, 0, text=text, gamma=float("inf"), coarse="music")[0][0],
                          text_only)
    assert not np.allclose(music_only, text_only)
    with pytest.raises(ValueError, match="coarse='both'"):
        sampler.generate(songs[:1], 1, 0, text=prompts[0][:1], gamma=1.0, coarse="both")
    # beat-refined: the music-only and gamma rows are retimed, text-only (the bars' reference) is not, and a row
    # more shows the retiming alone on the text-only dances
    from mofusion.tasks.beats import BeatRefineConfig

    # one sampling, several variants: each equals its own generate call, the displacements in song order
    cfg = BeatRefineConfig(iters=3)
    two = mb.synthetic_songs((80.0,), (0.05,), 3.0, "t") + mb.synthetic_songs((150.0,), (0.05,), 2.0, "t")
    (plain, refined), (none, disp) = sampler.generate_variants(two, 2, 0, (None, cfg))
    for a, b in ((plain, sampler.generate(two, 2, 0)), (refined, sampler.generate(two, 2, 0, refine=cfg))):
        assert all(np.array_equal(x, y) for ga, gb in zip(a, b) for x, y in zip(ga, gb))
    assert none == [] and len(disp) == 4 and sampler.displacements[-4:] == disp  # the last generate's, the same
    before = len(sampler.displacements)
    ref = mb.mixing_rows(sampler, _FirstContent("walk"), prompts, songs, [1.0], boots=20,
                         refine=BeatRefineConfig(iters=3))
    assert set(ref["rows"]) == {"text only", "music only", "text only, beat-refined", "gamma=1"}
    own = ("content_acc", "bas_kinematic", "bas_music")  # text-only's own scores (its ratios follow music-only)
    assert all(ref["rows"]["text only"][k] == res["rows"]["text only"][k] for k in own)
    assert ref["beat_refine"]["iters"] == 3 and res["beat_refine"] is None
    moved = sampler.displacements[before:]
    # three refined rows of 4 pairs; after 3 Adam steps some are retimed (the others ended no better: as sampled)
    assert len(moved) == 3 * 4 and any(m > 0 for m in moved)
    rows = {"gamma=1": {**r, "content_of_text_only": 0.9, "bas_kinematic_of_music_only": 0.85,
                        "bas_music_of_music_only": 0.9},
            "gamma=2": {**r, "content_of_text_only": 0.6, "bas_kinematic_of_music_only": 1.0,
                        "bas_music_of_music_only": 1.0}}
    assert mb.choose_gamma(rows, [1.0, 2.0]) == 1.0
    good = {**rows["gamma=1"], **{f"{k}_{v}": {"diff": 0.1, "ci": [0.05, 0.2]}
                                  for k in ("minus_text_only", "matched_minus_shuffled") for v in ("kinematic", "music")}}
    assert mb.mixing_passes(good) and not mb.mixing_passes(rows["gamma=2"])
    # each missed bar is named with its value: a share, or an interval that reaches 0
    shy = {**good, "bas_music_of_music_only": 0.79,
           "matched_minus_shuffled_kinematic": {"diff": 0.08, "ci": [-0.076, 0.176]}}
    assert mb.mixing_failures(shy) == ["music BAS 79% of music-only's (bar 80%)",
                                       "kinematic BAS matched above shuffled: +0.080 [-0.076, +0.176]"]
    assert mb.mixing_failures({**good, "content_of_text_only": float("nan")}) == ["content nan% of text-only's (bar 70%)"]
    test = {"rows": {"gamma=1": good, "gamma=2": rows["gamma=2"]}}
    assert mb.judge_mixing(test, 1.0) == ["At gamma = 1 the bars hold."] and test["passes"]
    assert "refined_text_only_passes" not in test
    test["rows"]["text only, beat-refined"] = good  # refined text-only dances that pass as well
    lines = mb.judge_mixing(test, 1.0)
    assert test["refined_text_only_passes"] and "the retiming alone passes them" in lines[1]
    test["rows"]["text only, beat-refined"] = rows["gamma=2"]
    missed = mb.mixing_failures(rows["gamma=2"])
    assert missed[0] == "content 60% of text-only's (bar 70%)" and mb.mixing_failures(good) == []
    assert mb.judge_mixing(test, 2.0) == [f"At gamma = 2 the bars do not all hold; missed: {'; '.join(missed)}.",
                                          "The refined text-only dances miss the same bars."]
    assert not test["passes"] and not test["refined_text_only_passes"]


def test_mix_scores_read_matched_shuffled_and_other_songs_off_one_matrix_by_hand():
    """Three pairs on three songs; ``against[v][i, j]`` is pair i's dance on song j's beats."""
    # four pairs, not in song order: pairs 0 and 3 are song 2's, pair 1 song 0's, pair 2 song 1's
    a = np.array([[0.4, 0.6, 0.7],
                  [0.9, 0.2, 0.5],
                  [0.1, 0.8, 0.3],
                  [0.2, 0.4, 0.9]])
    s = mb.MixScores(np.zeros(4, int), np.array([2, 0, 1, 2]), np.array([True, True, False, False]),
                     {"kinematic": a, "music": a / 2},
                     {"kinematic": np.array([0.5, 0.3, 0.4, 0.7]), "music": np.full(4, 0.2)}, np.array([1, 2, 0]))
    assert s.bas["kinematic"] == pytest.approx([0.7, 0.9, 0.8, 0.9])  # each pair's own song's column
    # the partner of each pair's song (song 2 -> 0, 0 -> 1, 1 -> 2), not of the pair's index
    assert s.bas_shuffled["kinematic"] == pytest.approx([0.4, 0.2, 0.3, 0.2])
    assert s.bas_others["kinematic"] == pytest.approx([0.5, 0.35, 0.2, 0.3])  # the mean of the other columns
    assert s.bas_others["music"] == pytest.approx([0.25, 0.175, 0.1, 0.15])
    b = mb.by_song(s, ["a", "b", "c"])
    assert b["shuffled_against"] == ["b", "c", "a"] and b["content_acc"] == [1.0, 0.0, 0.5] and b["pairs"] == [1, 1, 2]
    assert b["bas_kinematic"] == pytest.approx([0.9, 0.8, 0.8]) and b["bas_kinematic_shuffled"] == pytest.approx(
        [0.2, 0.3, 0.3])
    assert np.allclose(b["against_kinematic"], [a[1], a[2], (a[0] + a[3]) / 2])
    assert b["bas_kinematic_others"] == pytest.approx([0.35, 0.2, 0.4]) and b["bas_kinematic_chance"] == pytest.approx(
        [0.3, 0.4, 0.6])
    md = mb.by_song_markdown({"row": {"by_song": b}}, ["row"])
    assert "| row | a | 1 | 1.00 | 0.900 | 0.200 | 0.350 | 0.300 | 0.450 | 0.100 | 0.175 | 0.200 |" in md
    assert "| b | 0.100 | 0.800 | 0.300 |" in md and "a -> b, b -> c, c -> a" in md


def test_a_dance_is_scored_on_a_shorter_song_only_while_that_song_lasts():
    """Kinematic beats every 0.5 s for 6 s; a song with beats on them that ends at 3 s. Scored without its end,
    the dance's last 3 s of beats meet no music beat (half the kinematic beats score ~0); over the common span
    every beat meets one. The music variant and a song as long as the dance do not change."""
    x = np.zeros((181, 2, 3))  # 6 s at 30 fps: only its length is read here
    kb = np.arange(0.5, 6.0, 0.5)
    song_beats = np.arange(0.5, 3.01, 0.5)
    whole = mb.bas_on(x, song_beats, None, 0.1, kb)
    cut = mb.bas_on(x, song_beats, 3.0, 0.1, kb)
    assert cut["kinematic"] == pytest.approx(1.0)
    assert whole["kinematic"] == pytest.approx(6 / 11, abs=1e-6)  # 6 of the 11 kinematic beats meet a beat
    assert cut["music"] == whole["music"] == pytest.approx(1.0)
    assert mb.bas_on(x, np.arange(0.5, 6.0, 0.5), 6.0, 0.1, kb) == mb.bas_on(x, np.arange(0.5, 6.0, 0.5), None, 0.1, kb)


def test_the_random_phase_chance_of_a_regular_beat_train_by_hand():
    """Kinematic beats every 0.5 s on a 6 s span, music beats every 0.5 s from 0: shifted by s, every kinematic
    beat sits r = s mod 0.5 off the grid, so the kinematic chance is the mean over the 50 shifts of
    exp(-min(r, 0.5 - r)^2 / (2 sigma^2)); matched (no shift) scores 1."""
    x = np.zeros((181, 2, 3))
    kb = np.arange(0.5, 6.0, 0.5)
    beats = np.arange(0.0, 6.01, 0.5)
    r = ((np.arange(50) + 0.5) / 50 * 6.0) % 0.5
    want = np.exp(-np.minimum(r, 0.5 - r) ** 2 / (2 * 0.1 ** 2)).mean()
    got = mb.phase_chance(x, beats, None, 0.1, kb)
    assert got["kinematic"] == pytest.approx(want, abs=1e-9)
    assert 0.45 < want < 0.55  # near the continuous mean, sqrt(2 pi) sigma / 0.5 * erf(...) = 0.495
    assert mb.bas_on(x, beats, None, 0.1, kb)["kinematic"] == pytest.approx(1.0)
    assert 0 < got["music"] < 1
    # the chance is taken over the span both cover: a song that ends at 3 s shifts the beats within 3 s
    short = mb.phase_chance(x, beats[beats <= 3.0], 3.0, 0.1, kb)
    r3 = ((np.arange(50) + 0.5) / 50 * 3.0) % 0.5
    assert short["kinematic"] == pytest.approx(np.exp(-np.minimum(r3, 0.5 - r3) ** 2 / 0.02).mean(), abs=1e-9)


def test_the_mixing_scores_are_the_beat_alignment_of_each_dance_on_each_songs_beats(tiny_music_ckpt):
    """``_score_mix`` against a direct :func:`beat_alignment` call per (dance, song)."""
    from mofusion.metrics.dance import beat_alignment, kinematic_beats

    sampler = mb.DanceSampler(str(tiny_music_ckpt), steps=2, bf16=False)
    # two songs of 3 s and one of 2 s: a 3 s dance on the short song is scored over its 2 s alone
    songs = mb.synthetic_songs((80.0, 150.0), (0.05,), 3.0, "t") + mb.synthetic_songs((120.0,), (0.3,), 2.0, "t")
    dances = [g[0] for g in sampler.generate(songs, 1, 0)]
    pairs = [(0, j) for j in range(len(songs))]
    s = mb._score_mix(dances, pairs, [("a person walks", "walk")], songs, _FirstContent("walk"), 3.0)
    for i, x in enumerate(dances):
        kb = kinematic_beats(x, mb.FPS)
        for j, sg in enumerate(songs):
            for v in ("kinematic", "music"):
                own = kb if (x.shape[0] - 1) / mb.FPS <= sg.seconds + 1e-9 else kb[kb <= sg.seconds + 1e-9]
                want = beat_alignment(own, mb.beats_within(sg.beats(), x), 0.1, v)
                assert s.against[v][i, j] == want
    assert (len(dances[0]) - 1) / mb.FPS > songs[2].seconds  # the cut case is exercised
    for i, x in enumerate(dances):  # each dance's chance at its own song (pair i's song is song i)
        want = mb.phase_chance(x, songs[i].beats(), songs[i].seconds)
        assert s.chance["kinematic"][i] == want["kinematic"] and s.chance["music"][i] == want["music"]
    assert s.content_ok.all()
    with pytest.raises(ValueError, match="at least 2 songs"):
        mb._score_mix(dances[:1], pairs[:1], [("a person walks", "walk")], songs[:1], _FirstContent("walk"), 3.0)


def test_the_fine_steps_guidance_scale_in_the_mixing_rows(tiny_music_ckpt):
    """``fine_guidance``: the gamma rows' prompt steps at their own scale (gamma = inf is the prompt alone at
    that scale, exactly), the single-signal rows unchanged, a row of text-only dances at that scale, and a
    judge line against it."""
    plain = mb.DanceSampler(str(tiny_music_ckpt), steps=2, bf16=False, guidance=2.0)
    fine = mb.DanceSampler(str(tiny_music_ckpt), steps=2, bf16=False, guidance=2.0, fine_guidance=5.0)
    songs = mb.synthetic_songs((80.0, 150.0), (0.05,), 3.0, "t")
    text = ["a person walks happily"]
    at5 = plain.generate(songs[:1], 1, 0, text=text, use_music=False, guidance=5.0)[0][0]
    assert np.array_equal(fine.generate(songs[:1], 1, 0, text=text, gamma=float("inf"), coarse="music")[0][0], at5)
    assert np.array_equal(fine.generate(songs[:1], 1, 0, text=text, gamma=0.0, coarse="music")[0][0],
                          plain.generate(songs[:1], 1, 0)[0][0])  # the music alone keeps the coarse scale
    assert not np.allclose(fine.generate(songs[:1], 1, 0, text=text, gamma=1.0, coarse="music")[0][0],
                           plain.generate(songs[:1], 1, 0, text=text, gamma=1.0, coarse="music")[0][0])
    prompts = mb.mixing_prompts(["walk", "run"], ["happy", "sad"])
    a = mb.mixing_rows(plain, _FirstContent("walk"), prompts, songs, [1.0], boots=20, coarse="music")
    b = mb.mixing_rows(fine, _FirstContent("walk"), prompts, songs, [1.0], boots=20, coarse="music")
    assert set(b["rows"]) == {"text only", "text only, w=5", "music only", "gamma=1"} and "text only, w=5" not in a["rows"]
    assert b["fine_guidance"] == 5.0 and a["fine_guidance"] is None and b["guidance"] == 2.0
    own = ("content_acc", "bas_kinematic", "bas_music")
    for row in ("text only", "music only"):
        assert all(a["rows"][row][k] == b["rows"][row][k] for k in own)
    lines = mb.judge_mixing(b, 1.0)
    assert lines[-1].startswith("The prompt's steps were guided at w = 5: text-only dances at that scale are "
                                "recognised 0.50 of the time, and gamma = 1 keeps 100% of that (at or above")
    assert len(mb.judge_mixing(a, 1.0)) == 1


def test_the_coarse_anchor_in_the_mixing_rows(tiny_music_ckpt, monkeypatch):
    """``coarse_anchor``: the music steps untouched (gamma = 0 is the music alone, exactly), the prompt's steps
    pulled (gamma = 1 changes), the JSON records it, and a shared ``singles`` dict samples the single-signal
    rows once for several settings."""
    plain = mb.DanceSampler(str(tiny_music_ckpt), steps=2, bf16=False, guidance=2.0)
    anchored = mb.DanceSampler(str(tiny_music_ckpt), steps=2, bf16=False, guidance=2.0, coarse_anchor=1.5)
    songs = mb.synthetic_songs((80.0, 150.0), (0.05,), 3.0, "t")
    text = ["a person walks happily"]
    assert np.array_equal(anchored.generate(songs[:1], 1, 0, text=text, gamma=0.0, coarse="music")[0][0],
                          plain.generate(songs[:1], 1, 0)[0][0])
    assert not np.allclose(anchored.generate(songs[:1], 1, 0, text=text, gamma=1.0, coarse="music")[0][0],
                           plain.generate(songs[:1], 1, 0, text=text, gamma=1.0, coarse="music")[0][0])
    calls = []
    real = mb.DanceSampler.generate_variants
    monkeypatch.setattr(mb.DanceSampler, "generate_variants",
                        lambda self, *a, **kw: calls.append(a[6] if len(a) > 6 else kw.get("gamma")) or real(self, *a, **kw))
    prompts, singles, rec = mb.mixing_prompts(["walk", "run"], ["happy", "sad"]), {}, _FirstContent("walk")
    a = mb.mixing_rows(plain, rec, prompts, songs, [4.0], boots=20, coarse="music", singles=singles)
    assert calls == [None, None, 4.0] and a["coarse_anchor"] == 0.0
    plain.coarse_anchor = 1.5
    b = mb.mixing_rows(plain, rec, prompts, songs, [4.0], boots=20, coarse="music", singles=singles)
    assert calls == [None, None, 4.0, 4.0] and b["coarse_anchor"] == 1.5  # the gamma row alone is sampled again
    assert a["rows"]["text only"] == b["rows"]["text only"] and a["rows"]["music only"] == b["rows"]["music only"]


def test_a_text_to_motion_fine_tuning_reads_the_prompts_beside_a_music_expert(tiny_music_ckpt, tmp_path):
    """With a music expert, the prompt model may be a text-to-motion fine-tuning (no music encoder): text-only
    dances are its own, gamma = 0 is the expert's music alone, exactly; without an expert it is refused."""
    from tests.stages.test_merge import _finetune

    t2m = _finetune(tiny_music_ckpt, tmp_path, "t2m")
    mix = mb.DanceSampler(str(t2m), steps=2, bf16=False, guidance=2.0, music_expert=str(tiny_music_ckpt))
    alone = mb.DanceSampler(str(tiny_music_ckpt), steps=2, bf16=False, guidance=2.0)
    assert "music" not in mix.module.encoders
    songs = mb.synthetic_songs((80.0,), (0.05,), 3.0, "t")
    text = ["a person walks happily"]
    assert np.array_equal(mix.generate(songs, 1, 0, text=text, gamma=0.0, coarse="music")[0][0],
                          alone.generate(songs, 1, 0)[0][0])
    assert not np.allclose(mix.generate(songs, 1, 0, text=text, use_music=False)[0][0],
                           alone.generate(songs, 1, 0, text=text, use_music=False)[0][0])
    from mofusion.errors import ConfigError

    with pytest.raises(ConfigError, match="needs a music-trained checkpoint"):
        mb.DanceSampler(str(t2m), steps=2, bf16=False)


def test_best_of_k_keeps_one_of_its_candidates_and_the_plain_rows_the_first(tiny_music_ckpt):
    from mofusion.tasks.beats import select_on_beats

    K, k = 3, 2
    two = mb.synthetic_songs((80.0,), (0.05,), 3.0, "t") + mb.synthetic_songs((150.0,), (0.05,), 2.0, "t")
    one = mb.DanceSampler(str(tiny_music_ckpt), steps=2, bf16=False)
    many = mb.DanceSampler(str(tiny_music_ckpt), steps=2, bf16=False, best_of=K)
    # the candidates are the samples a one-sample sampler draws for k K dances: candidate c of dance j is its j K + c
    every = one.generate(two, k * K, 0)
    (plain, best), _ = many.generate_variants(two, k, 0, (None, None), chosen=(False, True))
    hits = 0
    for i in range(len(two)):
        for j in range(k):
            cands = every[i][j * K:(j + 1) * K]
            assert np.array_equal(plain[i][j], cands[0])
            (c,) = [c for c in range(K) if np.array_equal(best[i][j], cands[c])]
            hits += c != 0
    assert hits > 0  # some dance kept another candidate than its first
    # the kept one has the lowest objective among the candidates' features: the shorter song is sampled first
    # (songs go by length), so the same noise draws it again
    m = many.module
    F, M, n = many._music(two[1:], k * K)
    x = m.sample(k * K, n, steps=2, generator=torch.Generator().manual_seed(0), music=(F, M), guidance=1.0).float()
    sel = select_on_beats(x.reshape(k, K, *x.shape[1:]), m.skeleton, many.fps, [two[1].tracked_beats()] * k)
    for j in range(k):
        assert np.array_equal(best[1][j], every[1][j * K + int(sel.index[j])])
    # without a chosen entry nothing more is sampled: best_of changes no plain row
    assert all(np.array_equal(a, b) for ga, gb in zip(many.generate(two, k, 0), one.generate(two, k, 0))
               for a, b in zip(ga, gb))
    # the mixing: music-only and gamma rows chosen, text-only (the bars' reference) as sampled, and a row more
    prompts = mb.mixing_prompts(["walk", "run"], ["happy", "sad"])
    songs = mb.synthetic_songs((80.0, 150.0), (0.05,), 3.0, "t")
    mix = mb.mixing_rows(many, _FirstContent("walk"), prompts, songs, [1.0], boots=20, best=True)
    assert set(mix["rows"]) == {"text only", "text only, best of 3", "music only", "gamma=1"}
    assert mix["post"] == "best of 3" and mix["best_of"] == 3
    mix["rows"]["gamma=2"] = mix["rows"]["gamma=1"]
    assert mb.judge_mixing(mix, 1.0)[1].startswith("The text-only dances (best of 3)")
    with pytest.raises(ValueError, match="best_of=0"):
        mb.DanceSampler(str(tiny_music_ckpt), best_of=0)
    with pytest.raises(ValueError, match="1 chosen flags for 2 entries"):
        many.generate_variants(two, k, 0, (None, None), chosen=(True,))


def test_the_best_of_k_command_scores_nested_choices_on_validation_songs(tmp_path, tiny_music_ckpt):
    from benchmarks.best_of import main

    out = tmp_path / "bo.md"
    assert main(["--ckpt", str(tiny_music_ckpt), "--best-of", "1,3", "--k", "1", "--seconds", "3", "--steps", "2",
                 "--reference", "3", "--synthetic-music", "clicks", "--tolerance", "0", "--out", str(out)]) == 0
    res = json.loads(out.with_suffix(".json").read_text())
    assert list(res["rows"]) == ["best of 1", "best of 3"]
    assert res["songs"]["clicks"] == [s.name for s in mb.synthetic_songs(mb.VAL_BPM, mb.VAL_OFFSETS, 3.0, "validation")]
    # best of 1 is the plain sampler's first dance of each song: the same BAS as scoring it directly
    sampler = mb.DanceSampler(str(tiny_music_ckpt), steps=2)
    songs = mb.synthetic_songs(mb.VAL_BPM, mb.VAL_OFFSETS, 3.0, "validation")
    first = [[g[0]] for g in sampler.generate(songs, 3, 0)]
    sc = mb.score_dances(first, [np.asarray(s.true_beats) for s in songs])
    assert res["rows"]["best of 1"]["clicks"]["bas_kinematic"] == pytest.approx(float(sc.bas_kinematic.mean()))
    r = res["rows"]
    want = "best of 1" if r["best of 1"]["mean"] >= r["best of 3"]["mean"] else "best of 3"
    assert res["chosen"] == want and "(chosen)" in out.read_text()
    with pytest.raises(SystemExit, match="each at least 1"):
        main(["--ckpt", str(tiny_music_ckpt), "--best-of", "0,2", "--out", str(out)])
    with pytest.raises(SystemExit, match="no checkpoint file"):
        main(["--ckpt", str(tmp_path / "x.ckpt"), "--out", str(out)])


def test_the_dance_guidance_command_chooses_the_smallest_scale_near_the_best_on_validation_songs(tmp_path,
                                                                                                tiny_music_ckpt):
    from benchmarks.dance_guidance import choose_scale, main
    from mofusion.formats.audio import write_wav

    # the rule by hand: the smallest scale within the tolerance of the best mean
    assert choose_scale({1.0: 0.80, 2.5: 0.805, 4.0: 0.70}, 0.01) == 1.0
    assert choose_scale({1.0: 0.80, 2.5: 0.83, 4.0: 0.835}, 0.01) == 2.5
    assert choose_scale({1.0: 0.80, 2.5: 0.83}, 0.0) == 2.5
    assert choose_scale({1.0: float("nan"), 2.5: 0.83}, 0.01) == 2.5
    with pytest.raises(ValueError, match="no scale has a mean BAS"):
        choose_scale({1.0: float("nan")}, 0.01)
    val, test = tmp_path / "val", tmp_path / "test"
    for d, bpm in ((val, 120.0), (test, 100.0)):
        d.mkdir()
        write_wav(d / f"{d.name}.wav", mb.synthetic_songs((bpm,), (0.3,), 3.0, d.name)[0].waveform, 22050)
    out = tmp_path / "dg.md"
    assert main(["--ckpt", str(tiny_music_ckpt), "--guidance", "2,1", "--k", "1", "--seconds", "3", "--steps", "2",
                 "--reference", "3", "--synthetic-music", "clicks", "--val-music", str(val), "--real-root", str(test),
                 "--out", str(out)]) == 0
    def strict(c):
        raise AssertionError(f"not JSON: {c}")

    res = json.loads(out.with_suffix(".json").read_text(), parse_constant=strict)
    assert list(res["rows"]) == ["1", "2"] and res["songs"]["validation real"] == ["val"]
    assert res["rows"]["1"]["validation real"]["fid_k"] is None  # one dance: no FID, written as null
    assert res["songs"]["validation clicks"] == [s.name for s in mb.synthetic_songs(mb.VAL_BPM, mb.VAL_OFFSETS, 3.0,
                                                                                     "validation")]
    # w = 1's clicks row is the plain sampler's dances scored on the true beats
    songs = mb.synthetic_songs(mb.VAL_BPM, mb.VAL_OFFSETS, 3.0, "validation")
    true = [np.asarray(s.true_beats) for s in songs]
    d1 = mb.DanceSampler(str(tiny_music_ckpt), steps=2).generate(songs, 1, 0)
    assert res["rows"]["1"]["validation clicks"]["bas_kinematic"] == pytest.approx(
        float(mb.score_dances(d1, true).bas_kinematic.mean()))
    # and w = 2's is sampled at w = 2: dances that differ from w = 1's
    d2 = mb.DanceSampler(str(tiny_music_ckpt), guidance=2.0, steps=2).generate(songs, 1, 0)
    assert not np.allclose(d1[0][0], d2[0][0])
    assert res["rows"]["2"]["validation clicks"]["bas_music"] == pytest.approx(
        float(mb.score_dances(d2, true).bas_music.mean()))
    for r in res["rows"].values():
        parts = [r[g][v] for g in ("validation clicks", "validation real") for v in ("bas_kinematic", "bas_music")]
        assert r["mean"] == pytest.approx(float(np.mean(parts)))
    assert res["chosen"] == choose_scale({float(w): r["mean"] for w, r in res["rows"].items()}, 0.01)
    assert f"| {res['chosen']:g} (chosen) |" in out.read_text()
    for bad, msg in ((["--guidance", "0,1"], "each scale a finite number above 0"),
                     (["--guidance", "a"], "give numbers"),
                     (["--val-music", str(val), "--real-root", str(val)], "the test songs' own folder"),
                     (["--val-music", str(tmp_path / "none")], "no such folder"),
                     (["--val-music", str(val), "--real-root", str(tmp_path / "none")], "--real-root .*: no such folder"),
                     (["--tolerance", "-0.1"], "--tolerance -0.1: give a margin of at least 0"),
                     (["--reference", "1"], "--reference 1: at least 2")):
        with pytest.raises(SystemExit, match=msg):
            main(["--ckpt", str(tiny_music_ckpt), "--k", "1", "--seconds", "3", "--steps", "2", *bad, "--out", str(out)])


def test_the_beat_refinement_sweep_command_chooses_on_validation_songs(tmp_path, tiny_music_ckpt):
    from benchmarks.beat_refine import main

    out = tmp_path / "br.md"
    assert main(["--ckpt", str(tiny_music_ckpt), "--rate-weights", "0.001", "--smooth-weights", "0.003,0.03",
                 "--margins", "0.05", "--iters", "2",
                 "--k", "1", "--seconds", "3", "--steps", "2", "--reference", "3", "--synthetic-music", "clicks",
                 "--out", str(out)]) == 0
    res = json.loads(out.with_suffix(".json").read_text())
    assert list(res["rows"]) == ["as sampled", "rate 0.001, smooth 0.003, margin 0.05", "rate 0.001, smooth 0.03, margin 0.05"]
    assert res["songs"] == [s.name for s in mb.synthetic_songs(mb.VAL_BPM, mb.VAL_OFFSETS, 3.0, "validation")]
    assert res["chosen"] in res["settings"] and res["chosen_config"]["iters"] == 2
    fid0 = res["rows"]["as sampled"]["fid_k"]
    kept = [n for n in res["settings"] if res["rows"][n]["fid_k"] <= fid0] or list(res["settings"])
    best = max(kept, key=lambda n: res["rows"][n]["bas_kinematic"] + res["rows"][n]["bas_music"])
    assert res["chosen"] == best and f"| {best} (chosen) |" in out.read_text()
    with pytest.raises(SystemExit, match="no checkpoint file"):
        main(["--ckpt", str(tmp_path / "none.ckpt")])


def test_the_dance_window_command_chooses_on_validation_songs(tmp_path, tiny_music_ckpt):
    from benchmarks.dance_window import main, per_second

    out = tmp_path / "dw.md"
    assert main(["--ckpt", str(tiny_music_ckpt), "--windows", "0,1.6", "--overlap", "0.4", "--seeds", "0",
                 "--k", "1", "--seconds", "3", "--steps", "2", "--synthetic-music", "clicks", "--out", str(out)]) == 0
    res = json.loads(out.with_suffix(".json").read_text())
    assert list(res["rows"]) == ["one window", "1.6 s windows, 0.4 s overlap"]
    for r in res["rows"].values():
        assert r["mean"] == pytest.approx((r["clicks"]["bas_kinematic"] + r["clicks"]["bas_music"]) / 2)
    assert res["chosen"] == max(res["rows"], key=lambda n: res["rows"][n]["mean"])
    assert f"| **{res['chosen']}** |" in out.read_text()
    with pytest.raises(SystemExit, match="need 0 < overlap < window"):
        main(["--ckpt", str(tiny_music_ckpt), "--windows", "0.4", "--overlap", "0.4", "--out", str(out)])
    # each kinematic beat lands in its second: ground-truth dances score near 1 in every second they span
    song = mb.synthetic_songs((120.0,), (0.3,), 4.0, "t")[0]
    by_s = per_second(mb.ground_truth([song], 2), [song.beats()])
    assert sorted(by_s) == [0, 1, 2, 3] and min(by_s.values()) > 0.9


def test_the_accent_correction_study_fixes_a_doubled_click_track_and_keeps_a_right_one(tmp_path):
    from benchmarks.beat_tracker import (accent_candidates, accent_corrected, column_beats, low_band_onsets, main,
                                         strength_at)
    from mofusion.metrics.dance import beat_alignment

    (slow,) = mb.synthetic_songs([75.0], [0.05], 6.0, "t", "clicks")
    # librosa alone, from its own tempo estimate, tracks the eighths (150 bpm); the shipped column does not
    tracked, env = column_beats(slow, None, "tracker"), low_band_onsets(slow)
    assert np.median(np.diff(slow.tracked_beats())) == pytest.approx(0.8, abs=0.05)
    assert np.median(np.diff(tracked)) == pytest.approx(0.4, abs=0.04)
    beats, which, ratio = accent_corrected(tracked, env, slow.seconds, 0.3)
    assert which.startswith("every other") and ratio > 1.3 and np.median(np.diff(beats)) == pytest.approx(0.8, abs=0.05)
    assert beat_alignment(beats, slow.true_beats, 0.1, "kinematic") > 0.85 > beat_alignment(tracked, slow.true_beats, 0.1, "kinematic")
    assert accent_corrected(tracked, env, slow.seconds, ratio)[1] == "as tracked"  # not strictly stronger: kept
    # by hand: strength is the mean of the envelope's maximum within one frame of each beat
    e = np.zeros(30)
    e[[3, 9]], e[10] = 1.0, 3.0
    assert strength_at(e, np.array([3 / 30, 9 / 30, 5.0])) == pytest.approx(2.0)  # 1 at frame 3, 3 near frame 9
    c = accent_candidates(np.array([0.5, 1.0, 1.5, 2.0]), 2.2)
    assert np.allclose(c["off-beat shift"], [0.75, 1.25, 1.75]) and np.allclose(c["every other (odd)"], [1.0, 2.0])
    out = tmp_path / "bt.md"
    assert main(["--deltas", "0.3", "--seconds", "3", "--music-dir", str(tmp_path / "none"), "--out", str(out)]) == 0
    res = json.loads(out.with_suffix(".json").read_text())
    assert set(res["synthetic"]) == {"validation clicks", "validation band", "held-out clicks", "held-out band"}
    assert set(res["synthetic"]["held-out clicks"]) == {"librosa", "known tempo", "known tempo, low-band phase", "0.3"}
    assert res["real"] == {}


def test_the_mixing_command_chooses_the_fine_steps_scale_with_gamma_on_validation(tmp_path, tiny_music_ckpt):
    """``--mix-fine-guidance 2.5,5``: each scale's validation rows, the (scale, gamma) of the largest margin, and
    test at that scale alone; one scale: no choice. Needs Bandai-Namco for the evaluator."""
    from benchmarks.music2dance import main
    from tests.conftest import shared_path

    shared_path("bandai-namco", "dataset-2")
    ck, out = str(tiny_music_ckpt), tmp_path / "mix.md"
    common = ["--ckpt", ck, "--mix-ckpt", ck, "--mix-coarse", "music", "--mix-only", "--no-real", "--seconds", "3",
              "--steps", "2", "--gammas", "1,4", "--mix-limit", "2", "--classifier-steps", "3", "--boots", "5",
              "--long-seconds", "0", "--out", str(out)]
    assert main([*common, "--mix-guidance", "2.5", "--mix-fine-guidance", "2.5,5"]) == 0
    mix = json.loads(out.with_suffix(".json").read_text())["mixing"]
    flat = mb.flat_metrics({"mixing": mix})  # the mixing rows reach the loggers too
    assert flat["mixing/test/gamma=1/content_acc"] == mix["test"]["rows"]["gamma=1"]["content_acc"]
    assert flat["mixing/test/gamma=4/matched_minus_chance_kinematic/ci_low"] == \
        mix["test"]["rows"]["gamma=4"]["matched_minus_chance_kinematic"]["ci"][0]
    by = mix["validation_by_fine_guidance"]
    assert set(by) == {"2.5", "5"} and "text only, w=5" in by["5"]["rows"] and "text only, w=2.5" not in by["2.5"]["rows"]
    margins = {(w, g): mb.mixing_margin(by[w]["rows"][f"gamma={g:g}"]) for w in by for g in (1.0, 4.0)}
    w, g = max(margins, key=margins.get)  # the first of equal margins, as the command's rule
    assert mix["test"]["fine_guidance"] == float(w) and mix["test"]["chosen_gamma"] == g
    assert mix["validation"] == by[w]
    md = out.read_text()
    assert "; 5 at the text steps):" in md and f"and {float(w):g} at the text steps chosen on validation" in md
    with pytest.raises(SystemExit, match="give distinct finite scales"):
        main([*common, "--mix-fine-guidance", "5,5"])
    with pytest.raises(SystemExit, match="give distinct finite scales"):
        main([*common, "--mix-fine-guidance", "inf"])
    with pytest.raises(SystemExit, match="give --mix-ckpt"):
        main(["--ckpt", ck, "--mix-fine-guidance", "5", "--out", str(out)])
    # the coarse anchor as a list: chosen with gamma on validation, the single-signal rows sampled once
    assert main([*common, "--mix-coarse-anchor", "0,1", "--mix-test-every"]) == 0
    mix = json.loads(out.with_suffix(".json").read_text())["mixing"]
    by = mix["validation_by_setting"]
    # --mix-test-every: every setting tested after the chosen one, whose test it leaves as it is
    tb = mix["test_by_setting"]
    assert set(tb) == set(by) and mix["test"] in tb.values()
    assert tb["fine_guidance=none, coarse_anchor=0"]["rows"]["music only"] == \
        tb["fine_guidance=none, coarse_anchor=1"]["rows"]["music only"]
    agree = mix["agreement"]
    assert len(agree["cells"]) == 4 and 1 <= agree["chosen_test_rank"] <= 4
    assert "Test at every setting" in out.read_text() and "Spearman rank correlation" in out.read_text()
    assert "Test per song. Two diagnostics beside the shuffled control" in out.read_text()
    assert "gamma=1: kinematic BAS, the dance's song (row)" in out.read_text() or \
        "gamma=4: kinematic BAS, the dance's song (row)" in out.read_text()
    assert set(by) == {"fine_guidance=none, coarse_anchor=0", "fine_guidance=none, coarse_anchor=1"}
    a0, a1 = (by[f"fine_guidance=none, coarse_anchor={a}"] for a in (0, 1))
    assert a0["rows"]["music only"] == a1["rows"]["music only"] and a0["rows"]["text only"] == a1["rows"]["text only"]
    margins = {(a, g): mb.mixing_margin(by[f"fine_guidance=none, coarse_anchor={a}"]["rows"][f"gamma={g:g}"])
               for a in (0, 1) for g in (1.0, 4.0)}
    a, g = max(margins, key=margins.get)
    assert mix["test"]["coarse_anchor"] == float(a) and mix["test"]["chosen_gamma"] == g
    assert "validation_by_fine_guidance" not in mix and "; anchor 1):" in out.read_text()
    with pytest.raises(SystemExit, match="give distinct finite weights"):
        main([*common, "--mix-coarse-anchor", "1,1"])
    with pytest.raises(SystemExit, match="give --mix-ckpt"):
        main(["--ckpt", ck, "--mix-coarse-anchor", "1", "--out", str(out)])


def test_the_mixing_command_chooses_on_a_folder_of_real_validation_songs(tmp_path, tiny_music_ckpt):
    """``--mix-val-music DIR``: its songs, read as the real test songs are, make the validation rows in place of
    the synthetic ones; a folder that is the test folder, or holds a test song under another name, is refused."""
    import shutil

    import soundfile

    from benchmarks.music2dance import main
    from tests.conftest import shared_path

    shared_path("bandai-namco", "dataset-2")
    val, test = tmp_path / "val", tmp_path / "test"
    val.mkdir()
    test.mkdir()
    songs = mb.synthetic_songs((100.0, 130.0, 110.0, 125.0), (0.3,), 3.0, "t")
    for s, d in zip(songs, ("val/b_song.wav", "val/a_song.flac", "test/c_song.wav", "test/d_song.ogg")):
        soundfile.write(tmp_path / d, s.waveform, s.sr)
    (val / "notes.txt").write_text("not audio")
    ck, out = str(tiny_music_ckpt), tmp_path / "mix.md"
    common = ["--ckpt", ck, "--mix-ckpt", ck, "--mix-coarse", "music", "--mix-only", "--real-root", str(test),
              "--seconds", "3", "--steps", "2", "--gammas", "1,4", "--mix-limit", "2", "--classifier-steps", "3",
              "--boots", "5", "--long-seconds", "0", "--out", str(out)]
    assert main([*common, "--mix-val-music", str(val)]) == 0
    mix = json.loads(out.with_suffix(".json").read_text())["mixing"]
    assert mix["validation"]["songs"] == ["a_song", "b_song"] and mix["test"]["songs"] == ["c_song", "d_song"]
    assert mix["validation_music"] == str(val) and mix["validation"]["pairs"] == 4
    assert f"Validation (2 songs of {val}):" in out.read_text() and mix["test_seed"] == 0
    assert mix["real_beats"] == "trimmed" and "scored on the beat column the model reads" in out.read_text()
    # another test seed: validation (and so the choice) as before, the test dances others
    assert main([*common, "--mix-val-music", str(val), "--mix-test-seed", "5"]) == 0
    seeded = json.loads(out.with_suffix(".json").read_text())["mixing"]
    assert seeded["validation"] == mix["validation"] and seeded["test_seed"] == 5
    assert seeded["test"]["rows"]["music only"]["bas_kinematic"] != mix["test"]["rows"]["music only"]["bas_kinematic"]
    assert "Test (sampling seed 5):" in out.read_text()
    # the diagnostic scoring reaches the validation and test songs: the same dances, other beats
    assert main([*common, "--mix-val-music", str(val), "--real-beats", "untrimmed"]) == 0
    untrimmed = json.loads(out.with_suffix(".json").read_text())["mixing"]
    assert untrimmed["real_beats"] == "untrimmed" and "without its end trim." in out.read_text()
    # the validation songs' features are those of the files, cropped as the test songs are
    (a,) = [s for s in mb.shared_songs(val, 3.0, group="validation") if s.name == "a_song"]
    assert a.group == "validation" and np.allclose(a.waveform, songs[1].waveform, atol=1e-4)
    for bad, match in ((test, "the test songs' own folder"), (tmp_path / "none", "no such folder")):
        with pytest.raises(SystemExit, match=match):
            main([*common, "--mix-val-music", str(bad)])
    shutil.copy(test / "c_song.wav", val / "renamed.wav")
    with pytest.raises(SystemExit, match="renamed.wav is the test song .*c_song.wav"):
        main([*common, "--mix-val-music", str(val)])
    (val / "renamed.wav").write_bytes(b"RIFF not a wave file")
    with pytest.raises(SystemExit, match="renamed.wav: cannot read audio"):
        main([*common, "--mix-val-music", str(val)])
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(SystemExit, match="no audio files"):
        main([*common, "--mix-val-music", str(empty)])
    with pytest.raises(SystemExit, match="give --mix-ckpt"):
        main(["--ckpt", ck, "--mix-val-music", str(val), "--out", str(out)])


def test_validation_and_test_margins_are_ranked_against_each_other_by_hand():
    """``margin_agreement``: each cell's two margins, Spearman's rho over the cells (by hand: ranks 1, 2, 3, 4
    against 2, 1, 3, 4 give 1 - 6 * 2 / (4 * 15) = 0.8), the best test cell and the chosen cell's test rank."""
    def rows(*cells):  # content share; both BAS shares equal
        return {"rows": {f"gamma={g:g}": {"content_of_text_only": c, "bas_kinematic_of_music_only": 1.0,
                                          "bas_music_of_music_only": 1.0} for g, c in cells}}

    val = {"a": rows((1, 0.1), (2, 0.2)), "b": rows((1, 0.3), (2, 0.4))}
    test = {"a": rows((1, 0.2), (2, 0.1)), "b": rows((1, 0.3), (2, 0.35))}
    agree = mb.margin_agreement(val, test, (1.0, 2.0))
    assert [c["validation_margin"] for c in agree["cells"]] == pytest.approx([x / 0.7 for x in (0.1, 0.2, 0.3, 0.4)])
    assert agree["spearman"] == pytest.approx(0.8)
    assert agree["test_best"] == {"setting": "b", "gamma": 2.0, "test_margin": pytest.approx(0.35 / 0.7)}
    assert agree["chosen"] == {"setting": "b", "gamma": 2.0}
    assert agree["chosen_test_rank"] == 1  # validation's pick, (b, 2), is test's best too
    test["b"] = rows((1, 0.3), (2, 0.05))
    agree = mb.margin_agreement(val, test, (1.0, 2.0))
    assert agree["chosen_test_rank"] == 4 and agree["test_best"]["setting"] == "b" and agree["test_best"]["gamma"] == 1
    assert mb.margin_agreement(val, {"a": val["a"]}, (1.0, 2.0))["spearman"] is None  # two cells: undefined


def test_the_agreement_command_ranks_one_runs_validation_against_another_runs_test(tmp_path, capsys):
    """``benchmarks/mixing_agreement.py``: the cells of two runs' JSONs, ranked as ``margin_agreement`` ranks
    them (rho 0.8 by hand, as above); runs of other settings or gammas, and a JSON without the section, are
    refused by name."""
    from benchmarks.mixing_agreement import main

    def rows(*cells):
        return {"rows": {"music only": {}, **{f"gamma={g:g}": {"content_of_text_only": c,
                                                               "bas_kinematic_of_music_only": 1.0,
                                                               "bas_music_of_music_only": 1.0} for g, c in cells}}}

    def write(name, key, by):
        (tmp_path / name).write_text(json.dumps({"mixing": {key: by}}))
        return str(tmp_path / name)

    val = write("val.json", "validation_by_setting", {"a": rows((1, 0.1), (2, 0.2)), "b": rows((1, 0.3), (2, 0.4))})
    test = write("test.json", "test_by_setting", {"a": rows((1, 0.2), (2, 0.1)), "b": rows((1, 0.3), (2, 0.35))})
    out = tmp_path / "agree.md"
    assert main(["--validation", val, "--test", test, "--out", str(out)]) == 0
    md = out.read_text()
    assert "over 4 cells: +0.80" in md and "validation's choice, b, gamma 2, ranks 1 of 4" in md
    assert "| **b** | 2 | 0.57 | 0.50 |" in md and md.strip() in capsys.readouterr().out
    other = write("other.json", "test_by_setting", {"a": rows((1, 0.2), (2, 0.1))})
    with pytest.raises(SystemExit, match="settings differ"):
        main(["--validation", val, "--test", other])
    other = write("other.json", "test_by_setting", {"a": rows((1, 0.2), (4, 0.1)), "b": rows((1, 0.3), (4, 0.35))})
    with pytest.raises(SystemExit, match="gammas differ"):
        main(["--validation", val, "--test", other])
    with pytest.raises(SystemExit, match="val.json: no mixing.test_by_setting .*--mix-test-every"):
        main(["--validation", val, "--test", val])
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(SystemExit, match="bad.json: not JSON"):
        main(["--validation", str(tmp_path / "bad.json"), "--test", test])


def test_the_phase_null_command_finds_no_bias_without_edges_and_one_with_them(tmp_path, monkeypatch, capsys):
    """``benchmarks/phase_null.py``: music-blind beat trains score ~0 over random phase; kept off the window's
    ends, they score above it on a song whose first beat is late (its first 0.8 s has none to meet)."""
    from benchmarks.phase_null import main, simulated_bias

    late = mb.synthetic_songs((75.0,), (0.8,), 4.0, "t")[0]
    free = simulated_bias(late, 0.0, 100, np.random.default_rng(0))
    kept = simulated_bias(late, 0.17, 100, np.random.default_rng(0))
    assert abs(free) < 0.015 and kept > free + 0.015
    monkeypatch.setenv("MOFUSION_SHARED_DATA", str(tmp_path))  # no shared songs: the synthetic ones
    assert main(["--trains", "5", "--edges", "0,0.17", "--seconds", "3"]) == 0
    out = capsys.readouterr().out
    assert "8 songs (held-out synthetic clicks)" in out and "| 0 |" in out and "| 0.17 |" in out
    with pytest.raises(SystemExit, match="--edges 'x'"):
        main(["--edges", "x"])
    with pytest.raises(SystemExit, match="no such folder"):
        main(["--songs", str(tmp_path / "none")])


def test_real_songs_are_scored_on_the_beats_librosa_trims_off_a_crop(tmp_path):
    """A dance that stops on every click of a recording scores near 1 on the untrimmed beats, and loses the
    stops of its fade-out on the beat column the model reads (``trimmed``, the default), from which librosa's
    end trim drops those quiet clicks; the options carry the choice to the songs."""
    from mofusion.formats.audio import write_wav
    from mofusion.metrics.dance import kinematic_beats
    from tests.formats.test_music import SR as sr, click_track

    bpm, offset, seconds = 120.0, 0.2, 6.0  # clicks on frames, so each stop is one minimum
    y, clicks = click_track(bpm, seconds, offset)
    y = y * np.where(np.arange(y.size) / sr > 4.6, 0.1, 1.0).astype(np.float32)  # a fade-out
    write_wav(tmp_path / "clicks.wav", y, sr)
    (untrimmed,) = mb.shared_songs(tmp_path, seconds, 0.0, reference_beats="untrimmed")
    (trimmed,) = mb.shared_songs(tmp_path, seconds, 0.0)
    assert trimmed.reference_beats == mb.MusicBenchmarkOptions().real_beats == "trimmed"
    np.testing.assert_array_equal(trimmed.beats(), trimmed.tracked_beats())
    np.testing.assert_array_equal(untrimmed.tracked_beats(), trimmed.tracked_beats())
    assert len(untrimmed.beats()) == len(clicks) >= len(trimmed.beats()) + 3  # the fade-out kept
    # a body travelling with speed sin^2(pi u), u in beats since the first click: it stops on every click
    f = np.arange(int(seconds * mb.FPS) + 1) / mb.FPS
    u = (f - offset) * bpm / 60.0
    x = np.zeros((len(f), 3, 3))
    x[..., 2] += (0.5 * u - np.sin(2 * np.pi * u) / (4 * np.pi))[:, None]
    kb = kinematic_beats(x, mb.FPS)
    assert len(kb) >= len(clicks) - 1 and np.abs(kb[:, None] - clicks[None]).min(1).max() <= 1.5 / mb.FPS
    on_untrimmed, on_trimmed = mb.bas_on(x, untrimmed.beats()), mb.bas_on(x, trimmed.beats())
    assert on_untrimmed["kinematic"] > 0.9 and on_untrimmed["music"] > 0.9
    assert on_trimmed["kinematic"] < on_untrimmed["kinematic"] - 0.2  # the end stops meet no beat
    for real_beats in mb.REFERENCE_BEATS:  # the benchmark's songs take the options' choice
        opts = mb.MusicBenchmarkOptions(real_root=str(tmp_path), real_start=0.0, seconds=seconds, real_beats=real_beats)
        assert mb.benchmark_songs(opts)["real"][0].reference_beats == real_beats
    for beats, said in (("untrimmed", "scored on librosa's beats without its end trim:"),
                        ("trimmed", "scored on the beat column the model reads (librosa's, end-trimmed):")):
        res = {"options": {"k": 1, "seconds": 6.0, "window_s": None, "real_beats": beats},
               "real": {"songs": ["clicks"], "rows": {}, "diffs": {}}}
        assert said in mb.markdown(res)  # the table says which beats its real songs were scored on
    with pytest.raises(ValueError, match="reference_beats='column'"):
        mb.Song("a", "real", y, sr, reference_beats="column")
    with pytest.raises(ValueError, match="real_beats='column'"):
        mb.MusicBenchmarkOptions(real_beats="column")
