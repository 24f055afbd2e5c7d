"""Every source on real shared data or on a fixture in the real format."""

from __future__ import annotations

import json
import os
import pickle

import numpy as np
import pytest
import torch

from mofusion.data.config import source_config
from mofusion.data.source import DataError, source_class, source_names
from mofusion.data import procedural
from mofusion.formats.mmm import Z_UP_TO_Y_UP
from mofusion.geometry import matrix_to_axis_angle
from mofusion.skeleton.canonical import SMPL_PELVIS_REST
from tests.conftest import shared_path, write_lafan1_like


def _source(name, **opts):
    return source_class(name)(source_config(name, opts))


def test_registry_names_match_modules_and_yaml():
    from mofusion.data.config import conf_dir

    names = source_names()
    assert set(names) == {"aistpp", "amass", "bandai", "builtin", "bvh_folder", "kit", "lafan1", "music_folder"}
    for n in names:
        assert source_class(n).name == n
        assert (conf_dir() / "data" / f"{n}.yaml").exists()
        source_config(n)  # every shipped YAML merges onto its schema
    with pytest.raises(DataError, match="unknown data source 'nope'; valid"):
        source_class("nope")


@pytest.mark.shared_data
def test_bandai_labels_and_sentences():
    root = shared_path("bandai-namco")
    src = _source("bandai", root=str(root))
    items = src.items()
    assert len(items) == 594
    it = next(i for i in items if i.id == "dataset-2_wave-left-hand_elderly_003")
    clip = src.load(it)
    assert clip.texts == ("a person waves the left hand in an elderly way",)
    assert clip.labels == {"content": "wave-left-hand", "style": "elderly", "take": "003"}
    it = next(i for i in items if i.id == "dataset-1_walk_happy_001")
    assert src.load(it).texts == ("a person walks happily",)
    assert clip.motion.fps == pytest.approx(30.0) and clip.motion.skeleton.unit == pytest.approx(0.01)


def test_bandai_factored_sentences():
    from mofusion.data.sources.bandai import sentences

    assert sentences("walk", "elderly", "full") == ("a person walks in an elderly way",)
    assert sentences("walk", "elderly", "factored") == (
        "a person walks in an elderly way", "a person walks", "a person moves in an elderly way")
    assert sentences("walk", "normal", "factored") == ("a person walks",)  # no style to factor out
    assert sentences("walk", "elderly", "styled") == ("a person walks in an elderly way", "a person moves in an elderly way")
    assert sentences("walk", "normal", "styled") == ("a person walks",)
    with pytest.raises(DataError, match="sentences='both'"):
        sentences("walk", "happy", "both")


def test_bandai_phrased_sentences_and_the_prompts_of_each_mode():
    from mofusion.data.sources.bandai import prompt, sentences
    from mofusion.nn.encoders.text import phrases

    assert sentences("walk", "elderly", "phrased") == ("a person walks | in an elderly way",)
    assert phrases(sentences("wave-left-hand", "happy", "phrased")[0]) == ["a person waves the left hand", "happily"]
    assert sentences("walk", "normal", "phrased") == ("a person walks",)  # the neutral style: one phrase
    assert prompt(None, "elderly", "phrased") == "a person moves | in an elderly way"  # contrast's style alone
    for mode in ("full", "factored", "styled"):  # the other modes prompt with the whole sentence, their first
        assert prompt("run", "sad", mode) == sentences("run", "sad", mode)[0] == "a person runs sadly"
    with pytest.raises(DataError, match="sentences='both'.*phrased"):
        prompt("walk", "happy", "both")


@pytest.mark.shared_data
def test_bvh_folder_on_shared_cmu():
    root = shared_path("cmu-xia")
    src = _source("bvh_folder", root=str(root))
    items = src.items()
    assert len([i for i in items if i.id.startswith("xia_test/")]) == 9
    clip = src.load(next(i for i in items if i.id.startswith("xia_test/")))
    assert clip.motion.fps == pytest.approx(120.0) and clip.motion.skeleton.num_joints == 31


def test_bvh_folder_sidecars_and_csv(tmp_path):
    write_lafan1_like(tmp_path / "a" / "one.bvh", seed=1)
    write_lafan1_like(tmp_path / "two.bvh", seed=2)
    write_lafan1_like(tmp_path / "three.bvh", seed=3)
    (tmp_path / "a" / "one.txt").write_text("a person hops\na person jumps on one leg\n")
    (tmp_path / "two.json").write_text(json.dumps({"text": "a person spins", "labels": {"style": "happy"}, "take": 2}))
    (tmp_path / "labels.csv").write_text("file,text,style\nthree.bvh,a person sits down,tired\nthree,a person rests,\n")
    src = _source("bvh_folder", root=str(tmp_path), labels_csv="labels.csv")
    clips = {i.id: src.load(i) for i in src.items()}
    assert set(clips) == {"a/one", "two", "three"}
    assert clips["a/one"].texts == ("a person hops", "a person jumps on one leg")
    assert clips["two"].texts == ("a person spins",) and clips["two"].labels == {"style": "happy", "take": "2"}
    assert clips["three"].texts == ("a person sits down",) and clips["three"].labels == {"style": "tired"}
    (tmp_path / "bad.csv").write_text("name,sentence\nx,y\n")
    with pytest.raises(DataError, match="bad.csv.*'file' and 'text'"):
        _source("bvh_folder", root=str(tmp_path), labels_csv="bad.csv").items()


def test_missing_and_empty_folders_name_the_path(tmp_path):
    with pytest.raises(DataError, match=f"{tmp_path / 'nowhere'} does not exist; expected a folder of .bvh"):
        _source("bvh_folder", root=str(tmp_path / "nowhere")).items()
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="no .bvh files under .*empty"):
        _source("bvh_folder", root=str(tmp_path / "empty")).items()
    with pytest.raises(DataError, match="bandai: data folder .* does not exist; expected dataset-1/data"):
        _source("bandai", root=str(tmp_path / "nowhere")).items()


def test_lafan1_split_by_subject(tmp_path):
    for s in range(1, 6):
        write_lafan1_like(tmp_path / f"walk{s}_subject{s}.bvh", seed=s)
    write_lafan1_like(tmp_path / "aiming2_subject5.bvh", seed=9)
    src = _source("lafan1", root=str(tmp_path))
    clips = [src.load(i) for i in src.items()]
    split = {c.id: c.split for c in clips}
    assert split == {"walk1_subject1": "train", "walk2_subject2": "train", "walk3_subject3": "train",
                     "walk4_subject4": "train", "walk5_subject5": "test", "aiming2_subject5": "test"}
    assert clips[0].labels["action"] in ("walk", "aiming") and clips[0].motion.skeleton.unit == pytest.approx(0.01)
    (tmp_path / "oddname.bvh").write_bytes((tmp_path / "walk1_subject1.bvh").read_bytes())
    with pytest.raises(DataError, match="oddname.bvh: LaFAN1 names are"):
        src.load(next(i for i in src.items() if i.id == "oddname"))


@pytest.mark.shared_data
def test_kit_reads_real_mmm_and_annotations():
    shared_path("kit-ml", "mmm-sample")
    src = _source("kit")
    items = src.items()
    assert [i.id for i in items] == ["00001"]
    clip = src.load(items[0])
    assert clip.texts[0] == "A person is walking forwards."
    assert clip.split == "train"  # 00001 is in splits/train.txt
    assert clip.keys == ("amass:KIT/4/WalkingStraightForward01_poses",)
    assert clip.motion.num_frames == 378 and clip.motion.fps == pytest.approx(100.0)


def _canonical_clip(kind="walk", seed=0):
    return procedural.generate(procedural.clip_spec(procedural.KINDS.index(kind), seed), 30.0).motion


def _amass_arrays(motion):
    """SMPL parameters (Z up) of a canonical motion: the inverse of the documented conversion."""
    C = torch.as_tensor(Z_UP_TO_Y_UP)
    R = motion.rotations.clone()
    R[:, 0] = C.T @ R[:, 0]
    poses = matrix_to_axis_angle(R).reshape(motion.num_frames, -1).numpy()
    trans = (motion.translations[:, 0] @ C).numpy() - SMPL_PELVIS_REST
    return np.concatenate([poses, np.zeros((motion.num_frames, 156 - 66))], 1), trans


def test_amass_fixture_round_trips_through_fk(tmp_path):
    m = _canonical_clip("walk")
    poses, trans = _amass_arrays(m)
    path = tmp_path / "KIT" / "4" / "WalkingStraightForward01_poses.npz"
    path.parent.mkdir(parents=True)
    np.savez(path, poses=poses, trans=trans, mocap_framerate=np.array(30.0), betas=np.zeros(16), gender="neutral")
    np.savez(tmp_path / "KIT" / "4" / "shape.npz", betas=np.zeros(16))
    src = _source("amass", root=str(tmp_path))
    items = src.items()
    assert [i.id for i in items] == ["KIT/4/WalkingStraightForward01_poses"]  # shape.npz is not a clip
    clip = src.load(items[0])
    assert clip.keys == ("amass:KIT/4/WalkingStraightForward01_poses",)
    assert torch.allclose(clip.motion.positions(), m.positions(), atol=1e-6)
    np.savez(tmp_path / "broken.npz", poses=poses)
    with pytest.raises(DataError, match="broken.npz: missing keys \\['trans', 'mocap_framerate'\\]"):
        src.load(next(i for i in src.items() if i.id == "broken"))


def test_amass_zero_pose_stands_up_in_y_up(tmp_path):
    """An independent check of the axes: AMASS's Z-up world holds a standing body as root_orient = Rx(+90 deg)
    of SMPL's Y-up body frame; ours must then be upright (head above pelvis, feet below) and face +Z's image."""
    N = 3
    poses = np.zeros((N, 156))
    poses[:, 0] = np.pi / 2  # axis-angle (pi/2, 0, 0)
    np.savez(tmp_path / "stand.npz", poses=poses, trans=np.zeros((N, 3)), mocap_framerate=np.array(60.0))
    clip = _source("amass", root=str(tmp_path)).load(_source("amass", root=str(tmp_path)).items()[0])
    P = clip.motion.positions()[0].numpy()
    names = clip.motion.skeleton.joint_names
    head, pelvis, ankle = P[names.index("head")], P[names.index("pelvis")], P[names.index("L_ankle")]
    assert head[1] - pelvis[1] > 0.4 and pelvis[1] - ankle[1] > 0.7
    assert np.allclose(P[:, [0, 2]].std(0), P[:, [0, 2]].std(0))  # finite
    # SMPL faces +Z in its body frame; Rx(90) maps it to -Y in AMASS's world, which is -(-Z) = +Z... in ours:
    # (x, y, z)_zup -> (x, z, -y): AMASS -Y becomes our +Z
    fwd = clip.motion.skeleton.forward(clip.motion.positions())[0].numpy()
    assert fwd[2] > 0.9


@pytest.mark.shared_data
def test_aistpp_fixture_with_real_music(tmp_path):
    music = shared_path("music", "Kevin_MacLeod_-_Vibe_Ace.ogg")
    m = _canonical_clip("dance")
    poses, trans_zup = _amass_arrays(m)
    # AIST++ is Y up, in centimetre-like units divided by smpl_scaling
    trans = m.translations[:, 0].numpy() - SMPL_PELVIS_REST
    R = m.rotations
    poses = matrix_to_axis_angle(R).reshape(m.num_frames, -1).numpy()
    scale = 93.5
    (tmp_path / "motions").mkdir()
    (tmp_path / "wav").mkdir()
    with open(tmp_path / "motions" / "gBR_sBM_cAll_d04_mBR0_ch01.pkl", "wb") as f:
        pickle.dump({"smpl_poses": poses, "smpl_trans": trans * scale, "smpl_scaling": np.array([scale])}, f)
    os.symlink(music, tmp_path / "wav" / "mBR0.ogg")
    src = _source("aistpp", root=str(tmp_path), fps=30.0)
    clip = src.load(src.items()[0])
    assert clip.music == str(tmp_path / "wav" / "mBR0.ogg") and clip.labels["music"] == "mBR0"
    assert clip.music_bpm == 80.0  # the music name's tempo, where its beat tracker starts
    assert torch.allclose(clip.motion.positions(), m.positions(), atol=1e-6)
    with open(tmp_path / "motions" / "gBR_sBM_cAll_d04_mXX9_ch02.pkl", "wb") as f:
        pickle.dump({"smpl_poses": poses, "smpl_trans": trans, "smpl_scaling": np.array([1.0])}, f)
    with pytest.raises(DataError, match="no music mXX9"):
        src.load(next(i for i in src.items() if "mXX9" in i.id))


def test_aistpp_music_names_give_their_tempo_as_the_reference_extraction_reads_it():
    """AIST++'s ``_get_tempo``: nine genres at 80 + 10 d bpm, house at 110 + 5 d; anything else is unknown."""
    from mofusion.data.sources.aistpp import music_tempo

    assert [music_tempo(m) for m in ("mBR0", "mBR9", "mPO3", "mJB5", "mHO0", "mHO5")] == [80, 170, 110, 130, 110, 135]
    assert music_tempo("mXX9") is None and music_tempo("mBR") is None and music_tempo("mBRx") is None


def test_builtin_source_is_deterministic_and_split():
    src = _source("builtin", num_clips=40)
    items = src.items()
    assert len(items) == 40 and items[3].id == f"{procedural.KINDS[3]}_00003"
    a, b = src.load(items[5]), src.load(items[5])
    assert torch.equal(a.motion.rotations, b.motion.rotations) and a.texts == b.texts
    splits = [src.load(i).split for i in items[:2 * len(procedural.KINDS)]]
    assert splits == ["test"] * len(procedural.KINDS) + ["val"] * len(procedural.KINDS)
    with pytest.raises(DataError, match="unknown kinds \\['moonwalk'\\]"):
        _source("builtin", kinds=["walk", "moonwalk"]).items()


def test_builtin_dances_carry_the_chosen_music():
    i = procedural.KINDS.index("dance")
    clicks_src = _source("builtin", num_clips=20)
    clicks = clicks_src.load(clicks_src.items()[i])
    band_src = _source("builtin", num_clips=20, music="band")
    band = band_src.load(band_src.items()[i])
    assert torch.equal(band.motion.rotations, clicks.motion.rotations) and band.music_sr == clicks.music_sr
    assert band.music_waveform.shape == clicks.music_waveform.shape
    assert not np.allclose(band.music_waveform, clicks.music_waveform)
    with pytest.raises(DataError, match="music='orchestra'"):
        _source("builtin", music="orchestra").items()
    mixed_src = _source("builtin", num_clips=280, music="mixed")
    dances = {procedural.music_of("mixed", it.data.index): it for it in mixed_src.items() if it.data.kind == "dance"}
    assert set(dances) == set(procedural.MUSIC_STYLES)  # both styles among the corpus's 20 dances
    for style, it in dances.items():  # each dance carries the music of its drawn style
        want = _source("builtin", num_clips=280, music=style).load(it)
        assert np.array_equal(mixed_src.load(it).music_waveform, want.music_waveform)
    uni = _source("builtin", num_clips=20, dance_tempo="uniform").items()[i].data
    assert uni.params["bpm"] not in procedural.TEMPO_GRID
    with pytest.raises(DataError, match="dance_tempo='free'"):
        _source("builtin", dance_tempo="free").items()
    wide = _source("builtin", num_clips=20, dance_tempo="uniform", tempo_bands=[[55, 70], [170, 200]])
    assert wide.tempo_draws() == ((55.0, 70.0), (170.0, 200.0))
    assert not 70 < wide.items()[i].data.params["bpm"] < 170
    assert _source("builtin").tempo_draws() == tuple((float(b), float(b)) for b in procedural.TEMPO_GRID)
    # each tempo option belongs to one mode; setting the other mode's is refused, not ignored
    with pytest.raises(DataError, match="tempo_bands is read by dance_tempo=uniform"):
        _source("builtin", tempo_bands=[[55, 70]]).items()
    with pytest.raises(DataError, match="tempo_grid is read by dance_tempo=grid"):
        _source("builtin", dance_tempo="uniform", tempo_grid=[60.0]).items()
    with pytest.raises(DataError, match=r"builtin: tempo_bands\[0\] = \[70.0, 60.0\]"):
        _source("builtin", dance_tempo="uniform", tempo_bands=[[70, 60]]).items()
    with pytest.raises(DataError, match="tempo_grid=\\[\\]"):
        _source("builtin", tempo_grid=[]).items()


def test_music_folder_segment_beats_are_the_segments_own(tmp_path, monkeypatch):
    """``beats="segment"``: each clip carries its segment's audio (the song's samples there, at the built-in
    rate, frame 0 at its start), its dance's beats are those librosa tracks in that audio alone, and the dance
    rests after the last of them where the clicks stop; under ``beats="song"`` the same segment's dance goes
    on bouncing there. A bad ``beats`` names itself."""
    from mofusion.formats.audio import read_audio, write_wav
    from mofusion.formats.music import MusicFeatureOptions, beat_times, music_features

    monkeypatch.setenv("MOFUSION_MUSIC_CACHE", str(tmp_path / "cache"))
    songs = tmp_path / "songs"
    songs.mkdir()
    wave, _ = procedural.synth_beats(21.0, 120.0, 0.3)
    wave[int(12.0 * procedural.AUDIO_SR):] = 0.0  # the clicks stop at 12 s
    write_wav(songs / "stops.wav", wave, procedural.AUDIO_SR)
    own = _source("music_folder", root=str(songs), seconds=[8.0, 8.0], hop=5.0, beats="segment")
    item = next(i for i in own.items() if i.data.start == 7.0)  # 7-15 s: the clicks stop 5 s in
    clip = own.load(item)
    y = read_audio(songs / "stops.wav", procedural.AUDIO_SR)[0]
    a = int(7.0 * procedural.AUDIO_SR)
    assert clip.music is None and clip.music_offset == 0.0 and clip.music_sr == procedural.AUDIO_SR
    assert np.array_equal(clip.music_waveform, y[a: a + 8 * procedural.AUDIO_SR])
    beats = np.array([float(b) for b in clip.labels["beats"].split()])
    tracked = beat_times(music_features(clip.music_waveform, procedural.AUDIO_SR, MusicFeatureOptions(fps=30.0),
                                        name="segment"), 30.0)
    assert np.allclose(beats, tracked, atol=1e-4) and beats[-1] < 5.0 + 1 / 30 and len(beats) >= 8
    R = clip.motion.rotations.numpy()
    t = np.arange(R.shape[0]) / clip.motion.fps
    rest = t > beats[-1] + 0.25 + 1e-9
    assert rest.sum() > 60 and np.abs(R[rest] - R[rest][:1]).max() < 1e-6
    song = _source("music_folder", root=str(songs), seconds=[8.0, 8.0], hop=5.0).load(item).motion.rotations.numpy()
    assert np.abs(song[rest] - song[rest][:1]).max() > 0.1
    with pytest.raises(DataError, match="beats='bar': give one of song, segment"):
        _source("music_folder", root=str(songs), beats="bar").items()


def test_music_folder_dances_on_each_songs_tracked_beats(tmp_path, monkeypatch):
    """Segments of each song, danced on librosa's beats of the song there: the deepest bounces sit within a
    frame of them, the music is the song's file from the segment's start, every clip trains; a song too
    quiet to track is skipped with its reason, a file that is not audio names itself, and a song's dances
    do not change when another song joins the folder."""
    from mofusion.formats.audio import write_wav
    from mofusion.formats.music import MusicFeatureOptions, beat_times, load_music_features

    monkeypatch.setenv("MOFUSION_MUSIC_CACHE", str(tmp_path / "cache"))
    songs = tmp_path / "songs"
    songs.mkdir()
    wave, _ = procedural.synth_beats(21.0, 132.0, 0.3)
    write_wav(songs / "b_clicks.wav", wave, procedural.AUDIO_SR)
    src = _source("music_folder", root=str(songs), seconds=[6.0, 8.0], hop=5.0)
    items = src.items()
    assert [i.id for i in items] == [f"b_clicks_{s:07.2f}s" for s in (2.0, 7.0, 12.0)]  # each ends by 21 s
    tracked = beat_times(load_music_features(songs / "b_clicks.wav", MusicFeatureOptions(fps=30.0)), 30.0)
    for it in items:
        clip = src.load(it)
        assert clip.music == str(songs.absolute() / "b_clicks.wav") and clip.music_offset == it.data.start
        assert clip.split == "train" and clip.labels["song"] == "b_clicks" and clip.texts
        beats = np.array([float(b) for b in clip.labels["beats"].split()])
        inside = tracked[(tracked >= it.data.start) & (tracked <= it.data.start + it.data.seconds)] - it.data.start
        assert np.allclose(beats, inside, atol=1e-4) and abs(float(clip.labels["bpm"]) - 132.0) < 1.0
        y = clip.motion.positions().numpy()[:, 0, 1]
        fps = clip.motion.fps
        deep = [i for i in range(1, len(y) - 1) if y[i] < y[i - 1] and y[i] <= y[i + 1]
                and y[i] < np.percentile(y, 30) and 1.0 < i / fps < it.data.seconds - 1.0]
        assert len(deep) >= 4
        assert all(np.abs(beats - i / fps).min() <= 1.0 / fps + 1e-9 for i in deep)
    first = src.load(items[0]).motion
    write_wav(songs / "a_quiet.wav", np.zeros(procedural.AUDIO_SR * 12, dtype=np.float32), procedural.AUDIO_SR)
    (songs / "c_broken.ogg").write_bytes(b"OggS not really")
    again = _source("music_folder", root=str(songs), seconds=[6.0, 8.0], hop=5.0)
    by_id = {i.id: i for i in again.items()}
    assert torch.equal(again.load(by_id[items[0].id]).motion.rotations, first.rotations)
    quiet = [i for i in by_id.values() if i.id.startswith("a_quiet")]
    assert quiet
    with pytest.raises(DataError, match="a_quiet.wav at 2.00-.* tracked beats \\(< min_beats=4\\)|a_quiet.wav.*silent"):
        again.load(quiet[0])
    (broken,) = [i for i in by_id.values() if i.id.startswith("c_broken")]
    with pytest.raises(DataError, match="c_broken.ogg"):
        again.load(broken)
    # a song whose tracked tempo lies outside tempo_bands (default: the built-in dances' 90-140 bpm) is skipped
    fast = tmp_path / "fast"
    fast.mkdir()
    write_wav(fast / "fast.wav", procedural.synth_beats(13.0, 165.0, 0.3)[0], procedural.AUDIO_SR)
    item = _source("music_folder", root=str(fast)).items()[0]
    outside = r"fast.wav at 2.00-.* s: tempo 16[0-9] bpm outside tempo_bands=\[\[90.0, 140.0\]\]"
    with pytest.raises(DataError, match=outside):
        _source("music_folder", root=str(fast)).load(item)
    wide = _source("music_folder", root=str(fast), tempo_bands=[[90.0, 140.0], [150.0, 175.0]])
    assert wide.tempo_draws() == ((90.0, 140.0), (150.0, 175.0)) and wide.load(item).split == "train"
    for bad, match in (({"seconds": [8.0, 6.0]}, "seconds=\\[8.0, 6.0\\]"), ({"hop": 0.0}, "hop=0.0"),
                       ({"min_beats": 1}, "min_beats=1"), ({"tempo_bands": [[140, 90]]}, "tempo_bands\\[0\\]")):
        with pytest.raises(DataError, match=match):
            _source("music_folder", root=str(songs), **bad).items()
    with pytest.raises(DataError, match="no audio files"):
        _source("music_folder", root=str(tmp_path / "cache")).items()
    with pytest.raises(DataError, match="none does not exist; .*benchmarks/training_music.sh"):
        _source("music_folder", root=str(tmp_path / "none")).items()
