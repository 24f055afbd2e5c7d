"""The text-to-motion protocol: resampling, the oracle scores zero, mean motion, and best of k."""

from __future__ import annotations

import numpy as np
import pytest

from mofusion.evaluation import text2motion as t2m
from mofusion.skeleton import canonical_skeleton

SK = canonical_skeleton()


def _walker(N, fps, v=1.2, side=0.0):
    """A rest pose gliding forward (+Z) at v m/s (and sideways at ``side`` m/s): linear in time, so
    linear resampling is exact."""
    rest = SK.rest_positions()
    rest = rest - [0, rest[:, 1].min(), 0]
    t = np.arange(N)[:, None, None] / fps
    x = np.repeat(rest[None], N, 0)
    x[..., 2] += v * t[..., 0]
    x[..., 0] += side * t[..., 0]
    return x


def test_upsample_and_lengths():
    x = _walker(26, 12.5)
    up = t2m.upsample(x, 12.5, 100.0)
    assert up.shape[0] == 201 and np.allclose(up, _walker(201, 100.0))
    clip = t2m.TextClip("c", ("a person walks",), _walker(201, 100.0), 100.0)
    assert t2m.generation_length(clip) == 26


def test_the_oracle_scores_zero_and_best_of_k_finds_it():
    test = [t2m.TextClip(f"c{i}", ("walk",), _walker(121, 30.0, v=0.8 + 0.2 * i), 30.0) for i in range(3)]
    truth = {c.id: c for c in test}

    def oracle(texts, lengths):
        return [_walker(L, 12.5, v=0.8 + 0.2 * i) for i, L in enumerate(lengths)]

    r = t2m.evaluate(oracle, test, SK, k=1)
    assert all(v == pytest.approx(0.0, abs=1e-6) for v in r["@1"].values())
    calls = []

    def noisy(texts, lengths):  # the 3rd of 4 samples is the oracle, the others drift sideways
        calls.append(1)
        good = len(calls) == 3
        return [_walker(L, 12.5, v=0.8 + 0.2 * i, side=0.0 if good else 0.5) for i, L in enumerate(lengths)]

    r = t2m.evaluate(noisy, test, SK, k=4)
    assert r["@1"]["APE_root"] > 0.1 and r["@4"]["APE_root"] == pytest.approx(0.0, abs=1e-6)
    del truth


def test_mean_motion_of_one_clip_is_that_clip():
    clip = t2m.TextClip("c", ("walk",), _walker(61, 30.0), 30.0)
    mm = t2m.MeanMotion([clip], SK)
    r = t2m.evaluate(mm, [clip], SK, k=1)
    # the mean track is resampled through 64 knots: exact for linear motion
    assert r["@1"]["APE_joints"] == pytest.approx(0.0, abs=1e-6)


@pytest.mark.shared_data
def test_kit_clips_use_temos_joints():
    from tests.conftest import shared_path

    shared_path("kit-ml", "mmm-sample")
    train, test, skel = t2m.kit_text_clips()
    assert [c.id for c in train] == ["00001"] and test == []  # the shared sample: one training motion
    assert skel.num_joints == 21 and train[0].joints.shape == (378, 21, 3) and train[0].fps == pytest.approx(100.0)
    g = skel.groups
    assert [skel.joint_names[j] for j in g["left_leg"]][-2:] == ["L_Mrot", "L_Fx"]  # TEMOS's floor joints
    assert train[0].texts[0] == "A person is walking forwards."


def test_a_method_may_draw_its_k_samples_in_one_batch():
    test = [t2m.TextClip(f"c{i}", ("walk",), _walker(61, 30.0, v=1.0), 30.0) for i in range(2)]
    calls = {"one": 0, "k": 0}

    def method(texts, lengths):
        calls["one"] += 1
        return [_walker(L, 12.5, v=1.0) for L in lengths]

    def sample_k(texts, lengths, k):
        calls["k"] += 1
        return [[_walker(L, 12.5, v=1.0) for L in lengths] for _ in range(k)]

    plain = t2m.evaluate(method, test, SK, k=3)
    method.sample_k = sample_k
    batched = t2m.evaluate(method, test, SK, k=3)
    assert calls == {"one": 3, "k": 1} and batched == plain
