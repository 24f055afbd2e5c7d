"""Stick-figure renders people can watch without Blender: 3D matplotlib (Agg), MP4 through the
``imageio-ffmpeg`` wheel (its own ffmpeg binary, no system one), GIF through Pillow.

Several clips go side by side in one camera that follows their mean root on the floor, over a floor grid
at the lowest joint's height, with the frame number in a corner. Each clip keeps its own skeleton and
units (converted to metres); Y is up, as in BVH. Clips faster than ``max_fps`` are shown every k-th
frame, so a 120 fps capture plays at 30 frames a second in real time. An MP4 can carry a song: frame 0
plays with the song at ``audio_start`` seconds, and the sound stops with the video.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

#: the colours of clips 1, 2, ... (matplotlib's first tab10 colours); the tests find figures by them
CLIP_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e")


@dataclass
class Track:
    """One clip to draw: joint positions (N, J, 3) in metres (Y up), parent indices, a label, its fps."""

    positions: np.ndarray
    parents: Sequence[int]
    label: str
    fps: float


def track_from_bvh(path: str | os.PathLike) -> Track:
    """A BVH file on its own skeleton, in metres (the unit read or guessed as the loader does)."""
    from mofusion.formats.bvh_motion import load_bvh

    m = load_bvh(path)
    P = m.positions().numpy() * float(m.skeleton.unit)
    return Track(P, list(m.skeleton.parents), Path(path).stem, float(m.fps))


def render(tracks: Sequence[Track], out: str | os.PathLike, frame_counter: bool = True, progress: bool = True,
           size: tuple[int, int] = (480, 360), max_fps: float = 30.0, spacing: float | None = None,
           audio: str | os.PathLike | None = None, audio_start: float = 0.0) -> Path:
    """Write ``tracks`` side by side to ``out`` (.mp4 or .gif); returns the path. ``spacing``: metres
    between clips (default: the widest clip's extent plus half a metre). ``audio``: a song (any format
    ffmpeg decodes) for an MP4's sound track, from ``audio_start`` s, AAC, cut at the video's end
    (:func:`mux_audio`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    kind = out.suffix.lower()
    if kind not in (".mp4", ".gif"):
        raise ValueError(f"{out}: write .mp4 or .gif")
    if not tracks:
        raise ValueError("nothing to render")
    if audio is not None:
        if kind != ".mp4":
            raise ValueError(f"{out}: a GIF has no sound track; write .mp4 to hear {audio}")
        if not Path(audio).is_file():
            raise ValueError(f"{audio}: no such audio file")
        if not (np.isfinite(audio_start) and audio_start >= 0):
            raise ValueError(f"audio_start={audio_start}: give a time of at least 0 s")
        check_audio(audio, audio_start)  # before any frame is drawn
    fps = min(float(t.fps) for t in tracks)
    stride = max(1, int(round(fps / max_fps))) if fps > max_fps else 1
    shown_fps = fps / stride
    # every clip on the slowest clip's frame clock; a shorter clip holds its last frame
    seqs = []
    for t in tracks:
        k = max(1, int(round(t.fps / fps))) * stride
        seqs.append(np.asarray(t.positions, dtype=np.float64)[::k])
    n = max(s.shape[0] for s in seqs)
    seqs = [np.concatenate([s, np.repeat(s[-1:], n - s.shape[0], 0)]) for s in seqs]
    widths = [float(np.ptp(s[..., 0] - s[:, :1, 0], axis=None)) for s in seqs]
    gap = spacing if spacing is not None else max(widths + [0.6]) + 0.5
    placed = []
    for i, s in enumerate(seqs):
        # each clip starts at its own origin, its lowest joint over the clip on the floor (y = 0)
        s = s - np.array([s[0, 0, 0], s[..., 1].min(), s[0, 0, 2]])
        s[..., 0] += (i - (len(seqs) - 1) / 2) * gap
        placed.append(s)
    floor = 0.0
    height = max(float(np.ptp(s[..., 1])) for s in placed)
    half0 = max(height, gap * len(placed) / 2) * 0.6 + 0.3
    # the camera follows the clips' mean root on the floor and widens when the clips drift apart
    roots = np.stack([s[:, 0] for s in placed])  # (C, n, 3)
    centres = roots.mean(0)
    spread = np.linalg.norm((roots - centres)[..., [0, 2]], axis=-1).max(0)
    halves = np.maximum(half0, spread + 1.0)

    dpi = 80
    fig = plt.figure(figsize=(size[0] / dpi, size[1] / dpi), dpi=dpi)
    ax = fig.add_axes((0, 0, 1, 1), projection="3d")
    ax.set_axis_off()
    ax.view_init(elev=15, azim=-70)
    step = 0.5  # grid lines every half metre over the visible floor
    n_grid = int(np.ceil(2 * halves.max() / step)) + 2
    grid_lines = [ax.plot([], [], [], color="#bbbbbb", lw=0.6)[0] for _ in range(2 * n_grid)]
    bones = []
    for i, (s, t) in enumerate(zip(placed, tracks)):
        c = CLIP_COLOURS[i % len(CLIP_COLOURS)]
        bones.append([ax.plot([], [], [], color=c, lw=2.2, solid_capstyle="round")[0]
                      for j, p in enumerate(t.parents) if p >= 0])
    label = ax.text2D(0.02, 0.95, "", transform=ax.transAxes, fontsize=9) if frame_counter else None
    if len(tracks) > 1:  # which clip is which
        ax.text2D(0.02, 0.02, "  |  ".join(t.label for t in tracks), transform=ax.transAxes, fontsize=7,
                  color="#555555")

    def draw(f: int) -> np.ndarray:
        cx, cz, half = float(centres[f, 0]), float(centres[f, 2]), float(halves[f])
        ax.set_xlim(cx - half, cx + half)
        ax.set_ylim(cz - half, cz + half)
        top = min(2 * half, height * 1.15 + 0.1)  # a flat box: the figures fill the frame
        ax.set_zlim(floor, floor + top)
        ax.set_box_aspect((1, 1, top / (2 * half)), zoom=1.25)
        x0, z0 = np.floor((cx - half) / step) * step, np.floor((cz - half) / step) * step
        for k in range(n_grid):
            gx = min(x0 + k * step, cx + half)
            gz = min(z0 + k * step, cz + half)
            grid_lines[k].set_data_3d([gx, gx], [cz - half, cz + half], [floor, floor])
            grid_lines[n_grid + k].set_data_3d([cx - half, cx + half], [gz, gz], [floor, floor])
        for s, t, lines in zip(placed, tracks, bones):
            P = s[f]
            for line, (j, p) in zip(lines, [(j, p) for j, p in enumerate(t.parents) if p >= 0]):
                line.set_data_3d([P[p, 0], P[j, 0]], [P[p, 2], P[j, 2]], [P[p, 1], P[j, 1]])
        if label is not None:
            label.set_text(f"frame {f * stride}")
        fig.canvas.draw()
        return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()

    from tqdm import tqdm

    frames = range(n)
    bar = tqdm(frames, desc=f"render {out.name}", unit="frame", disable=not progress or n < 50, leave=False)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.partial{out.suffix}")
    try:
        if kind == ".mp4":
            import imageio_ffmpeg

            first = draw(0)
            h, w = first.shape[:2]
            writer = imageio_ffmpeg.write_frames(str(tmp), (w, h), fps=shown_fps, codec="libx264",
                                                 pix_fmt_out="yuv420p", macro_block_size=1, quality=7,
                                                 ffmpeg_log_level="error")
            writer.send(None)
            for f in bar:
                writer.send(np.ascontiguousarray(first if f == 0 else draw(f)))
            writer.close()
            if audio is not None:
                mux_audio(tmp, audio, audio_start, n / shown_fps)
        else:
            from PIL import Image

            images = [Image.fromarray(draw(f)) for f in bar]
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], loop=0,
                           duration=max(20, int(round(1000.0 / shown_fps))), disposal=2)
        os.replace(tmp, out)  # the render appears whole, or not at all
    finally:
        plt.close(fig)
        if tmp.exists():
            tmp.unlink()
    return out


def _ffmpeg(args: list[str]) -> "subprocess.CompletedProcess":
    """imageio-ffmpeg's ffmpeg on ``args``, reading no stdin (a shell loop's input stays the loop's)."""
    import subprocess

    import imageio_ffmpeg

    return subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-nostdin", "-v", "error", *args], capture_output=True,
                          stdin=subprocess.DEVNULL)


def _input(path: str | os.PathLike) -> str:
    """A local file as ffmpeg input: never read as a protocol (a name like ``proto:x``) or an option."""
    return f"file:{Path(path).resolve()}"


def _last_line(r) -> str:
    return (r.stderr.decode("utf-8", "replace").strip().splitlines() or ["no sound decoded"])[-1]


def check_audio(audio: str | os.PathLike, start: float = 0.0) -> None:
    """A ValueError naming ``audio`` unless ffmpeg decodes sound from it at ``start`` s (a song that is not audio,
    or one that ends before ``start``)."""
    r = _ffmpeg(["-ss", f"{start:.6f}", "-i", _input(audio), "-t", "0.1", "-vn", "-f", "f32le", "-ac", "1", "-"])
    if r.returncode != 0:
        raise ValueError(f"{audio}: no sound for the video ({_last_line(r)})")
    if not r.stdout:
        raise ValueError(f"{audio}: no sound at {start:g} s (the song ends before it)")


def mux_audio(video: str | os.PathLike, audio: str | os.PathLike, start: float, seconds: float) -> None:
    """Give the MP4 ``video`` (in place, through a temporary file) the sound of ``audio`` from ``start`` s, for
    ``seconds`` at most (a shorter song falls silent, the video plays on): the video stream is copied, the sound
    encoded as AAC. A ValueError names a song ffmpeg cannot read."""
    video = Path(video)
    tmp = video.with_name(f".{video.stem}.audio{video.suffix}")
    # no -shortest: a song shorter than the dance must not cut the video
    try:
        r = _ffmpeg(["-y", "-i", _input(video), "-ss", f"{start:.6f}", "-i", _input(audio), "-map", "0:v:0",
                     "-map", "1:a:0", "-c:v", "copy", "-c:a", "aac", "-b:a", "160k", "-t", f"{seconds:.6f}",
                     _input(tmp)])
        if r.returncode != 0 or not tmp.is_file():
            raise ValueError(f"{audio}: no sound for the video ({_last_line(r)})")
        os.replace(tmp, video)
    finally:
        if tmp.exists():
            tmp.unlink()


def render_bvh(paths: Sequence[str | os.PathLike], out: str | os.PathLike, **kw) -> Path:
    """``mofusion render``: BVH files side by side, each on its own skeleton and units."""
    return render([track_from_bvh(p) for p in paths], out, **kw)
