"""The zero-shot benchmark scripts (editing, IK) end to end on one shared clip with a tiny checkpoint."""

from __future__ import annotations

import json

from tests.conftest import shared_path
from tests.evaluation.test_recognition import _script


def test_ik_benchmark_runs_every_case_and_method(tmp_path, tiny_text_ckpt):
    root = shared_path("bandai-namco")
    out = tmp_path / "ik.md"
    assert _script("ik").main(["--ckpt", str(tiny_text_ckpt), "--limit", "1", "--seconds", "1", "--iters", "20",
                               "--steps", "2", "--boots", "10", "--root", str(root), "--out", str(out)]) == 0
    res = json.loads(out.with_suffix(".json").read_text())
    assert set(res["per_clip"]) == {"full", "sparse"}
    assert set(res["per_clip"]["full"]) == {"prior", "rest", "random"}
    assert "full_geodesic_reduction_vs_random" in res and "sparse_free_cm_reduction_vs_rest" in res


def test_edit_benchmark_reconstruction_rows(tmp_path, tiny_text_ckpt):
    root = shared_path("bandai-namco")
    out = tmp_path / "edit.md"
    assert _script("edit").main(["--ckpt", str(tiny_text_ckpt), "--limit", "3", "--steps", "2", "--boots", "10",
                                 "--root", str(root), "--out", str(out)]) == 0
    res = json.loads(out.with_suffix(".json").read_text())
    assert {"left arm", "legs"} <= set(res) and res["left arm"]["interp_cm"] > 0
    assert "| left arm |" in out.read_text()
