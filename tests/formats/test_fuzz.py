"""Seeded fuzzing of the BVH readers on real shared files, bounded in time: every outcome is a clean
parse with finite values or our own error naming the file; every reading command (``bvh info``,
``positions``, ``validate``, ``retarget``) exits 0 or 2 with one line; nothing hangs; what parses
retargets, writes, and reads back."""

from __future__ import annotations

import gzip
import time

import numpy as np

from mofusion.errors import MoFusionError
from mofusion.formats.bvh import parse_bvh, read_bvh
from mofusion.formats.bvh_motion import motion_from_bvh
from tests.conftest import bandai_files, cmu_files

#: mutated files per run: a fixed count, so every machine fuzzes the same seeded mutations (about 12 s on 2 cores)
N_FILES = 600
TOKENS = [b"nan", b"inf", b"-inf", b"1e308", b"1e-300", b"{", b"}", b"JOINT", b"End", b"MOTION", b"OFFSET", b"\t"]


def mutate(raw: bytes, rng: np.random.Generator) -> bytes:
    b = bytearray(raw)
    kind = rng.integers(9)
    if kind == 0:  # byte flips
        for _ in range(int(rng.integers(1, 8))):
            b[int(rng.integers(len(b)))] = int(rng.integers(256))
    elif kind == 1:  # deletions
        a = int(rng.integers(len(b)))
        del b[a: a + int(rng.integers(1, 200))]
    elif kind == 2:  # token swaps
        toks = bytes(b).split(b" ")
        i, j = rng.integers(len(toks), size=2)
        toks[i], toks[j] = toks[j], toks[i]
        b = bytearray(b" ".join(toks))
    elif kind == 3:  # special numbers in offsets, frame times or frame data
        toks = bytes(b).split(b" ")
        for _ in range(int(rng.integers(1, 4))):
            toks[int(rng.integers(len(toks)))] = TOKENS[int(rng.integers(5))]
        b = bytearray(b" ".join(toks))
    elif kind == 4:
        b = bytearray(b"\xef\xbb\xbf" + bytes(b))
    elif kind == 5:
        b = bytearray(bytes(b).replace(b" ", b"\t"))
    elif kind == 6:
        b = bytearray(bytes(b).replace(b"\n", b"\r"))
    elif kind == 7:  # truncation
        b = b[: int(rng.integers(len(b)))]
    else:
        b = bytearray(bytes(b).replace(b"Frame Time:", b"Frame Time: " + TOKENS[int(rng.integers(5))] + b" "))
    return bytes(b)


def test_fuzz_readers_on_real_files(tmp_path, capsys):
    from mofusion.cli.main import main

    rng = np.random.default_rng(1234)
    sources = [read_bvh(f) for f in (bandai_files()[:2] + cmu_files()[2:3])]
    raws = [f.read_bytes() for f in (bandai_files()[:2] + cmu_files()[2:3])]
    counts = {"parsed": 0, "own error": 0, "other": 0}
    others = []
    commands = {"runs": 0, "retargeted": 0}
    t0 = time.monotonic()
    k = 0
    while k < N_FILES:
        raw = mutate(raws[k % len(raws)], rng)
        gz = k % 5 == 0
        path = tmp_path / (f"f{k}.bvh.gz" if gz else f"f{k}.bvh")
        data = gzip.compress(raw) if gz else raw
        if gz and rng.random() < 0.5:  # corrupt the compressed stream too
            data = data[:10] + bytes(rng.integers(0, 256, 30, dtype=np.uint8)) + data[40:]
        path.write_bytes(data)
        k += 1
        parsed = False
        try:
            d = read_bvh(path)
            assert np.isfinite(d.motion).all() and np.isfinite(d.offsets).all() and d.frame_time > 0
            m = motion_from_bvh(d)
            assert bool(np.isfinite(m.positions().numpy()).all())
            counts["parsed"] += 1
            parsed = True
        except MoFusionError as e:
            assert str(path) in str(e) or "skeleton" in str(e) or "unit" in str(e), str(e)
            counts["own error"] += 1
        except Exception as e:  # noqa: BLE001 - what the fuzz test is looking for
            counts["other"] += 1
            others.append(f"{path.name}: {type(e).__name__}: {e}")
        if k % 8 == 1:  # every reading command, in-process: exit 0, or 2 with one line naming the file
            out = tmp_path / "out.bvh"
            cmds = [["bvh", "info", str(path)], ["bvh", "positions", str(path), "--out", str(tmp_path / "p.npy")],
                    ["bvh", "validate", str(path)]]
            if parsed and k % 24 == 1:
                cmds.append(["bvh", "retarget", str(path), "--out", str(out)])
            for argv in cmds:
                rc = main(argv)
                cap = capsys.readouterr()
                err = cap.err
                if argv[1] == "validate":  # reports bad files on stdout, by name, and exits 2
                    if (rc == 2) != (f"bad: {path}" in cap.out) or rc not in (0, 2) or (rc == 2) == parsed:
                        others.append(f"{argv}: exit {rc}: {cap.out[-300:]}")
                elif rc == 0 and argv[1] == "retarget":
                    back = read_bvh(out)  # what the writer emits, its reader takes
                    assert np.isfinite(back.motion).all()
                    commands["retargeted"] += 1
                elif rc != 0 and not (rc == 2 and err.count("\n") == 1 and "mofusion: error: " in err
                                      and "Traceback" not in err):
                    others.append(f"{argv}: exit {rc}: {err[-300:]}")
                commands["runs"] += 1
        path.unlink()
    with capsys.disabled():
        print(f"\nfuzz: {k} files in {time.monotonic() - t0:.1f} s: {counts}; commands {commands}")
    assert not others, others[:5]
    assert counts["parsed"] > 0 and counts["own error"] > 0 and commands["retargeted"] > 0
    # parse_bvh on in-memory bytes agrees with read_bvh on clean sources
    assert parse_bvh(raws[2]).names == sources[2].names


def test_parsed_fuzz_outputs_retarget_write_and_read_back(tmp_path):
    """Mutations that still parse (numbers changed in frame data) retarget, write, and read back."""
    from mofusion.run.retarget import retarget_file

    rng = np.random.default_rng(7)
    src = cmu_files()[2]
    d = read_bvh(src)
    d.motion = d.motion + rng.normal(0, 5, d.motion.shape) * (rng.random(d.motion.shape) < 0.01)
    from mofusion.formats.bvh import write_bvh

    f = tmp_path / "m.bvh"
    write_bvh(f, d)
    res = retarget_file(f, tmp_path / "o.bvh")
    back = read_bvh(tmp_path / "o.bvh")
    assert np.isfinite(back.motion).all() and back.num_frames == d.num_frames
    assert res.report.mean_angle < 10
