"""BVH reader and writer.

The reader accepts any hierarchy (ROOT, JOINT, End Site), any subset of the six
channels per joint in any order, ``.bvh`` and ``.bvh.gz``. The HIERARCHY block
is small and parsed token by token (keeping line numbers for errors); the
MOTION block, which is nearly all of the file, is parsed vectorised with numpy.

Every malformed input raises :class:`~mofusion.errors.BvhError` naming the file
and line. Values are kept exactly as written (file units, degrees): turning
channels into rotations and translations is :mod:`mofusion.skeleton.motion`'s job.
"""

from __future__ import annotations

import gzip
import io
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mofusion.errors import BvhError
from mofusion.utils.io import atomic_write_bytes

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
VALID_CHANNELS = POSITION_CHANNELS + ROTATION_CHANNELS


@dataclass
class BvhData:
    """The content of one BVH file, channels as written.

    Attributes:
        names: joint names (J,). Read from a file: in file (depth-first) order. Built in memory: any
            order with parents before children; the writer nests and writes them depth first.
        parents: parent index per joint, -1 for the root (J,).
        offsets: OFFSET per joint in file units, (J, 3) float64.
        channels: channel names per joint, e.g. ``("Xposition", ..., "Yrotation")``.
        end_sites: joint index -> End Site offset (3,) in file units.
        frame_time: seconds per frame.
        motion: channel values, (N, C) float64, C = total channel count, in
            file order (joint by joint, channels in listed order).
        path: where it was read from ("" if built in memory).
    """

    names: list[str]
    parents: list[int]
    offsets: np.ndarray
    channels: list[tuple[str, ...]]
    end_sites: dict[int, np.ndarray]
    frame_time: float
    motion: np.ndarray
    path: str = ""
    channel_start: list[int] = field(default_factory=list)

    def __post_init__(self):
        if not self.channel_start:
            starts, s = [], 0
            for ch in self.channels:
                starts.append(s)
                s += len(ch)
            self.channel_start = starts

    @property
    def num_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def num_joints(self) -> int:
        return len(self.names)

    @property
    def fps(self) -> float:
        """1 / Frame Time, snapped to a multiple of 0.5 when within 1e-4 (relative) of it: files
        store 0.033333 for 30 fps, and resampling must not drift over a 1/30.00003 s grid."""
        fps = 1.0 / self.frame_time
        snapped = round(fps * 2.0) / 2.0
        return snapped if abs(fps - snapped) <= 1e-4 * fps else fps

    def joint_channels(self, j: int) -> np.ndarray:
        """Values of joint j's channels, (N, len(channels[j]))."""
        s = self.channel_start[j]
        return self.motion[:, s : s + len(self.channels[j])]


# ----------------------------------------------------------------------------- reading
def _open_bytes(path: Path) -> bytes:
    import stat
    import zlib

    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise BvhError(str(path), None, "file not found") from None
    except OSError as e:
        raise BvhError(str(path), None, f"cannot read file: {e.strerror or e}") from None
    if stat.S_ISDIR(mode):
        raise BvhError(str(path), None, "is a folder, not a BVH file")
    if not stat.S_ISREG(mode):  # a FIFO or a device would block the read forever
        raise BvhError(str(path), None, "not a regular file (a pipe or a device?)")
    try:
        if path.name.endswith(".gz"):
            with gzip.open(path, "rb") as f:
                return f.read()
        return path.read_bytes()
    except (OSError, EOFError, zlib.error) as e:  # gzip.BadGzipFile is an OSError
        raise BvhError(str(path), None, f"cannot read file: {e}") from None


def read_bvh(path: str | os.PathLike) -> BvhData:
    """Read a ``.bvh`` or ``.bvh.gz`` file. Raises :class:`BvhError` on any defect."""
    path = Path(path)
    raw = _open_bytes(path)
    return parse_bvh(raw, str(path))


def parse_bvh(raw: bytes, path: str = "<bytes>") -> BvhData:
    """Parse BVH content given as bytes; ``path`` only labels error messages."""
    if raw.startswith(b"\xef\xbb\xbf"):  # a UTF-8 byte-order mark, as some Windows tools write
        raw = raw[3:]
    if b"\x00" in raw[:4096]:
        raise BvhError(path, None, "binary data, not a BVH text file")
    # MOTION as a whole word on a line of its own, not inside a joint name ("MOTIONHead")
    m = re.search(rb"(?m)^[ \t]*MOTION[ \t]*\r?$", raw)
    key = m.start() if m else -1
    if key >= 0:
        key = raw.index(b"MOTION", key)
    head_bytes = raw if key < 0 else raw[:key]
    try:
        head = head_bytes.decode("utf-8")
    except UnicodeDecodeError:
        head = head_bytes.decode("latin-1")
    names, parents, offsets, channels, end_sites = _parse_hierarchy(head, path, has_motion=key >= 0)
    head_lines = head.count("\n")
    n_channels = sum(len(c) for c in channels)
    frame_time, motion = _parse_motion(raw[key:], path, head_lines + 1, n_channels)
    return BvhData(
        names=names,
        parents=parents,
        offsets=np.asarray(offsets, dtype=np.float64).reshape(-1, 3),
        channels=channels,
        end_sites=end_sites,
        frame_time=frame_time,
        motion=motion,
        path=path,
    )


def _tokens_with_lines(text: str):
    for ln, line in enumerate(text.splitlines(), start=1):
        for tok in line.split():
            yield tok, ln


def _parse_hierarchy(text: str, path: str, has_motion: bool):
    toks = list(_tokens_with_lines(text))
    n = len(toks)
    i = 0

    def err(msg, ln=None):
        raise BvhError(path, ln, msg)

    def take(expect=None, what=None):
        nonlocal i
        if i >= n:
            last = toks[-1][1] if toks else 1
            err(f"unexpected end of HIERARCHY (expected {what or expect or 'more tokens'})", last)
        t, ln = toks[i]
        i += 1
        if expect is not None and t != expect:
            err(f"expected {expect!r}, found {t!r}", ln)
        return t, ln

    def take_float():
        t, ln = take(what="a number")
        try:
            v = float(t)
        except ValueError:
            err(f"non-numeric value {t!r} in OFFSET", ln)
        if not np.isfinite(v):
            err(f"non-finite value {t!r} in OFFSET", ln)
        return v

    if n == 0 or toks[0][0] != "HIERARCHY":
        err("file does not start with HIERARCHY", toks[0][1] if toks else 1)
    i = 1
    names: list[str] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    end_sites: dict[int, np.ndarray] = {}
    stack: list[tuple[int, int]] = []  # (joint index or -2 for End Site, line of "{")

    t, ln = take("ROOT")
    while True:
        # t is ROOT / JOINT / End
        if t in ("ROOT", "JOINT"):
            if t == "ROOT" and names:
                err("more than one ROOT is not supported", ln)
            if t == "JOINT" and not stack:
                err("JOINT outside of any joint's braces (unbalanced braces?)", ln)
            name, nln = take(what="a joint name")
            if name in ("{", "}"):
                err(f"{t} without a name", nln)
            parent = stack[-1][0] if stack else -1
            if parent == -2:
                err("JOINT inside an End Site", ln)
            _, bln = take("{")
            if name in names:
                err(f"duplicate joint name {name!r} (first at joint {names.index(name)})", nln)
            idx = len(names)
            names.append(name)
            parents.append(parent)
            stack.append((idx, bln))
            take("OFFSET")
            offsets.append([take_float(), take_float(), take_float()])
            tok, cln = take("CHANNELS")
            cnt_tok, cnt_ln = take(what="a channel count")
            try:
                cnt = int(cnt_tok)
            except ValueError:
                err(f"channel count {cnt_tok!r} is not an integer", cnt_ln)
            if not 0 <= cnt <= 6:
                err(f"channel count {cnt} out of range 0-6", cnt_ln)
            chans = []
            for _ in range(cnt):
                c, chl = take(what="a channel name")
                if c not in VALID_CHANNELS:
                    err(f"unknown channel name {c!r} (expected one of {', '.join(VALID_CHANNELS)})", chl)
                chans.append(c)
            if len(set(chans)) != len(chans):
                err(f"repeated channel in {chans}", cln)
            channels.append(tuple(chans))
        elif t == "End":
            _, sln = take("Site")
            if not stack or stack[-1][0] < 0:
                err("End Site outside of a joint", sln)
            owner = stack[-1][0]
            _, bln = take("{")
            take("OFFSET")
            end_sites[owner] = np.array([take_float(), take_float(), take_float()])
            _, cln = take("}")
        elif t == "}":
            if not stack:
                err("unbalanced braces: '}' without a matching '{'", ln)
            stack.pop()
        else:
            err(f"unexpected token {t!r} in HIERARCHY", ln)
        if i >= n:
            break
        t, ln = take()
    if stack:
        idx, bln = stack[-1]
        err(f"unbalanced braces: '{{' of joint {names[idx]!r} is never closed", bln)
    if not has_motion:
        err("no MOTION section", text.count("\n") + 1)
    return names, parents, offsets, channels, end_sites


_SPACE = np.zeros(256, dtype=bool)
_SPACE[[9, 10, 11, 12, 13, 32]] = True


def _parse_motion(buf: bytes, path: str, first_line: int, n_channels: int):
    """Parse from ``MOTION`` to the end. ``first_line`` is the line of ``MOTION``."""
    lines = buf.split(b"\n", 3)

    def header(k, label):
        if len(lines) <= k:
            raise BvhError(path, first_line + k, f"truncated MOTION: missing '{label}' line")
        s = " ".join(lines[k].decode("latin-1").split())  # any run of spaces or tabs is one space
        if not s.startswith(label):
            raise BvhError(path, first_line + k, f"expected '{label}', found {s[:40]!r}")
        return s[len(label) :].strip()

    if lines[0].strip() != b"MOTION":
        raise BvhError(path, first_line, f"expected 'MOTION', found {lines[0][:40]!r}")
    frames_s = header(1, "Frames:")
    try:
        n_frames = int(frames_s)
    except ValueError:
        raise BvhError(path, first_line + 1, f"frame count {frames_s!r} is not an integer") from None
    ft_s = header(2, "Frame Time:")
    try:
        frame_time = float(ft_s)
    except ValueError:
        raise BvhError(path, first_line + 2, f"frame time {ft_s!r} is not a number") from None
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise BvhError(path, first_line + 2, f"frame time must be finite and positive, got {ft_s!r}")
    if n_frames <= 0:
        raise BvhError(path, first_line + 1, f"zero frames: 'Frames: {n_frames}'")
    data = lines[3] if len(lines) > 3 else b""
    data_line0 = first_line + 3  # file line number of data's first line

    # Tokens per line, vectorised: a token starts where a non-space follows a space.
    arr = np.frombuffer(data, dtype=np.uint8)
    if arr.size == 0:
        raise BvhError(path, data_line0, f"truncated MOTION: 'Frames: {n_frames}' declared but no frame data")
    space = _SPACE[arr]
    starts = np.flatnonzero(~space & np.concatenate(([True], space[:-1])))
    newlines = np.flatnonzero(arr == 10)
    tok_line = np.searchsorted(newlines, starts)  # line index (0-based) of each token
    per_line = np.bincount(tok_line, minlength=newlines.size + 1)
    nonempty = np.flatnonzero(per_line)
    # Frame lines must be contiguous: a blank line inside the data is tolerated only at the end.
    counts = per_line[nonempty]
    if n_channels == 0:
        if nonempty.size:
            raise BvhError(path, data_line0 + int(nonempty[0]), "frame data present but the hierarchy has no channels")
        motion = np.zeros((n_frames, 0))
        return frame_time, motion
    bad = np.flatnonzero(counts != n_channels)
    if bad.size:
        k = int(bad[0])
        ln = data_line0 + int(nonempty[k])
        if k == counts.size - 1 and counts[k] < n_channels and counts.size <= n_frames:
            raise BvhError(
                path, ln, f"truncated MOTION: last line has {counts[k]} of {n_channels} values"
                f" ({counts.size} of {n_frames} declared frames present)"
            )
        raise BvhError(path, ln, f"wrong number of values: {counts[k]} on this line, expected {n_channels}")
    n_lines = counts.size
    if n_lines < n_frames:
        raise BvhError(
            path, data_line0 + int(nonempty[-1]),
            f"truncated MOTION: 'Frames: {n_frames}' declared but only {n_lines} frame lines",
        )
    if n_lines > n_frames:
        raise BvhError(
            path, first_line + 1,
            f"frame count disagrees with the data: 'Frames: {n_frames}' declared but {n_lines} frame lines found",
        )
    try:
        values = np.array(data.split(), dtype=np.float64)
    except ValueError:
        values = None
    if values is None or not np.all(np.isfinite(values)):
        # Slow path, only to locate the offending token.
        for k, tok in enumerate(data.split()):
            try:
                v = float(tok)
            except ValueError:
                v = None
            if v is None or not np.isfinite(v):
                ln = data_line0 + int(tok_line[k])
                raise BvhError(path, ln, f"non-numeric value {tok.decode('latin-1')[:30]!r} in frame data")
    return frame_time, values.reshape(n_frames, n_channels)


# ----------------------------------------------------------------------------- writing
def depth_first_order(parents: list[int] | tuple[int, ...]) -> list[int]:
    """Joint indices in the order a BVH HIERARCHY nests them: depth first from the root, children in
    index order. The writer emits joints, and so their MOTION columns, in this order; the reader returns
    joints in it. Equal to ``range(J)`` only for skeletons already stored depth first."""
    children: dict[int, list[int]] = {j: [] for j in range(-1, len(parents))}
    for j, p in enumerate(parents):
        children[int(p)].append(j)
    order: list[int] = []
    stack = list(reversed(children[-1]))
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(children[j]))
    return order


def check_writable(data: BvhData, path: str = "<memory>") -> None:
    """Refuse, before anything is written, what :func:`parse_bvh` would reject on reading it back:
    no frames, a frame time that is not finite and positive, non-finite offsets or channel values, or a
    hierarchy that is not one tree. Raises :class:`BvhError` naming ``path``."""
    J = data.num_joints
    if J == 0:
        raise BvhError(path, None, "cannot write a BVH without joints")
    roots = [j for j, p in enumerate(data.parents) if p < 0]
    if len(roots) != 1:
        raise BvhError(path, None, f"cannot write: a BVH needs exactly one root, got {len(roots)}")
    if len(depth_first_order(data.parents)) != J:
        raise BvhError(path, None, "cannot write: the parents do not form one tree (a cycle?)")
    if len(set(data.names)) != J:
        dup = sorted({n for n in data.names if data.names.count(n) > 1})
        raise BvhError(path, None, f"cannot write: duplicate joint names {dup}")
    bad = [n for n in data.names if not n or any(c.isspace() for c in n) or n in ("{", "}")]
    if bad:
        raise BvhError(path, None, f"cannot write: joint names must be non-empty words without spaces, got {bad}")
    if data.num_frames < 1:
        raise BvhError(path, None, f"cannot write a BVH with {data.num_frames} frames (at least one is needed)")
    ft = float(data.frame_time)
    if not (np.isfinite(ft) and ft > 0):
        raise BvhError(path, None, f"cannot write: frame time must be finite and positive, got {ft}")
    n_ch = sum(len(c) for c in data.channels)
    if data.motion.shape != (data.num_frames, n_ch):
        raise BvhError(path, None, f"cannot write: motion is {data.motion.shape}, the channels need "
                       f"({data.num_frames}, {n_ch})")
    if not np.all(np.isfinite(data.offsets)) or not all(np.all(np.isfinite(v)) for v in data.end_sites.values()):
        raise BvhError(path, None, "cannot write: non-finite OFFSET values")
    if not np.all(np.isfinite(data.motion)):
        f, c = np.argwhere(~np.isfinite(data.motion))[0]
        raise BvhError(path, None, f"cannot write: non-finite channel value at frame {f}, column {c}")


def format_bvh(data: BvhData, precision: int = 6, path: str = "<memory>") -> str:
    """Serialise to BVH text (tab-indented, one frame per line).

    The HIERARCHY nests joints depth first (:func:`depth_first_order`), whatever order ``data`` holds
    them in, and each frame's values are written in that same order, which is the order every reader
    assigns them in. ``data`` is checked first (:func:`check_writable`), so the text always parses.
    """
    check_writable(data, path)
    out = io.StringIO()
    w = out.write
    w("HIERARCHY\n")
    children: dict[int, list[int]] = {j: [] for j in range(-1, data.num_joints)}
    for j, p in enumerate(data.parents):
        children[p].append(j)

    def fmt(v):
        return " ".join(f"{x:.{precision}f}" for x in v)

    def emit(j, depth):
        ind = "\t" * depth
        kind = "ROOT" if data.parents[j] < 0 else "JOINT"
        w(f"{ind}{kind} {data.names[j]}\n{ind}{{\n")
        w(f"{ind}\tOFFSET {fmt(data.offsets[j])}\n")
        ch = data.channels[j]
        w(f"{ind}\tCHANNELS {len(ch)}{(' ' + ' '.join(ch)) if ch else ''}\n")
        for c in children[j]:
            emit(c, depth + 1)
        if j in data.end_sites:
            w(f"{ind}\tEnd Site\n{ind}\t{{\n{ind}\t\tOFFSET {fmt(data.end_sites[j])}\n{ind}\t}}\n")
        elif not children[j]:
            # BVH tools expect every leaf to carry an End Site.
            w(f"{ind}\tEnd Site\n{ind}\t{{\n{ind}\t\tOFFSET 0.0 0.0 0.0\n{ind}\t}}\n")
        w(f"{ind}}}\n")

    emit(children[-1][0], 0)
    # 17 significant digits: the frame time reads back as the same double (1e-300 included)
    w(f"MOTION\nFrames: {data.num_frames}\nFrame Time: {float(data.frame_time):.17g}\n")
    if data.motion.shape[1]:
        order = depth_first_order(data.parents)
        cols = np.concatenate([np.arange(data.channel_start[j], data.channel_start[j] + len(data.channels[j]),
                                         dtype=np.int64) for j in order])
        buf = io.StringIO()
        np.savetxt(buf, data.motion[:, cols], fmt=f"%.{precision}f", delimiter=" ")
        w(buf.getvalue())
    else:
        w("\n" * data.num_frames)
    return out.getvalue()


def write_bvh(path: str | os.PathLike, data: BvhData, precision: int = 6) -> None:
    """Write atomically (temporary file, then rename); ``.gz`` compresses. Nothing is written, and an
    existing file is kept, when ``data`` fails :func:`check_writable`."""
    path = Path(path)
    text = format_bvh(data, precision, str(path)).encode("utf-8")
    atomic_write_bytes(path, gzip.compress(text) if path.name.endswith(".gz") else text)
