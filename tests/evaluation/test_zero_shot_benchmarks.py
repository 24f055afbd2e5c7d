"""The zero-shot benchmark scripts (editing, IK) end to end on one shared clip with a tiny checkpoint."""

from __future__ import annotations

import json

import pytest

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
    assert res["left arm"]["speed_ratio"] > 0 and len(res["per_clip"]["legs"]["edit_speed"]) == len(res["clips"])
    assert "| left arm |" in out.read_text()


def test_part_speed_is_the_mean_joint_speed_over_the_range():
    import numpy as np

    part_speed = _script("edit").part_speed
    t = np.arange(20.0)[:, None, None]
    P = np.concatenate([t * np.array([0.1, 0.0, 0.0]), t * np.array([0.0, 0.3, 0.4])], 1)  # (20, 2, 3) per frame
    assert np.isclose(part_speed(P, 5, 9, 30.0), (0.1 + 0.5) / 2 * 30.0)
    P[7:] += np.array([1.0, 0.0, 0.0])  # a jump inside the range counts; one outside it would not
    assert part_speed(P, 5, 9, 30.0) > (0.1 + 0.5) / 2 * 30.0 and np.isclose(part_speed(P, 10, 15, 30.0), 9.0)


def test_text_cases_parse_and_name_real_contents_and_parts():
    from mofusion.formats.bvh_motion import load_bvh
    from mofusion.tasks.edit import select_joints

    edit = _script("edit")
    assert edit.parse_cases(" walk:left_arm:wave-left-hand ;run:legs:walk;") == [
        ("walk", "left_arm", "wave-left-hand"), ("run", "legs", "walk")]
    for bad in ("walk:left_arm", "walk::run", "a:b:c:d"):
        with pytest.raises(SystemExit, match="--cases"):
            edit.parse_cases(bad)
    # every named group is made of shipped cases; every case names a dataset-2 content and a part of its skeleton
    assert all(c in edit.TEXT_CASES for group in edit.NAMED.values() for c in group)
    data = shared_path("bandai-namco") / "dataset-2" / "data"
    skel = load_bvh(next(data.glob("dataset-2_walk_*_006.bvh"))).skeleton
    for base, part, want in edit.TEXT_CASES:
        assert any(data.glob(f"dataset-2_{base}_*_006.bvh")) and any(data.glob(f"dataset-2_{want}_*_006.bvh"))
        assert base != want and select_joints(skel, [part])[0]
