"""Alternating control: gamma = inf and gamma = 0 are exactly the single signals, the draws are seeded and
follow p_t = (t / T) ** gamma, and guidance applies to the drawn signal."""

from __future__ import annotations

import math

import pytest
import torch

from mofusion.nn import ConditionTokens
from mofusion.tasks.alternating import AlternatingControl


@pytest.fixture(scope="module")
def text_model(tiny_text_ckpt):
    from mofusion.stages.checkpoint import load_stage

    m = load_stage(tiny_text_ckpt, expect="pretrain")
    m.path = tiny_text_ckpt
    return m


A = ["a person walks forward", "a person walks forward"]
B = ["a person dances to a fast beat", "a person waves the right hand"]


def _draw(m, **kw):
    return m.sample(2, 12, steps=8, generator=torch.Generator().manual_seed(5), **kw)


@pytest.mark.parametrize("w", [1.0, 2.5])
def test_gamma_inf_and_zero_are_the_single_signals_exactly(text_model, w):
    m = text_model
    assert torch.equal(_draw(m, text=A, fine_text=B, gamma=math.inf, guidance=w), _draw(m, text=B, guidance=w))
    assert torch.equal(_draw(m, text=A, fine_text=B, gamma=0.0, guidance=w), _draw(m, text=A, guidance=w))
    mixed = _draw(m, text=A, fine_text=B, gamma=1.0, guidance=w)
    assert not torch.equal(mixed, _draw(m, text=A, guidance=w)) and not torch.equal(mixed, _draw(m, text=B, guidance=w))


def test_draws_are_seeded_and_follow_the_schedule(text_model):
    m = text_model
    runs = []
    for _ in range(2):
        hooks = []
        x = _draw(m, text=A, fine_text=B, gamma=1.0, alternation_seed=3, hooks_out=hooks)
        runs.append((x, [(t, u.clone()) for t, u in hooks[0].draws]))
    assert torch.equal(runs[0][0], runs[1][0])
    assert all(t1 == t2 and torch.equal(u1, u2) for (t1, u1), (t2, u2) in zip(runs[0][1], runs[1][1]))
    ts = [t for t, _ in runs[0][1]]
    assert ts == sorted(ts, reverse=True) and len(ts) == 8  # one draw per model call, t from T down
    # many samples: the coarse fraction at step t is (t / T) ** gamma
    T = 200
    tok = lambda v: ConditionTokens(torch.full((4000, 3, 2), v), torch.ones(4000, 3, dtype=torch.bool),  # noqa: E731
                                    torch.ones(4000, dtype=torch.bool))
    h = AlternatingControl(tok(1.0), tok(2.0), gamma=2.0, T=T, seed=0)
    from mofusion.diffusion.samplers.base import StepContext

    for t in (200, 150, 50):
        _, c = h.before_model(StepContext(0, t, t - 1, (t,)), torch.zeros(4000, 1, 1), torch.zeros(1), None)
        frac = float((c.tokens[:, 0, 0] == 1.0).float().mean())
        assert frac == pytest.approx((t / T) ** 2, abs=0.03)
    assert h.probability(1) == pytest.approx(1 / T ** 2) and AlternatingControl(
        tok(1.0), tok(2.0), math.inf, T).probability(T) == 0.0
    with pytest.raises(ValueError, match="gamma"):
        AlternatingControl(tok(1.0), tok(2.0), -1.0, T)


def test_generate_mixes_two_texts_from_the_command_line(text_model, tmp_path, capsys):
    from mofusion.cli.main import main

    ck = str(text_model.path)
    common = ["--num", "1", "--steps", "2", "--seconds", "1", "--no-progress"]
    assert main(["generate", "--ckpt", ck, "--text", "a person walks", "--text-fine", "a person dances",
                 "--gamma", "1", "--out", str(tmp_path / "mix"), *common]) == 0
    assert len(list((tmp_path / "mix").glob("*.bvh"))) == 1
    assert main(["generate", "--ckpt", ck, "--text", "a person walks", "--gamma", "1", "--out",
                 str(tmp_path / "x"), *common]) == 2
    assert "needs a fine signal" in capsys.readouterr().err
    assert main(["generate", "--ckpt", ck, "--text", "a person walks", "--text-fine", "a person dances",
                 "--out", str(tmp_path / "y"), *common]) == 2
    assert "give --gamma too" in capsys.readouterr().err


def test_a_coarse_expert_reads_the_music_and_the_model_the_prompt(tiny_music_ckpt):
    """An expert that is the model itself gives the one-model alternation; gamma = 0 is the expert's own
    music-only sample and gamma = inf the model's prompt-only one, exactly; a mismatched expert is refused."""
    import copy

    from mofusion.errors import ConfigError
    from mofusion.stages.checkpoint import load_stage

    m = load_stage(tiny_music_ckpt, expect="pretrain")
    N = 12
    g = torch.Generator().manual_seed(0)
    music = (torch.rand(2, N, 35, generator=g), torch.ones(2, N, dtype=torch.bool))
    kw = dict(music=music, fine_text=B, guidance=2.0)
    same = copy.deepcopy(m)
    for seed in (0, 1):
        one = _draw(m, gamma=1.0, alternation_seed=seed, **kw)
        two = _draw(m, gamma=1.0, alternation_seed=seed, coarse_expert=same, **kw)
        assert torch.allclose(one, two, atol=1e-4)
    expert = copy.deepcopy(m)
    with torch.no_grad():
        for p in expert.backbone.denoiser.parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=g))
    expert.backbone.ema = None  # sample with the perturbed weights
    assert torch.equal(_draw(m, gamma=0.0, coarse_expert=expert, **kw), _draw(expert, music=music, guidance=2.0))
    assert torch.equal(_draw(m, gamma=math.inf, coarse_expert=expert, **kw), _draw(m, text=B, guidance=2.0))
    hooks: list = []
    mixed = _draw(m, gamma=1.0, coarse_expert=expert, hooks_out=hooks, **kw)
    assert not torch.allclose(mixed, _draw(m, gamma=1.0, **kw), atol=1e-3)  # the expert's steps count
    assert any(bool(u.any()) and not bool(u.all()) for _, u in hooks[0].draws)
    other = copy.deepcopy(m)
    other.backbone.norm_mean.add_(1.0)
    with pytest.raises(ConfigError, match="normalisation"):
        _draw(m, gamma=1.0, coarse_expert=other, **kw)
    with pytest.raises(ConfigError, match="alternating control only"):
        _draw(m, music=music, coarse_expert=expert)


def test_each_signal_is_guided_with_its_own_scale(text_model, tiny_music_ckpt):
    """``fine_guidance``: gamma = inf is the fine signal alone at its own scale and gamma = 0 the coarse one at
    ``guidance``, exactly, with one model and with a coarse expert; equal scales are the one-scale run."""
    import copy

    from mofusion.stages.checkpoint import load_stage

    m = text_model
    assert torch.equal(_draw(m, text=A, fine_text=B, gamma=math.inf, guidance=1.5, fine_guidance=4.0),
                       _draw(m, text=B, guidance=4.0))
    assert torch.equal(_draw(m, text=A, fine_text=B, gamma=0.0, guidance=1.5, fine_guidance=4.0),
                       _draw(m, text=A, guidance=1.5))
    assert torch.equal(_draw(m, text=A, fine_text=B, gamma=1.0, guidance=2.0, fine_guidance=2.0),
                       _draw(m, text=A, fine_text=B, gamma=1.0, guidance=2.0))
    hooks: list = []
    x = _draw(m, text=A, fine_text=B, gamma=1.0, guidance=1.5, fine_guidance=4.0, hooks_out=hooks)
    assert any(not bool(u.all()) for _, u in hooks[0].draws)  # some fine steps, where the scale differs
    assert not torch.equal(x, _draw(m, text=A, fine_text=B, gamma=1.0, guidance=1.5, fine_guidance=1.5))
    from mofusion.errors import ConfigError

    with pytest.raises(ConfigError, match="give gamma too"):
        _draw(m, text=A, fine_guidance=4.0)
    # with a coarse expert (the music read by another model), the prompt at its own scale
    mm = load_stage(tiny_music_ckpt, expect="pretrain")
    g = torch.Generator().manual_seed(0)
    music = (torch.rand(2, 12, 35, generator=g), torch.ones(2, 12, dtype=torch.bool))
    expert = copy.deepcopy(mm)
    kw = dict(music=music, fine_text=B, guidance=2.0, coarse_expert=expert)
    assert torch.equal(_draw(mm, gamma=math.inf, fine_guidance=3.5, **kw), _draw(mm, text=B, guidance=3.5))
    assert torch.equal(_draw(mm, gamma=0.0, fine_guidance=3.5, **kw), _draw(expert, music=music, guidance=2.0))


def test_generate_guides_the_fine_prompt_at_its_own_scale(text_model, tmp_path, capsys):
    """``--fine-guidance``: with --gamma inf the fine prompt alone at that scale, read back from the .npz; refused
    without --gamma."""
    import numpy as np

    from mofusion.cli.main import main

    ck = str(text_model.path)
    common = ["--num", "1", "--steps", "3", "--seconds", "1", "--no-progress"]
    assert main(["generate", "--ckpt", ck, "--text", "a person walks", "--text-fine", "a person dances",
                 "--gamma", "inf", "--guidance", "1.5", "--fine-guidance", "4", "--out", str(tmp_path / "mix"),
                 *common]) == 0
    assert main(["generate", "--ckpt", ck, "--text", "a person dances", "--guidance", "4", "--out",
                 str(tmp_path / "one"), *common]) == 0
    (a,), (b,) = sorted((tmp_path / "mix").glob("*.npz")), sorted((tmp_path / "one").glob("*.npz"))
    assert np.array_equal(np.load(a)["features"], np.load(b)["features"])
    assert "guidance 1.5 (4 at the fine steps)" in capsys.readouterr().out
    assert main(["generate", "--ckpt", ck, "--text", "a person walks", "--fine-guidance", "4",
                 "--out", str(tmp_path / "x"), *common]) == 2
    assert "give --gamma too" in capsys.readouterr().err


def test_the_coarse_anchor_adds_the_coarse_direction_at_the_fine_steps(text_model, tiny_music_ckpt):
    """``coarse_anchor`` = lambda: gamma = inf is the conjunction of both prompts at every step (Composable
    Diffusion's, as ``text_parts`` samples it); gamma = 0 is the coarse signal alone, untouched; a coarse
    expert with the model's own weights gives the one-model run; lambda needs gamma and a finite value."""
    import copy

    from mofusion.errors import ConfigError
    from mofusion.stages.checkpoint import load_stage

    m = text_model
    w = 1.5
    conj = _draw(m, text_parts=[B, A], guidance=w)  # x0_u + w (x0_B - x0_u) + w (x0_A - x0_u)
    assert torch.allclose(_draw(m, text=A, fine_text=B, gamma=math.inf, guidance=2.0, fine_guidance=w,
                                coarse_anchor=w), conj, atol=1e-5)
    assert torch.equal(_draw(m, text=A, fine_text=B, gamma=0.0, guidance=w, coarse_anchor=0.7),
                       _draw(m, text=A, guidance=w))
    plain = _draw(m, text=A, fine_text=B, gamma=1.0, guidance=w)
    assert torch.equal(_draw(m, text=A, fine_text=B, gamma=1.0, guidance=w, coarse_anchor=0.0), plain)
    assert not torch.allclose(_draw(m, text=A, fine_text=B, gamma=1.0, guidance=w, coarse_anchor=0.7), plain)
    for bad in (dict(text=A, coarse_anchor=0.5), dict(text=A, fine_text=B, gamma=1.0, coarse_anchor=math.nan)):
        with pytest.raises(ConfigError, match="coarse_anchor"):
            _draw(m, **bad)
    # a coarse expert (here the model's own weights): its direction at the fine steps, as with one model
    mm = load_stage(tiny_music_ckpt, expect="pretrain")
    g = torch.Generator().manual_seed(0)
    music = (torch.rand(2, 12, 35, generator=g), torch.ones(2, 12, dtype=torch.bool))
    kw = dict(music=music, fine_text=B, gamma=1.0, guidance=2.0, fine_guidance=3.0, coarse_anchor=0.8)
    hooks: list = []
    one = _draw(mm, hooks_out=hooks, **kw)
    assert any(bool(u.any()) and not bool(u.all()) for _, u in hooks[0].draws)  # calls with both kinds of draw
    assert torch.allclose(_draw(mm, coarse_expert=copy.deepcopy(mm), **kw), one, atol=1e-5)
    assert torch.equal(_draw(mm, coarse_expert=copy.deepcopy(mm), **{**kw, "gamma": 0.0}),
                       _draw(mm, music=music, guidance=2.0))


def test_generate_anchors_the_fine_steps_to_the_coarse_prompt(text_model, tmp_path, capsys):
    """``--coarse-anchor``: with --gamma inf, --fine-guidance w and --coarse-anchor w, the clip is the
    conjunction of both prompts at every step (``text_parts``, sampled here with the command's seed), read back
    from the .npz; refused without --gamma or with a non-finite weight."""
    import numpy as np

    from mofusion.cli.main import main

    ck, m = str(text_model.path), text_model
    common = ["--num", "1", "--steps", "3", "--seconds", "1", "--no-progress"]
    assert main(["generate", "--ckpt", ck, "--text", "a person walks", "--text-fine", "a person dances",
                 "--gamma", "inf", "--guidance", "2", "--fine-guidance", "1.5", "--coarse-anchor", "1.5",
                 "--out", str(tmp_path / "mix"), *common]) == 0
    assert "the coarse direction at the fine steps x1.5" in capsys.readouterr().out
    (a,) = sorted((tmp_path / "mix").glob("*.npz"))
    got = np.load(a)["features"]
    want = m.sample(1, got.shape[0], steps=3, generator=torch.Generator().manual_seed(0),
                    text_parts=[["a person dances"], ["a person walks"]], guidance=1.5)[0].float().numpy()
    assert np.allclose(got, want, atol=1e-4)
    for bad, why in ((["--coarse-anchor", "1"], "give --gamma too"),
                     (["--text-fine", "a person dances", "--gamma", "1", "--coarse-anchor", "nan"], "finite")):
        assert main(["generate", "--ckpt", ck, "--text", "a person walks", *bad, "--out", str(tmp_path / "x"),
                     *common]) == 2
        assert why in capsys.readouterr().err
