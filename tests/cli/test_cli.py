"""The ``mofusion bvh`` commands, run as a user would."""

import subprocess
import sys

import numpy as np

from mofusion.formats.bvh import read_bvh
from mofusion.formats.bvh_motion import load_bvh, motion_from_bvh
from tests.conftest import bandai_files


def run(*args):
    return subprocess.run([sys.executable, "-m", "mofusion", *args], capture_output=True, text=True, timeout=300)


def test_info_positions_retarget(tmp_path):
    src = str(bandai_files()[0])
    r = run("bvh", "info", src)
    assert r.returncode == 0, r.stderr
    assert "joint_Root" in r.stdout and "unit guess: cm" in r.stdout and "left_arm" in r.stdout
    out = tmp_path / "p.npy"
    r = run("bvh", "positions", src, "--out", str(out))
    assert r.returncode == 0, r.stderr
    P = np.load(out)
    bvh = read_bvh(src)
    assert P.shape == (bvh.num_frames, 22, 3)  # the static root included, file order
    assert np.allclose(P, motion_from_bvh(bvh, collapse_root=False).positions().numpy())
    bvh_out = tmp_path / "r.bvh"
    r = run("bvh", "retarget", src, "--out", str(bvh_out))
    assert r.returncode == 0, r.stderr
    m = load_bvh(bvh_out, unit="m")
    assert m.skeleton.num_joints == 22 and m.skeleton.joint_names[0] == "pelvis"
    assert 0.7 < float(m.positions()[:, 0, 1].mean()) < 1.2  # pelvis height in metres


def test_bad_file_one_line_error(tmp_path):
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT a\n{\n  OFFSET 0 0\n")
    for cmd in (["info", str(bad)], ["positions", str(bad), "--out", str(tmp_path / "x.npy")],
                ["retarget", str(bad), "--out", str(tmp_path / "x.bvh")]):  # fmt: skip
        r = run("bvh", *cmd)
        assert r.returncode == 2
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("mofusion: error: ") and f"{bad}:" in lines[0], lines
        assert "Traceback" not in r.stderr
    assert not (tmp_path / "x.npy").exists() and not (tmp_path / "x.bvh").exists()
