"""The stages' behaviour is kept: golden losses and scores recorded by ``tests/golden/stages.py``."""

from __future__ import annotations

import json

import numpy as np

from tests.conftest import shared_path
from tests.golden.stages import GOLDEN, STEPS, compute


def test_stages_reproduce_their_golden_values(tmp_path):
    want = json.loads(GOLDEN.read_text())
    got = compute(tmp_path, shared_path("bandai-namco"))
    for stage in ("pretrain", "adapter_warmup", "finetune_inbetween"):
        assert len(got[stage]) == STEPS, stage
        np.testing.assert_allclose(got[stage], want[stage], rtol=0, atol=1e-6, err_msg=stage)
    assert got["n_test_windows"] == want["n_test_windows"]
    # the scores are float32 means over many windows and joints: CPUs with other kernels (AVX2 against AVX-512
    # or AMX) round their sums differently in the last bits (1.0e-6 relative seen on a 2-core AMD EPYC), so
    # 1e-5 relative, which any real change of behaviour exceeds by orders of magnitude
    for m, by_n in want["inbetween_scores"].items():
        for n, v in by_n.items():
            assert abs(got["inbetween_scores"][m][n] - v) <= 1e-5 * max(1.0, abs(v)), (m, n)
