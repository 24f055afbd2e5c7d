"""BVH reader and writer: round trips, a second reader (bvhio), malformed files, real data."""

import gzip

import numpy as np
import pytest
import torch

from mofusion.errors import BvhError
from mofusion.formats.bvh import format_bvh, parse_bvh, read_bvh, write_bvh
from mofusion.formats.bvh_motion import load_bvh, motion_from_bvh, motion_to_bvh, save_bvh
from tests.conftest import bandai_files, cmu_files

MIXED = """HIERARCHY
ROOT Hips
{
  OFFSET 1 2 3
  CHANNELS 6 Zposition Xposition Yposition Yrotation Xrotation Zrotation
  JOINT Chest
  {
    OFFSET 0 10 0
    CHANNELS 3 Xrotation Zrotation Yrotation
    JOINT Head
    {
      OFFSET 0 5 1
      CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
      End Site
      {
        OFFSET 0 3 0
      }
    }
  }
  JOINT Leg
  {
    OFFSET 2 -1 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 -9 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
1 2 3 10 20 30 5 6 7 0 5 1 40 50 60 1 2 3
1.5 2 3 11 21 31 5 6 7 0 5 1.5 41 51 61 1 2 3
2 2 3 12 22 32 5 6 7 0 5 2 42 52 62 1 2 3
"""


def write(tmp_path, text, name="clip.bvh"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_mixed_layout_parses(tmp_path):
    d = read_bvh(write(tmp_path, MIXED))
    assert d.names == ["Hips", "Chest", "Head", "Leg"]
    assert d.parents == [-1, 0, 1, 0]
    assert d.channels[0][0] == "Zposition" and len(d.channels[1]) == 3
    assert d.motion.shape == (3, 18)
    assert set(d.end_sites) == {2, 3}
    assert d.fps == pytest.approx(30.0, rel=1e-5)
    m = motion_from_bvh(d, collapse_root=False)
    # Zposition Xposition Yposition: the first value is z
    assert torch.allclose(m.translations[0, 0], torch.tensor([2.0, 3.0, 1.0], dtype=torch.float64))
    # Head's translation varies over the clip, so it stays per-frame
    assert m.skeleton.translated == (True, False, True, False)


def test_gz_and_roundtrip(tmp_path):
    d = read_bvh(write(tmp_path, MIXED))
    gz = tmp_path / "clip.bvh.gz"
    with gzip.open(gz, "wt") as f:
        f.write(MIXED)
    assert np.array_equal(read_bvh(gz).motion, d.motion)
    out = tmp_path / "out.bvh"
    write_bvh(out, d)
    d2 = read_bvh(out)
    assert d2.names == d.names and d2.channels == d.channels
    assert np.abs(d2.motion - d.motion).max() < 1e-4
    assert np.abs(d2.offsets - d.offsets).max() < 1e-4


BROKEN = {
    "truncated": (MIXED.rsplit("\n", 2)[0] + "\n2 2 3 12 22\n", 35, "truncated MOTION"),
    "wrong_count": (MIXED.replace("1.5 2 3 11 21 31 5 6 7 0 5 1.5 41", "1.5 2 3 11 21 31 5 6 7 0 5 41"), 34,
                    "wrong number of values"),
    "non_numeric": (MIXED.replace("1.5 2 3 11", "1.5 2 abc 11"), 34, "non-numeric value 'abc'"),
    "unknown_channel": (MIXED.replace("Xrotation Zrotation Yrotation", "Xrotation Wrotation Yrotation"), 9,
                        "unknown channel name 'Wrotation'"),
    "unbalanced": (MIXED.replace("  }\n  JOINT Leg", "  JOINT Leg", 1), 3, "unbalanced braces"),
    "zero_frames": (MIXED.replace("Frames: 3", "Frames: 0"), 31, "zero frames"),
    "count_disagrees": (MIXED.replace("Frames: 3", "Frames: 2"), 31, "frame count disagrees"),
    "binary": ("\x00\x01\x02junk", None, "binary data"),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_malformed_files_name_file_and_line(tmp_path, case):
    text, line, msg = BROKEN[case]
    p = write(tmp_path, text, f"{case}.bvh")
    with pytest.raises(BvhError) as ei:
        read_bvh(p)
    s = str(ei.value)
    assert str(p) in s and msg in s, s
    if line is not None:
        assert f"{p}:{line}:" in s, s
    assert not isinstance(ei.value, (IndexError, ValueError))


def test_missing_file(tmp_path):
    with pytest.raises(BvhError, match="file not found"):
        read_bvh(tmp_path / "nope.bvh")


def test_written_files_read_by_bvhio_same_world_positions(tmp_path):
    bvhio = pytest.importorskip("bvhio")
    for src in [bandai_files()[0], cmu_files()[-1]]:
        m = load_bvh(src)
        out = tmp_path / f"{src.stem}_ours.bvh"
        save_bvh(out, m.slice(0, 20))
        ours = motion_from_bvh(read_bvh(out), collapse_root=False).positions().numpy()
        h = bvhio.readAsHierarchy(str(out))
        layout = h.layout()
        for f in (0, 7, 19):
            h.loadPose(f)
            theirs = np.array([[j.PositionWorld.x, j.PositionWorld.y, j.PositionWorld.z] for j, _, _ in layout])
            assert np.abs(theirs - ours[f]).max() < 1e-3, src


def test_every_shared_bvh_parses():
    files = bandai_files() + cmu_files()
    assert len([f for f in files if "bandai" in str(f)]) == 594
    assert len([f for f in files if "cmu-xia" in str(f)]) == 11
    frames = 0
    for f in files:
        d = read_bvh(f)
        assert d.motion.shape == (d.num_frames, sum(len(c) for c in d.channels))
        frames += d.num_frames
    assert frames > 98_589


def test_real_file_roundtrip_every_channel(tmp_path):
    for src in [bandai_files()[5], cmu_files()[3]]:
        d = read_bvh(src)
        d2 = parse_bvh(format_bvh(d).encode(), "mem")
        assert d2.names == d.names and d2.channels == d.channels
        assert np.abs(d2.motion - d.motion).max() < 1e-4
        # through the Motion structure: world positions equal
        m = motion_from_bvh(d)
        m2 = motion_from_bvh(parse_bvh(format_bvh(motion_to_bvh(m)).encode()))
        assert torch.allclose(m2.positions(), m.positions(), atol=1e-4)
