"""Renders: the video decodes with the right frame count and the figure moves inside its own box."""

from __future__ import annotations

import numpy as np
import pytest

from mofusion.cli.main import main
from mofusion.data import procedural as P
from mofusion.formats.bvh_motion import save_bvh
from mofusion.viz.render import CLIP_COLOURS


def _wave_bvh(tmp_path, frames_s=2.0):
    """A built-in right-hand wave in place (the root barely moves), 30 fps, as BVH."""
    spec = P.clip_spec(5, 0)  # kinds cycle: index 5 is wave_right
    assert spec.kind == "wave_right"
    clip = P.generate(P.ClipSpec(5, "wave_right", frames_s, spec.params), fps=30.0)
    path = tmp_path / "wave.bvh"
    save_bvh(path, clip.motion)
    return path, clip.motion.num_frames


def _figure_box(frames: list[np.ndarray], colour: str, tol: int) -> tuple[slice, slice]:
    """The box around every pixel near ``colour`` in any of ``frames``."""
    rgb = np.array([int(colour[i:i + 2], 16) for i in (1, 3, 5)])
    hit = np.zeros(frames[0].shape[:2], dtype=bool)
    for f in frames:
        hit |= np.abs(f.astype(int) - rgb).max(-1) <= tol
    ys, xs = np.nonzero(hit)
    assert len(ys) > 50, "the figure is not drawn"
    return slice(ys.min(), ys.max() + 1), slice(xs.min(), xs.max() + 1)


def _moves_inside_its_box(frames: list[np.ndarray], tol: int) -> None:
    box = _figure_box(frames, CLIP_COLOURS[0], tol)
    a, b = frames[0][box].astype(int), frames[len(frames) // 2][box].astype(int)
    changed = (np.abs(a - b).max(-1) > 60).mean()
    assert changed > 0.002, f"the figure does not move between frames ({changed:.4%} of its box changed)"


def test_render_mp4_and_gif_decode_with_every_frame_and_a_moving_figure(tmp_path, capsys):
    import imageio_ffmpeg
    from PIL import Image

    bvh, n = _wave_bvh(tmp_path)
    mp4, gif = tmp_path / "wave.mp4", tmp_path / "wave.gif"
    assert main(["render", str(bvh), "--out", str(mp4), "--no-frame-counter", "--no-progress"]) == 0
    assert main(["render", str(bvh), str(bvh), "--out", str(gif), "--no-frame-counter", "--no-progress"]) == 0
    assert "2 clips side by side" in capsys.readouterr().out
    reader = imageio_ffmpeg.read_frames(str(mp4))
    meta = reader.__next__()
    w, h = meta["size"]
    frames = [np.frombuffer(f, dtype=np.uint8).reshape(h, w, 3) for f in reader]
    assert len(frames) == n
    _moves_inside_its_box(frames, tol=60)  # compression shifts colours a little
    im = Image.open(gif)
    assert im.n_frames == n
    gframes = []
    for k in range(im.n_frames):
        im.seek(k)
        gframes.append(np.asarray(im.convert("RGB")))
    _moves_inside_its_box(gframes, tol=40)
    assert not list(tmp_path.glob(".*partial*"))  # written whole, through a temporary file
    assert main(["render", str(tmp_path / "none.bvh"), "--out", str(gif)]) == 2
    with pytest.raises(ValueError, match="mp4 or .gif"):
        from mofusion.viz.render import render_bvh

        render_bvh([bvh], tmp_path / "x.avi")


def test_a_still_clip_does_not_move(tmp_path):
    """The oracle's other side: a clip that holds one pose renders identical frames inside the figure's box."""
    from mofusion.viz.render import Track, render
    from PIL import Image

    from mofusion.skeleton import canonical_skeleton

    sk = canonical_skeleton()
    p = np.zeros((22, 3))
    for j, par in enumerate(sk.parents):
        p[j] = sk.offsets[j] if par < 0 else p[par] + sk.offsets[j]
    gif = render([Track(np.repeat(p[None], 10, 0), sk.parents, "still", 30.0)], tmp_path / "s.gif",
                 frame_counter=False, progress=False)
    im = Image.open(gif)
    f0 = np.asarray(im.convert("RGB")).copy()
    for k in range(im.n_frames):  # Pillow may merge identical frames (their durations add up)
        im.seek(k)
        assert np.array_equal(f0, np.asarray(im.convert("RGB")))



def _decoded_sound(mp4, sr: int = 22050) -> np.ndarray:
    """The MP4's sound track decoded by ffmpeg alone (mono float32 at ``sr``); empty when it has none."""
    import subprocess

    import imageio_ffmpeg

    r = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-nostdin", "-v", "error", "-i", str(mp4), "-vn", "-map",
                        "0:a:0?", "-f", "f32le", "-ac", "1", "-ar", str(sr), "-"], capture_output=True,
                       stdin=subprocess.DEVNULL)
    if r.returncode != 0 and b"does not contain any stream" in r.stderr:
        return np.zeros(0, dtype=np.float32)  # no sound track to decode
    assert r.returncode == 0, r.stderr.decode()
    return np.frombuffer(r.stdout, dtype=np.float32)


def _onsets(y: np.ndarray, sr: int) -> np.ndarray:
    """The times (s) where a click starts: the loudness crosses half its peak after 50 ms of quiet."""
    loud = np.abs(y) > 0.5 * np.abs(y).max()
    idx = np.flatnonzero(loud)
    keep = idx[np.concatenate([[True], np.diff(idx) > 0.05 * sr])]
    return keep / sr


def test_a_dance_video_carries_its_song_from_the_chosen_start(tmp_path, capsys):
    """The MP4's sound, decoded on its own, holds the song's clicks shifted by --audio-start, and is as long as
    the video; a GIF or a song that is not audio gets a one-line error naming it."""
    from mofusion.formats.audio import write_wav
    from tests.formats.test_music import click_track

    bvh, n = _wave_bvh(tmp_path, frames_s=3.0)
    sr = 22050
    y, clicks = click_track(120.0, 5.0, 0.3, sr)
    song = tmp_path / "clicks.wav"
    write_wav(song, y, sr)
    mp4 = tmp_path / "dance.mp4"
    assert main(["render", str(bvh), "--out", str(mp4), "--audio", str(song), "--audio-start", "0.2",
                 "--no-progress"]) == 0  # 0.2 s: not a whole number of the clicks' 0.5 s period
    assert f"with {song} from 0.2 s" in capsys.readouterr().out
    heard = _decoded_sound(mp4, sr)
    assert abs(heard.size / sr - n / 30.0) < 0.1  # the video's length, not the song's (AAC frames: 46 ms)
    want = clicks[(clicks >= 0.2) & (clicks < 0.2 + n / 30.0 - 0.05)] - 0.2
    got = _onsets(heard, sr)
    assert len(got) == len(want) and np.abs(got - want).max() < 0.01, (got, want)
    # the frames are the silent render's
    silent = tmp_path / "silent.mp4"
    assert main(["render", str(bvh), "--out", str(silent), "--no-progress"]) == 0
    assert _decoded_sound(silent, sr).size == 0
    import imageio_ffmpeg

    def frames(p):
        r = imageio_ffmpeg.read_frames(str(p))
        r.__next__()
        return [bytes(f) for f in r]

    assert frames(mp4) == frames(silent)
    # a song shorter than the dance falls silent; the video plays on to its last frame
    short = tmp_path / "short.wav"
    write_wav(short, y[: sr], sr)
    assert main(["render", str(bvh), "--out", str(tmp_path / "short.mp4"), "--audio", str(short), "--no-progress"]) == 0
    assert len(frames(tmp_path / "short.mp4")) == n and _decoded_sound(tmp_path / "short.mp4", sr).size / sr < 1.1
    for bad, msg in ((["--out", str(tmp_path / "d.gif"), "--audio", str(song)], "a GIF has no sound track"),
                     (["--out", str(mp4), "--audio", str(bvh)], f"{bvh}: no sound for the video"),
                     (["--out", str(mp4), "--audio", str(tmp_path / "none.wav")], "no such audio file"),
                     (["--out", str(mp4), "--audio-start", "1"], "--audio-start is where --audio's song starts"),
                     (["--out", str(mp4), "--audio", str(song), "--audio-start", "9"], "no sound at 9 s")):
        assert main(["render", str(bvh), *bad, "--no-progress"]) == 2
        assert msg in capsys.readouterr().err
    assert not list(tmp_path.glob(".*audio*")) and not list(tmp_path.glob(".*partial*"))
