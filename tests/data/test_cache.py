"""The prepared-corpus cache: keyed, atomic, and honest about bad input."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from mofusion.data import cache as cache_mod
from mofusion.data.cache import PrepareOptions, PreparedCorpus, format_summary, prepare
from mofusion.data.config import source_config
from mofusion.data.source import DataError
from tests.conftest import shared_path, write_lafan1_like


def _opts(tmp_path, **kw):
    return PrepareOptions(cache_dir=str(tmp_path / "cache"), progress=False, workers=0, **kw)


def _folder(tmp_path, n=3):
    root = tmp_path / "clips"
    for i in range(n):
        write_lafan1_like(root / f"walk{i}_subject1.bvh", seed=i, frames=60)
    return root


def test_builtin_prepare_is_cached_and_reused(tmp_path, monkeypatch):
    cfg = source_config("builtin", {"num_clips": 20})
    c1 = prepare("builtin", cfg, _opts(tmp_path))
    assert isinstance(c1, PreparedCorpus) and len(c1) == 20
    assert c1.features.dtype == np.float32 and c1.features.shape[1] == c1.spec.dim == 204
    assert c1.summary["clips"] == 20 and c1.summary["skipped"] == 0
    # the dance clips' beat tracks are real WAV files and sit in music.npy
    dances = [c for c in c1.clips if c.id.startswith("dance")]
    assert dances and all((c1.path / "audio" / f"{c.id}.wav").exists() for c in dances)
    assert c1.music is not None and dances[0].music_length > 0
    calls = []
    monkeypatch.setattr(cache_mod, "_build", lambda *a, **k: calls.append(a) or None)
    c2 = prepare("builtin", cfg, _opts(tmp_path))
    assert c2.path == c1.path and not calls
    # another option is another key, so it is rebuilt, never reused
    c3 = prepare("builtin", cfg, _opts(tmp_path, fps=30.0))
    assert calls and c3 is None


def test_changed_file_rebuilds(tmp_path):
    root = _folder(tmp_path)
    cfg = source_config("bvh_folder", {"root": str(root)})
    c1 = prepare("bvh_folder", cfg, _opts(tmp_path))
    f = root / "walk1_subject1.bvh"
    write_lafan1_like(f, seed=42, frames=80)
    os.utime(f, ns=(f.stat().st_atime_ns, f.stat().st_mtime_ns + 10**9))
    c2 = prepare("bvh_folder", cfg, _opts(tmp_path))
    assert c2.path != c1.path
    lengths = {c.id: c.length for c in c2.clips}
    assert lengths["walk1_subject1"] > {c.id: c.length for c in c1.clips}["walk1_subject1"]


def test_interrupted_prepare_leaves_nothing_trusted(tmp_path, monkeypatch):
    cfg = source_config("builtin", {"num_clips": 10})
    real_save = np.save

    def boom(path, arr, *a, **k):
        if str(path).endswith("features.npy"):
            raise KeyboardInterrupt  # as if the user pressed Ctrl-C mid-write
        return real_save(path, arr, *a, **k)

    monkeypatch.setattr(cache_mod.np, "save", boom)
    with pytest.raises(KeyboardInterrupt):
        prepare("builtin", cfg, _opts(tmp_path))
    root = tmp_path / "cache"
    assert not [p for p in root.iterdir() if p.is_dir()]  # no final dir, no temp dir
    monkeypatch.setattr(cache_mod.np, "save", real_save)
    c = prepare("builtin", cfg, _opts(tmp_path))
    assert len(c) == 10


def test_mixed_good_and_broken_files(tmp_path):
    root = _folder(tmp_path, n=4)
    good = sorted(p.stem for p in root.glob("*.bvh"))
    text = (root / "walk0_subject1.bvh").read_text()
    (root / "truncated.bvh").write_text(text[: len(text) * 2 // 3])
    (root / "junk.bvh").write_bytes(os.urandom(4096))
    (root / "model.fbx").write_bytes(b"Kaydara FBX Binary  \x00" + os.urandom(100))
    (root / "notes.txt").write_text("a note, not a clip")
    cfg = source_config("bvh_folder", {"root": str(root)})
    c = prepare("bvh_folder", cfg, _opts(tmp_path))
    assert sorted(r.id for r in c.clips) == good
    s = c.summary
    assert s["clips"] == 4 and s["skipped"] == 3
    why = dict(s["skipped_clips"])
    assert set(why) == {"truncated", "junk", "model"}
    assert "truncated.bvh:" in why["truncated"] and "junk.bvh" in why["junk"]
    assert "not a BVH file (extension .fbx)" in why["model"]
    text = format_summary(s)
    assert "4 clips read, 3 skipped" in text and "model: " in text
    # strict: the first bad file is an error; nothing is written and the saved corpus survives
    with pytest.raises(DataError, match="clip '(junk|model|truncated)' cannot be read.*strict=true; nothing was written"):
        prepare("bvh_folder", cfg, _opts(tmp_path, strict=True), force=True)
    assert (c.path / "index.json").exists() and len(PreparedCorpus(c.path)) == 4


def test_parallel_prepare_matches_serial(tmp_path):
    cfg = source_config("builtin", {"num_clips": 24})
    a = prepare("builtin", cfg, PrepareOptions(cache_dir=str(tmp_path / "a"), progress=False, workers=0))
    b = prepare("builtin", cfg, PrepareOptions(cache_dir=str(tmp_path / "b"), progress=False, workers=2))
    assert [c.id for c in a.clips] == [c.id for c in b.clips]
    assert np.array_equal(np.asarray(a.features), np.asarray(b.features))


@pytest.mark.shared_data
@pytest.mark.slow
def test_prepare_shared_bandai(bandai_cache_root):
    shared_path("bandai-namco")
    c = prepare("bandai", source_config("bandai"), PrepareOptions(cache_dir=str(bandai_cache_root / "cache"),
                                                                  progress=False))
    assert c.summary["clips"] == 594 and c.summary["skipped"] == 0
    assert c.skeleton_id == "canonical" and c.features.shape[1] == 204
    # 98,589 frames at 30 fps -> about 41,000 at 12.5 fps
    assert 40_000 < c.features.shape[0] < 42_000


def test_strict_refuses_a_cache_that_skipped(tmp_path):
    root = _folder(tmp_path)
    (root / "junk.bvh").write_bytes(os.urandom(512))
    cfg = source_config("bvh_folder", {"root": str(root)})
    c = prepare("bvh_folder", cfg, _opts(tmp_path))
    assert c.summary["skipped"] == 1
    with pytest.raises(DataError, match="skipped 1 clips.*junk.*strict=true needs every clip readable"):
        prepare("bvh_folder", cfg, _opts(tmp_path, strict=True))


def test_labels_file_contents_are_in_the_key(tmp_path):
    root = _folder(tmp_path)
    (root / "labels.csv").write_text("file,text\nwalk0_subject1,a person walks\n")
    cfg = source_config("bvh_folder", {"root": str(root), "labels_csv": str(root / "labels.csv")})
    c1 = prepare("bvh_folder", cfg, _opts(tmp_path))
    f = root / "labels.csv"
    f.write_text("file,text\nwalk0_subject1,a person strolls\n")
    os.utime(f, ns=(f.stat().st_atime_ns, f.stat().st_mtime_ns + 10**9))
    c2 = prepare("bvh_folder", cfg, _opts(tmp_path))
    assert c2.path != c1.path
    assert {c.id: c.texts for c in c2.clips}["walk0_subject1"] == ["a person strolls"]


def test_two_rigs_parallel_equals_serial(tmp_path):
    """Plans for rigs the first sample misses are fitted from that rig's clips, not per worker."""
    root = tmp_path / "clips"
    for i in range(12):
        write_lafan1_like(root / f"a{i:02d}.bvh", seed=i, frames=40, name="rig-a")
    for i in range(12):  # a second rig: the same names, longer bones
        p = write_lafan1_like(root / f"b{i:02d}.bvh", seed=100 + i, frames=40, name="rig-b")
        text = p.read_text().replace("OFFSET 0.000000 -42.000000 0.000000", "OFFSET 0.000000 -47.000000 0.000000")
        p.write_text(text)
    cfg = source_config("bvh_folder", {"root": str(root)})
    a = prepare("bvh_folder", cfg, PrepareOptions(cache_dir=str(tmp_path / "s"), progress=False, workers=0))
    b = prepare("bvh_folder", cfg, PrepareOptions(cache_dir=str(tmp_path / "p"), progress=False, workers=2))
    assert a.summary["rigs"] == 2 and a.summary["clips"] == 24
    assert np.array_equal(np.asarray(a.features), np.asarray(b.features))


@pytest.mark.shared_data
def test_shared_music_is_stored_once(tmp_path):
    import pickle

    music = shared_path("music", "Kevin_MacLeod_-_Vibe_Ace.ogg")
    (tmp_path / "a" / "motions").mkdir(parents=True)
    (tmp_path / "a" / "wav").mkdir()
    os.symlink(music, tmp_path / "a" / "wav" / "mBR0.ogg")
    poses = np.zeros((60, 72))
    for k in range(3):
        with open(tmp_path / "a" / "motions" / f"gBR_sBM_cAll_d0{k}_mBR0_ch0{k}.pkl", "wb") as f:
            pickle.dump({"smpl_poses": poses, "smpl_trans": np.zeros((60, 3)) + [0, 0.9, 0],
                         "smpl_scaling": np.array([1.0])}, f)
    c = prepare("aistpp", source_config("aistpp", {"root": str(tmp_path / "a")}), _opts(tmp_path))
    starts = {r.music_start for r in c.clips}
    assert len(c.clips) == 3 and starts == {0} and c.music.shape[0] == c.clips[0].music_length


def test_native_accepts_one_hierarchy_with_per_clip_bone_lengths(tmp_path):
    """Bandai-Namco's performers differ in bone lengths (8 rigs), not in joints: native mode takes them."""
    root = tmp_path / "clips"
    for i in range(3):
        write_lafan1_like(root / f"a{i}.bvh", seed=i, frames=40)
        p = write_lafan1_like(root / f"b{i}.bvh", seed=10 + i, frames=40)
        p.write_text(p.read_text().replace("OFFSET 0.000000 -42.000000 0.000000", "OFFSET 0.000000 -47.000000 0.000000"))
    c = prepare("bvh_folder", source_config("bvh_folder", {"root": str(root)}), _opts(tmp_path, skeleton="native"))
    assert c.summary["clips"] == 6 and c.summary["rigs"] == 2 and c.skeleton.num_joints == 22
    assert c.skeleton_id.startswith("bvh_folder-")


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            pass
    return out


def test_killed_prepare_never_blocks_the_next_one(tmp_path):
    """SIGKILL a prepare while its worker pool runs: the workers die with it, the lock is free, the next
    prepare finishes in time and reports the unfinished build folder of the dead one it removed."""
    import signal
    import subprocess
    import sys
    import time

    root = tmp_path / "clips"
    for i in range(40):
        write_lafan1_like(root / f"walk{i}_subject1.bvh", seed=i, frames=400)
    cache = tmp_path / "cache"
    cmd = [sys.executable, "-m", "mofusion", "data", "prepare", "bvh_folder", f"root={root}",
           f"cache_dir={cache}", "prepare_workers=2"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    workers: list[int] = []
    while time.monotonic() < deadline and len(workers) < 2 and p.poll() is None:
        workers = [c for c in _children(p.pid)]
        time.sleep(0.05)
    assert len(workers) >= 2, "the worker pool never started"
    locks = list(cache.glob(".bvh_folder-*.lock"))
    assert locks and cache_mod.lock_holder(locks[0]) == p.pid  # the holder is named, and it is the parent
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=10)
    time.sleep(1.0)
    assert not [w for w in workers if Path(f"/proc/{w}").exists() and "zombie" not in
                Path(f"/proc/{w}/status").read_text().lower()], "workers outlived their parent"
    assert cache_mod.lock_holder(locks[0]) is None
    # a build folder left by a dead prepare (its PID is gone) is removed and reported
    key = locks[0].name[len(".bvh_folder-"):-len(".lock")]
    (cache / f".tmp-bvh_folder-{key}-999999999").mkdir()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "removed 1 unfinished build folder" in r.stderr and "999999999" in r.stderr
    assert not (cache / f".tmp-bvh_folder-{key}-999999999").exists()
    assert (cache / f"bvh_folder-{key}" / "index.json").exists()


def test_cache_list_and_clean_respect_live_locks(tmp_path, capsys):
    import subprocess
    import sys

    from mofusion.cli.main import main

    cfg = source_config("builtin", {"num_clips": 12})
    corpus = prepare("builtin", cfg, _opts(tmp_path))
    cache = tmp_path / "cache"
    (cache / ".tmp-builtin-deadbeef-999999999").mkdir()  # a build of a process that is gone
    (cache / "orphan-1234").mkdir()
    held = cache / f".builtin-{corpus.key}.lock"
    # a live process holds the corpus's lock: neither it nor its corpus may go
    holder = subprocess.Popen([sys.executable, "-c", "import fcntl, sys, time; f = open(sys.argv[1], 'a+'); "
                               "fcntl.lockf(f, fcntl.LOCK_EX); f.write('1'); f.flush(); print('held', flush=True); "
                               "time.sleep(60)", str(held)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        assert main(["data", "cache", "list", "--cache-dir", str(cache)]) == 0
        out = capsys.readouterr().out
        assert "corpus" in out and "12 clips" in out and "held by live process" in out and "gone" in out
        assert main(["data", "cache", "clean", "--cache-dir", str(cache), "--all", "--dry-run"]) == 0
        out = capsys.readouterr().out
        assert "would remove 2 entries" in out and "orphan-1234" in out and ".tmp-builtin" in out
        assert (cache / "orphan-1234").exists()  # a dry run removes nothing
        assert main(["data", "cache", "clean", "--cache-dir", str(cache), "--all"]) == 0
        assert "removed 2 entries" in capsys.readouterr().out
        assert corpus.path.exists() and held.exists() and not (cache / "orphan-1234").exists()
    finally:
        holder.kill()
        holder.wait()
    # the holder is gone: its lock is free, and --all now takes the corpus too
    assert main(["data", "cache", "clean", "--cache-dir", str(cache), "--all"]) == 0
    assert "removed 2 entries" in capsys.readouterr().out and not corpus.path.exists() and not held.exists()
