"""Zero-shot in-betweening: a pretraining checkpoint never fine-tuned fills a gap by vanilla in-painting."""

from __future__ import annotations

import numpy as np
import pytest

from mofusion.cli.main import main


def test_inbetween_command_on_a_pretraining_checkpoint(tmp_path, tiny_text_ckpt, capsys):
    from mofusion.data import procedural as P
    from mofusion.formats.bvh_motion import save_bvh
    from mofusion.motion.features import resample
    from tests.bvh_oracle import world_by_name

    clip = P.generate(P.clip_spec(0, 0), fps=30.0).motion  # a walk
    src = tmp_path / "walk.bvh"
    save_bvh(src, resample(clip, 12.5))  # the checkpoint's rate
    out = tmp_path / "filled.bvh"
    assert main(["inbetween", "--ckpt", str(tiny_text_ckpt), "--bvh", str(src), "--keep", "0-9,25-40", "--steps", "3",
                 "--out", str(out)]) == 0
    assert "vanilla, 3 steps" in capsys.readouterr().out
    a, b = world_by_name(src), world_by_name(out)
    for n in a:
        np.testing.assert_allclose(b[n][list(range(10)) + list(range(25, 41))],
                                   a[n][list(range(10)) + list(range(25, 41))], atol=1e-3, err_msg=n)
    assert max(np.abs(b[n][10:25] - a[n][10:25]).max() for n in a) > 1e-3  # the gap was re-synthesised
    assert main(["inbetween", "--ckpt", str(tiny_text_ckpt), "--bvh", str(src), "--keep", "0-9,25-40", "--post",
                 "delta", "--steps", "3", "--out", str(out)]) == 0
    assert main(["inbetween", "--ckpt", str(tiny_text_ckpt), "--bvh", str(src), "--keep", "0-9,25-40", "--post",
                 "repaint", "--out", str(out)]) == 2
    assert "vanilla or delta" in capsys.readouterr().err


def test_gap_roots_are_integrated_from_the_velocities_and_close_on_the_next_known_frame():
    """A straight walk at 1 m/s along +Z whose gap roots were scrambled: re-integration restores them."""
    import torch

    from mofusion.data import procedural as P
    from mofusion.motion.features import FeatureSpec, encode
    from mofusion.tasks.inbetween import integrated_gap_roots

    m = P.generate(P.clip_spec(0, 0), fps=30.0).motion
    x = encode(m).double()[None, :40]
    spec = FeatureSpec(22)
    known = torch.ones(1, 40, dtype=torch.bool)
    known[0, 10:30] = False
    bad = x.clone()
    bad[0, 10:30, 0] += 3.0  # metres of drift in x
    bad[0, 10:30, 2] -= 2.0
    fixed = integrated_gap_roots(bad, known, m.skeleton, 30.0)
    err = (fixed[0, 10:30, [0, 2]] - x[0, 10:30, [0, 2]]).abs().max()
    assert float(err) < 0.02  # the encoder's own velocities integrate back to its trajectory
    assert torch.equal(fixed[0, known[0]], bad[0, known[0]])
    assert torch.equal(fixed[..., 3:], bad[..., 3:]) and torch.equal(fixed[..., 1], bad[..., 1])
