"""Bad input of every kind gets one line ``mofusion: error: ...`` naming the file, line or option, and
exit status 2; nothing hangs and nothing is written."""

from __future__ import annotations

import gzip
import os
import subprocess
import sys

import pytest

from mofusion.cli.main import main
from mofusion.errors import BvhError
from mofusion.formats.bvh import parse_bvh, read_bvh
from tests.conftest import write_lafan1_like

GOOD = """HIERARCHY
ROOT Hips
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
\tJOINT Head
\t{
\t\tOFFSET 0 10 0
\t\tCHANNELS 3 Zrotation Yrotation Xrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 5 0
\t\t}
\t}
}
MOTION
Frames: 2
Frame Time: 0.0333333
0 90 0 0 0 0 1 2 3
0 91 0 0 0 0 1 2 3
"""


def one_line_error(capsys, argv, *needles):
    rc = main(argv)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("mofusion: error: "), err
    assert "Traceback" not in err and "Error:" not in lines[0].split("mofusion: error: ", 1)[1][:25], lines
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def test_reader_defects(tmp_path):
    assert parse_bvh(b"\xef\xbb\xbf" + GOOD.encode()).num_joints == 2  # a UTF-8 BOM
    assert parse_bvh(GOOD.replace("JOINT Head", "JOINT MOTIONHead").encode()).names == ["Hips", "MOTIONHead"]
    assert parse_bvh(GOOD.replace("Frame Time:", "Frame\tTime:").encode()).frame_time == pytest.approx(0.0333333)
    with pytest.raises(BvhError, match=r"f\.bvh:4: non-finite value 'nan' in OFFSET"):
        parse_bvh(GOOD.replace("OFFSET 0 0 0", "OFFSET nan 0 0").encode(), "f.bvh")
    with pytest.raises(BvhError, match=r"f\.bvh:18: frame time must be finite and positive, got 'inf'"):
        parse_bvh(GOOD.replace("0.0333333", "inf").encode(), "f.bvh")
    with pytest.raises(BvhError, match=r"f\.bvh:6: duplicate joint name 'Hips'"):
        parse_bvh(GOOD.replace("JOINT Head", "JOINT Hips").encode(), "f.bvh")
    gz = tmp_path / "c.bvh.gz"
    raw = gzip.compress(GOOD.encode())
    gz.write_bytes(raw[:20] + bytes(b ^ 0x5A for b in raw[20:40]) + raw[40:])
    with pytest.raises(BvhError, match=r"c\.bvh\.gz: cannot read file"):
        read_bvh(gz)


def test_commands_give_one_line(tmp_path, capsys):
    f = tmp_path / "a.bvh"
    f.write_text(GOOD)
    out = str(tmp_path / "o.bvh")
    for fps in ("-5", "1e7", "nan", "0"):
        one_line_error(capsys, ["bvh", "retarget", str(f), "--out", out, "--fps", fps], f"--fps {float(fps):g}")
    one_line_error(capsys, ["bvh", "retarget", str(f), "--out", out, "--unit", "furlong"], "unknown unit 'furlong'", "cm")
    one_line_error(capsys, ["bvh", "info", str(tmp_path)], "is a folder")
    nan = tmp_path / "nan.bvh"
    nan.write_text(GOOD.replace("OFFSET 0 10 0", "OFFSET 0 nan 0"))
    one_line_error(capsys, ["bvh", "positions", str(nan), "--out", str(tmp_path / "p.npy")], f"{nan}:8:")
    one_line_error(capsys, ["bvh", "retarget", str(nan), "--out", out], f"{nan}:8:")
    fifo = tmp_path / "pipe.bvh"
    os.mkfifo(fifo)
    one_line_error(capsys, ["bvh", "info", str(fifo)], "not a regular file")
    # checkpoints that are not checkpoints
    one_line_error(capsys, ["sample", "--ckpt", str(f), "--out", str(tmp_path / "s")], "not a readable checkpoint")
    trunc = tmp_path / "t.ckpt"
    import torch

    torch.save({"hyper_parameters": {"model": {}}}, trunc)
    trunc.write_bytes(trunc.read_bytes()[:60])
    one_line_error(capsys, ["sample", "--ckpt", str(trunc), "--out", str(tmp_path / "s")], "not a readable checkpoint")
    assert not (tmp_path / "o.bvh").exists() and not (tmp_path / "s").exists() and not (tmp_path / "p.npy").exists()


def test_info_into_a_closed_pipe_is_quiet(tmp_path):
    src = write_lafan1_like(tmp_path / "a.bvh")
    r = subprocess.run(f"{sys.executable} -m mofusion bvh info {src} | head -2", shell=True, capture_output=True,
                       text=True, timeout=120)
    assert r.stdout.count("\n") == 2 and r.stderr == "", r.stderr


def test_data_folder_errors(tmp_path, capsys):
    from mofusion.data.config import source_config
    from mofusion.data.source import DataError, source_class

    clip = write_lafan1_like(tmp_path / "clips" / "walk_subject1.bvh")
    (tmp_path / "clips" / "LICENSE").write_text("CC BY")
    (tmp_path / "clips" / "README").write_text("notes")
    src = source_class("bvh_folder")(source_config("bvh_folder", {"root": str(tmp_path / "clips")}))
    assert [it.id for it in src.items()] == ["walk_subject1"]  # notes are neither clips nor skipped clips
    with pytest.raises(DataError, match=r"root=.*walk_subject1\.bvh is a file; expected a folder"):
        source_class("bvh_folder")(source_config("bvh_folder", {"root": str(clip)})).items()


def test_keep_reversed_range():
    from mofusion.tasks.inbetween import parse_keep

    with pytest.raises(ValueError, match=r"'9-0' is a reversed range \(write 0-9\)"):
        parse_keep("9-0", 20)


def test_bvh_validate_reports_each_bad_file(tmp_path, capsys):
    good = write_lafan1_like(tmp_path / "d" / "a.bvh")
    (tmp_path / "d" / "sub").mkdir()
    (tmp_path / "d" / "sub" / "b.bvh").write_text(GOOD.replace("OFFSET 0 10 0", "OFFSET 0 inf 0"))
    (tmp_path / "d" / "c.bvh.gz").write_bytes(gzip.compress(GOOD.encode()))
    assert main(["bvh", "validate", str(tmp_path / "d")]) == 2
    out = capsys.readouterr().out
    assert f"bad: {tmp_path / 'd' / 'sub' / 'b.bvh'}:8: non-finite value 'inf' in OFFSET" in out
    assert "3 BVH files" in out and "2 good, 1 bad" in out
    assert main(["bvh", "validate", str(good)]) == 0


def test_config_ranges_name_the_key(capsys):
    for argv, needle in (
        (["pretrain", "optim.lr=-1", "--print-config"], "optim.lr=-1.0: a positive learning rate"),
        (["pretrain", "data.fps=0", "--print-config"], "data.fps=0.0: a frame rate above 0 and at most 1000"),
        (["pretrain", "trainer.max_steps=-5", "--print-config"], "trainer.max_steps=-5: give a positive step count"),
        (["data", "prepare", "bvh_folder", "root=/nonexistent", "unit=furlong"], "data.bvh_folder.unit=furlong: one of m, cm"),
        (["data", "prepare", "builtin", "fps=-5"], "data.fps=-5.0"),
    ):
        one_line_error(capsys, argv, needle)
    # the key --print-config shows is a key the command takes
    assert main(["pretrain", "data=bandai", "data.sources.bandai.max_clips=5", "--print-config"]) == 0
    assert "max_clips: 5" in capsys.readouterr().out
