"""Music-to-dance fine-tuning end to end on CPU: the same conditional body as text-to-motion, the music
encoder handed off from the pretraining and trained on, generation from the stage."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from mofusion.cli.main import main
from mofusion.stages.checkpoint import file_sha256, load_stage, read_checkpoint
from tests.stages.test_pretrain import TINY


def test_music2dance_finetunes_hands_off_the_encoder_and_generates(tmp_path, capsys, tiny_music_ckpt,
                                                                  tiny_text_ckpt):
    common = [f"data.cache_dir={tmp_path / 'cache'}", f"run.out_dir={tmp_path / 'runs'}", "trainer.accelerator=cpu",
              "trainer.enable_progress_bar=false", "trainer.precision=32-true", "run.plot=false", "logger=none"]
    args = ["experiment=finetune_music2dance", f"init_from={tiny_music_ckpt}", *TINY, *common,
            "data.builtin.num_clips=20", "data.min_frames=16", "data.max_frames=32", "trainer.val_check_interval=3",
            "run.name=m2d"]
    assert main(["finetune", *args, "trainer.max_steps=3"]) == 0
    run = tmp_path / "runs" / "m2d"
    ck = read_checkpoint(run / "checkpoints" / "last.ckpt", expect="finetune_music2dance")
    assert ck.meta["parent"]["sha256"] == file_sha256(tiny_music_ckpt)
    m = load_stage(run / "checkpoints" / "last.ckpt", expect="finetune_music2dance")
    pre = load_stage(tiny_music_ckpt, expect="pretrain")
    # the encoder's statistics are handed off unchanged; its projection trained on
    assert torch.equal(m.encoder.mean, pre.encoders["music"].mean) and torch.equal(m.encoder.std, pre.encoders["music"].std)
    assert not torch.equal(m.encoder.proj.weight, pre.encoders["music"].proj.weight)
    assert set(m.encoders) == {"music"}
    # the shipped experiment gains the frame-aligned path (zero-initialised, trained here); off, there is none
    fp = m.backbone.denoiser.frame_proj
    assert fp is not None and float(fp.weight.abs().max()) > 0
    assert "frame_proj.weight" not in pre.backbone.denoiser.state_dict()
    assert main(["finetune", *args, "trainer.max_steps=2", "music2dance.frame_cond=false", "music2dance.window_norm=true",
                 "music2dance.group_drop=0.5", "music2dance.beat_phase=true", "music2dance.beat_loss=0.5",
                 "run.name=m2d_plain"]) == 0
    mp = load_stage(tmp_path / "runs" / "m2d_plain" / "checkpoints" / "last.ckpt", expect="finetune_music2dance")
    assert mp.backbone.denoiser.frame_proj is None
    assert mp.encoder.window_norm and not m.encoder.window_norm  # the option is kept with the checkpoint
    assert mp.task.group_drop == 0.5 and m.task.group_drop == 0.0
    # beat_phase: the pretraining lacks the phase projection, the hand-off adds it, the checkpoint keeps it
    assert m.encoder.phase_proj is None and mp.encoder.phase_proj is not None and mp.task.beat_phase
    assert "phase_proj.weight" not in pre.encoders["music"].state_dict()
    # the augmentation blanks whole groups in about group_drop of the windows, drawn from the step's generator
    from mofusion.data.batch import Conditions, MotionBatch
    from mofusion.formats.music import BEATS
    from mofusion.nn.encoders.music import BLANK_GROUPS

    feats = torch.randn(400, 6, 35, generator=torch.Generator().manual_seed(3))
    batch = MotionBatch(torch.zeros(400, 6, mp.backbone.feature_dim), torch.ones(400, 6, dtype=torch.bool),
                        "canonical", 12.5, Conditions(music_features=feats))
    out = mp.augment(batch, torch.Generator().manual_seed(0)).conditions.music_features
    blanked = torch.stack([(out[:, :, sl] == mp.encoder.mean[sl]).all(-1).all(-1) for _, sl in BLANK_GROUPS], 1)
    kept = torch.tensor([torch.equal(out[b, :, sl], feats[b, :, sl]) for b in range(400) for _, sl in BLANK_GROUPS])
    assert torch.equal(kept.view(400, -1), ~blanked)  # each group of each window is either blanked or untouched
    assert abs(float(blanked.float().mean()) - 0.5) < 0.06 and torch.equal(out[..., BEATS], feats[..., BEATS])
    assert torch.equal(mp.augment(batch, torch.Generator().manual_seed(0)).conditions.music_features, out)
    assert m.augment(batch, torch.Generator().manual_seed(0)) is batch  # group_drop 0: nothing drawn or changed
    assert main(["finetune", *args, "trainer.max_steps=1", "music2dance.group_drop=1.0", "run.name=bad_p"]) == 2
    assert "music2dance.group_drop=1.0: a probability in [0, 1)" in capsys.readouterr().err
    # beat_loss: the refinement's hinge on the denormalised x0 prediction, over the windows whose music is kept
    from mofusion.tasks.beats import beat_hinge

    assert mp.task.beat_loss == 0.5 and mp.auxiliary_weight("beat_hinge") == 0.5 and m.task.beat_loss == 0.0
    beats = torch.zeros(4, 30, 35)
    beats[:, ::6, BEATS] = 1.0  # a beat every 6 frames (125 bpm at 12.5 fps)
    bb = MotionBatch(torch.zeros(4, 30, mp.backbone.feature_dim), torch.ones(4, 30, dtype=torch.bool), "canonical",
                     12.5, Conditions(music_features=beats))
    pred = torch.randn(4, 30, mp.backbone.feature_dim, generator=torch.Generator().manual_seed(1), requires_grad=True)
    keep = torch.tensor([True, False, True, True])
    aux = mp.auxiliary_losses(bb, pred, torch.ones(4, dtype=torch.long), keep)
    h = beat_hinge(mp.backbone.denormalize(pred), mp.skeleton, 12.5, beats[..., BEATS] > 0.5, cfg=mp.beat_cfg,
                   root_relative=True)
    assert set(aux) == {"beat_hinge"} and torch.allclose(aux["beat_hinge"], h[keep].mean())
    aux["beat_hinge"].backward()
    assert float(pred.grad[1].abs().max()) == 0 and float(pred.grad[0].abs().max()) > 0  # a dropped song: no term
    assert m.auxiliary_losses(bb, pred, torch.ones(4, dtype=torch.long), keep) == {}
    assert main(["finetune", *args, "trainer.max_steps=1", "music2dance.beat_loss=-1", "run.name=bad_b"]) == 2
    assert "music2dance.beat_loss=-1" in capsys.readouterr().err
    assert main(["finetune", *args, "trainer.max_steps=1", "music2dance.beat_phase_ends=none", "run.name=bad_e"]) == 2
    assert "music2dance.beat_phase_ends='none': give one of carry, rest" in capsys.readouterr().err
    # generation from the fine-tuned stage, read back by joint name
    from mofusion.formats.audio import write_wav
    from mofusion.skeleton import canonical_skeleton
    from tests.bvh_oracle import world_by_name
    from tests.formats.test_music import click_track

    song = tmp_path / "song.wav"
    write_wav(song, click_track(120.0, 2.0, 0.1)[0], 22050)
    out = tmp_path / "dance"
    assert main(["generate", "--ckpt", str(run / "checkpoints" / "last.ckpt"), "--music", str(song), "--num", "1",
                 "--steps", "2", "--out", str(out), "--no-progress", "--render"]) == 0
    (b,) = sorted(out.glob("*.bvh"))
    from tests.viz.test_render import _decoded_sound

    assert _decoded_sound(b.with_suffix(".mp4")).size > 0  # the dance's video plays its song
    z, seen = np.load(b.with_suffix(".npz")), world_by_name(b)
    from mofusion.formats.music import MusicFeatureOptions, load_music_features

    assert z["positions"].shape[0] == load_music_features(song, MusicFeatureOptions(fps=12.5)).shape[0]  # the whole song
    # the clip keeps its song and the song's beats (the 30 fps tracker's, over the clip): on the clicks, within a frame
    from mofusion.formats.music import beat_times

    assert str(z["music"]) == str(song)
    beats = beat_times(load_music_features(song, MusicFeatureOptions(fps=30.0)), 30.0)
    assert np.array_equal(z["music_beats"], beats[beats <= (z["positions"].shape[0] - 1) / 12.5 + 1e-9])
    clicks = click_track(120.0, 2.0, 0.1)[1]
    assert len(z["music_beats"]) >= 2 and all(np.abs(clicks - b).min() <= 1 / 30 + 1e-9 for b in z["music_beats"])
    assert max(np.abs(seen[n] - z["positions"][:, k]).max() for k, n in enumerate(canonical_skeleton().joint_names)) < 1e-4
    said = capsys.readouterr().out
    assert ", guidance 1, 2 steps)" in said and float(z["guidance"]) == 1.0  # the dance's default
    assert f"(with {song})" in said
    # retimed onto the song's beats: the file read back by joint name holds the retimed clip, the warp is saved
    out_r = tmp_path / "dance_refined"
    assert main(["generate", "--ckpt", str(run / "checkpoints" / "last.ckpt"), "--music", str(song), "--num", "1",
                 "--steps", "2", "--out", str(out_r), "--no-progress", "--beat-refine"]) == 0
    assert "beat refinement: 1 clips retimed onto" in capsys.readouterr().out
    (br,) = sorted(out_r.glob("*.bvh"))
    zr, seen_r = np.load(br.with_suffix(".npz")), world_by_name(br)
    names = canonical_skeleton().joint_names
    assert max(np.abs(seen_r[n] - zr["positions"][:, k]).max() for k, n in enumerate(names)) < 1e-4
    bt = zr["beat_time"]
    assert bt[0] == 0 and abs(bt[-1] - (len(bt) - 1)) < 1e-5 and bool((np.diff(bt) > 0).all())
    assert np.abs(zr["positions"] - z["positions"]).max() > 1e-4  # the same sample (seed 0), retimed
    assert main(["generate", "--ckpt", str(run / "checkpoints" / "last.ckpt"), "--text", "a person dances",
                 "--out", str(out_r), "--beat-refine"]) == 2
    assert "--beat-refine retimes the dance onto a song's beats: give --music SONG" in capsys.readouterr().err
    # the best of 3 samples on the song's beats: the kept clip is one of the candidates (seed 0 draws them again as
    # --num 3), its file read back by joint name; the candidates' objectives are saved
    out_b, out_3 = tmp_path / "dance_best", tmp_path / "dance_three"
    for o, extra in ((out_b, ["--best-of", "3"]), (out_3, ["--num", "3"])):
        assert main(["generate", "--ckpt", str(run / "checkpoints" / "last.ckpt"), "--music", str(song), "--steps", "2",
                     "--out", str(o), "--no-progress", "--window-seconds", "0", *extra]) == 0
    assert "best of 3: each clip the candidate whose pauses lie best" in capsys.readouterr().out
    (bb,) = sorted(out_b.glob("*.bvh"))
    zb, seen_b = np.load(bb.with_suffix(".npz")), world_by_name(bb)
    assert max(np.abs(seen_b[n] - zb["positions"][:, k]).max() for k, n in enumerate(names)) < 1e-4
    c = int(zb["beat_chosen"])
    assert zb["beat_choice"].shape == (3,) and zb["beat_choice"][c] == zb["beat_choice"].min()
    three = [np.load(f)["positions"] for f in sorted(out_3.glob("*.npz"))]
    assert np.allclose(zb["positions"], three[c], atol=1e-5)
    for bad, msg in ((["--text", "a person dances", "--best-of", "2"], "--best-of chooses among samples by a song's beats"),
                     (["--music", str(song), "--best-of", "0"], "--best-of 0: at least 1 sample a clip")):
        assert main(["generate", "--ckpt", str(run / "checkpoints" / "last.ckpt"), *bad, "--out", str(out_b)]) == 2
        assert msg in capsys.readouterr().err
    # a known tempo starts the song's beat tracker there (and is its own cache entry); it needs a song
    capsys.readouterr()
    assert main(["generate", "--ckpt", str(run / "checkpoints" / "last.ckpt"), "--music", str(song), "--num", "1",
                 "--out", str(tmp_path / "dance_bpm"), "--no-progress", "--bpm", "120"]) == 0
    assert len(list((tmp_path / "dance_bpm").glob("*.bvh"))) == 1
    from mofusion.tasks.long import DANCE_STEPS

    assert f", guidance 1, {DANCE_STEPS} steps)" in capsys.readouterr().out  # a dance's default steps, not 50
    for bad, msg in ((["--music", str(song), "--bpm", "0"], "--bpm 0: give the song's tempo"),
                     (["--text", "a person dances", "--bpm", "120"], "--bpm is the tempo of --music: give --music too")):
        assert main(["generate", "--ckpt", str(run / "checkpoints" / "last.ckpt"), *bad, "--out", str(out_r)]) == 2
        assert msg in capsys.readouterr().err
    # a song longer than the dance window goes in in-painted windows by default (tasks/long.py), or in one
    long_song = tmp_path / "long.wav"
    write_wav(long_song, click_track(120.0, 7.0, 0.1)[0], 22050)
    ckpt = str(run / "checkpoints" / "last.ckpt")
    for extra, windowed in (([], True), (["--window-seconds", "0"], False)):
        d = tmp_path / f"long_{windowed}"
        assert main(["generate", "--ckpt", ckpt, "--music", str(long_song), "--num", "1", "--steps", "2",
                     "--out", str(d), "--no-progress", *extra]) == 0
        said = capsys.readouterr().out
        assert ("in 5 s windows overlapping by 2 s" in said) == windowed, said
        (lb,) = sorted(d.glob("*.bvh"))
        zl, seen_l = np.load(lb.with_suffix(".npz")), world_by_name(lb)
        assert zl["positions"].shape[0] == load_music_features(long_song, MusicFeatureOptions(fps=12.5)).shape[0]
        assert max(np.abs(seen_l[n] - zl["positions"][:, k]).max() for k, n in enumerate(names)) < 1e-4
    assert main(["generate", "--ckpt", ckpt, "--music", str(long_song), "--window-seconds", "-1", "--out", str(d)]) == 2
    assert "--window-seconds -1: give a length in seconds, or 0 for one window" in capsys.readouterr().err
    # a backbone pretrained without music gets a one-line error
    assert main(["finetune", *args[:1], f"init_from={tiny_text_ckpt}", *args[2:], "run.name=bad",
                 "trainer.max_steps=1"]) == 2
    assert "pretrained without music" in capsys.readouterr().err
    assert main(["finetune", *args, "data.builtin.kinds=[walk]", "run.name=nomusic", "trainer.max_steps=1"]) == 2
    assert "needs clips with music" in capsys.readouterr().err


def test_the_music_row_fine_tunes_once_and_benchmarks(tmp_path, capsys, monkeypatch, tiny_music_ckpt):
    import json

    common = [f"data.cache_dir={tmp_path / 'cache'}", f"run.out_dir={tmp_path / 'runs'}", "trainer.accelerator=cpu",
              "trainer.enable_progress_bar=false", "trainer.precision=32-true", "run.plot=false", "logger=csv"]
    args = ["row", "experiment=row_music2dance", f"init_from={tiny_music_ckpt}", *TINY, *common,
            "data.builtin.num_clips=20", "data.min_frames=16", "data.max_frames=32", "trainer.max_steps=2",
            "trainer.val_check_interval=2", "pipeline.samples=1", "pipeline.guidance=[1.0]", "pipeline.sample_steps=2"]
    assert main(args) == 0
    bench = tmp_path / "runs" / "row_music2dance_bench"
    res = json.loads((bench / "results.json").read_text())
    assert "model w=1" in res["synthetic"]["rows"] and (bench / "table.md").exists()
    assert (bench / "csv").exists() or any(bench.rglob("metrics.csv"))
    capsys.readouterr()
    # the finished fine-tuning is reused; pipeline.beat_refine adds the retimed rows (2 Adam steps here)
    import functools

    import mofusion.tasks.beats as beats

    monkeypatch.setattr(beats, "BeatRefineConfig", functools.partial(beats.BeatRefineConfig, iters=2))
    assert main([*args, "pipeline.beat_refine=true", "pipeline.best_of=2"]) == 0
    assert "fine-tuning: reusing" in capsys.readouterr().out
    res = json.loads((bench / "results.json").read_text())
    assert {"model w=1, beat-refined", "model w=1, best of 2"} <= set(res["synthetic"]["rows"])
    assert res["options"]["beat_refine"]["iters"] == 2 and res["options"]["best_of"] == 2
    assert main([*args, "pipeline.best_of=0"]) == 2
    assert "pipeline.best_of=0: at least 1 sample a dance" in capsys.readouterr().err
    assert main(["row", "experiment=row_text2motion", f"init_from={tiny_music_ckpt}", "data=builtin", *common]) == 2
    assert "Bandai-Namco split" in capsys.readouterr().err


@pytest.mark.parametrize("experiment", ["finetune_music2dance_real", "finetune_music2dance_real_rest"])
def test_the_real_music_recipe_trains_on_a_folder_of_songs_beside_the_built_in_dances(tmp_path, monkeypatch,
                                                                                        tiny_music_ckpt, experiment):
    """finetune_music2dance_real, two steps: its corpus holds the folder's song segments (music read from the
    song's file at each segment's start) and the built-in dances, and the checkpoint names the folder, so
    the music benchmark can refuse its songs as test songs. finetune_music2dance_real_rest: each segment
    carries its own audio, and the checkpoint's encoder keeps the phase unknown outside the beats."""
    from mofusion.data import procedural
    from mofusion.evaluation.music_benchmark import training_music_folders
    from mofusion.formats.audio import write_wav

    monkeypatch.setenv("MOFUSION_MUSIC_CACHE", str(tmp_path / "music_cache"))
    songs = tmp_path / "songs"
    songs.mkdir()
    write_wav(songs / "clicks.wav", procedural.synth_beats(16.0, 126.0, 0.25)[0], procedural.AUDIO_SR)
    args = [f"experiment={experiment}", f"init_from={tiny_music_ckpt}", *TINY,
            f"data.cache_dir={tmp_path / 'cache'}", f"run.out_dir={tmp_path / 'runs'}", "trainer.precision=32-true",
            "run.plot=false", "logger=none", "data.builtin.num_clips=20", "data.min_frames=16", "data.max_frames=32",
            f"data.music_folder.root={songs}", "trainer.max_steps=2", "trainer.val_check_interval=2", "run.name=real"]
    assert main(["finetune", *args]) == 0
    ck = read_checkpoint(tmp_path / "runs" / "real" / "checkpoints" / "last.ckpt", expect="finetune_music2dance")
    assert set(ck.meta["run_config"]["data"]["sources"]) == {"builtin", "music_folder"}
    assert training_music_folders(ck.meta) == [songs]
    index = next((tmp_path / "cache").glob("music_folder-*/index.json"))
    summary = json.loads(index.read_text())["summary"]
    assert summary["clips"] == 2 and summary["skipped"] == 0  # starts 2 and 6 s: 6-10 s each, within 16 s
    music = {c["labels"]["music"] for c in json.loads(index.read_text())["clips"]}
    module = load_stage(tmp_path / "runs" / "real" / "checkpoints" / "last.ckpt", expect="finetune_music2dance")
    if experiment.endswith("_rest"):  # each segment its own recording, the phase unknown outside the beats
        assert len(music) == 2 and all(m.startswith("audio/") for m in music)
        assert module.encoder.phase_ends == "rest" and module.task.beat_phase_ends == "rest"
    else:  # the song's file, shared
        assert music == {str(songs.absolute() / "clicks.wav")} and module.encoder.phase_ends == "carry"
    # the far-music reference is the fine-tuning's own music (its corpus, songs and dances), the standardisation
    # the pretraining's
    from dataclasses import replace

    from mofusion.data.datamodule import MotionDataModule
    from mofusion.run.config import compose
    from mofusion.run.pretrain import music_statistics_frames

    cfg = compose(args, stage="finetune_inbetween")
    dm = MotionDataModule(replace(cfg.data, music_features=True))
    dm.open()
    frames = music_statistics_frames(dm)
    pre = load_stage(tiny_music_ckpt, expect="pretrain").encoders["music"]
    assert torch.allclose(module.encoder.far_mean, frames.mean(0)) and torch.equal(module.encoder.mean, pre.mean)
    assert torch.allclose(module.encoder.far_std, frames.std(0).clamp_min(0.1)) and torch.equal(module.encoder.std, pre.std)
