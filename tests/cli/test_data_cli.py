"""``mofusion data`` run as a user would."""

import subprocess
import sys


def run(*args, env=None):
    return subprocess.run([sys.executable, "-m", "mofusion", *args], capture_output=True, text=True, timeout=300,
                          env=env)


def test_prepare_builtin_prints_summary(tmp_path):
    r = run("data", "prepare", "builtin", "num_clips=28", f"cache_dir={tmp_path}", "prepare_workers=0")
    assert r.returncode == 0, r.stderr
    assert "builtin: 28 clips read, 0 skipped" in r.stdout and f"cache: {tmp_path}" in r.stdout
    assert "prepare builtin" in r.stderr  # the progress bar
    assert "builtin: cache built (key " in r.stdout
    r = run("data", "prepare", "builtin", "num_clips=28", f"cache_dir={tmp_path}")
    assert r.returncode == 0 and "28 clips read" in r.stdout and "builtin: cache reused (key " in r.stdout


def test_prepare_errors_are_one_line(tmp_path):
    r = run("data", "prepare", "bvh_folder", f"root={tmp_path / 'missing'}", f"cache_dir={tmp_path}")
    assert r.returncode == 2
    assert f"{tmp_path / 'missing'} does not exist; expected a folder of .bvh files" in r.stderr
    assert "Traceback" not in r.stderr
    r = run("data", "prepare", "builtin", "colour=blue", f"cache_dir={tmp_path}")
    assert r.returncode == 2 and "colour" in r.stderr and "valid keys" in r.stderr
    r = run("data", "list")
    assert r.returncode == 0 and "bandai" in r.stdout and "builtin" in r.stdout
