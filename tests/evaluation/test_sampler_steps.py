"""benchmarks/sampler_steps.py's bookkeeping: seed intervals by hand, the paired ratio, the default's choice."""

from __future__ import annotations

import math

import numpy as np
import pytest

from benchmarks.sampler_steps import choose, paired_ratio, seed_interval


def test_seed_interval_by_hand():
    m, h = seed_interval([1.0, 2.0, 3.0])
    assert m == 2.0 and h == pytest.approx(4.303 * 1.0 / math.sqrt(3))
    assert math.isnan(seed_interval([0.5])[1])


def test_paired_ratio_is_the_ratio_of_means_with_a_covering_interval():
    rng = np.random.default_rng(0)
    ref = rng.uniform(1, 2, 200)
    est, lo, hi = paired_ratio(0.9 * ref, ref)
    assert est == pytest.approx(0.9) and lo == pytest.approx(0.9) and hi == pytest.approx(0.9)  # exactly proportional
    est, lo, hi = paired_ratio(ref + rng.normal(0, 0.3, 200), ref)
    assert lo < est < hi


def _row(l2q, seconds, ratio, ref="ancestral-200/delta"):
    return {"L2Q": {30: (l2q, 0.0)}, "seconds": seconds, "ratio_L2Q": None if ratio is None else (ratio, 0, 0),
            "reference": ref}


def test_choice_needs_the_margin_and_a_tenth_of_the_time():
    rows = {"ancestral-200/delta": _row(0.50, 100.0, None),
            "respaced-50/delta": _row(0.40, 25.0, 0.80),      # best, but a quarter of the time
            "respaced-10/delta": _row(0.45, 6.0, 0.90),
            "ddim-10/delta": _row(0.44, 6.0, 0.88),
            "ddim-5/delta": _row(0.60, 3.0, 1.20)}            # fast but worse than the margin
    assert choose(rows, 30) == "ddim-10/delta"
    del rows["ddim-10/delta"], rows["respaced-10/delta"]
    assert choose(rows, 30) is None
