"""The denoiser: preset sizes, padding, per-token steps, the condition gate."""

from __future__ import annotations

import pytest
import torch

from mofusion.motion.features import FeatureSpec
from mofusion.nn import ConditionTokens, Denoiser, preset
from mofusion.nn.denoiser import DenoiserConfig

D = FeatureSpec(22).dim


@pytest.mark.parametrize("name,lo,hi", [("tiny", 2e6, 5e6), ("small", 45e6, 55e6), ("paper", 225e6, 275e6)])
def test_preset_parameter_counts(name, lo, hi):
    with torch.device("meta"):
        n = Denoiser(preset(name), D).num_parameters()
    assert lo <= n <= hi, n
    if name == "paper":
        assert abs(n - 250e6) / 250e6 < 0.10


def _model(**kw):
    torch.manual_seed(0)
    return Denoiser(preset("tiny", layers=2, width=64, heads=4, ffn=128, **kw), D).eval()


def test_width_comes_from_the_feature_spec():
    m = Denoiser(preset("tiny", layers=1, width=32, heads=2, ffn=64), FeatureSpec(31).dim)
    assert m.in_proj.in_features == FeatureSpec(31).dim == m.out_proj.out_features


def test_padding_does_not_change_real_frames():
    m = _model()
    x = torch.randn(1, 10, D)
    t = torch.tensor([37])
    alone = m(x, t, torch.ones(1, 10, dtype=torch.bool))
    padded = torch.cat([x, torch.randn(1, 6, D)], 1)
    mask = torch.zeros(1, 16, dtype=torch.bool)
    mask[:, :10] = True
    out = m(padded, t, mask)
    assert torch.allclose(out[:, :10], alone, atol=1e-5)


def test_batched_equals_unbatched_and_per_token_steps():
    m = _model()
    x = torch.randn(3, 12, D)
    t = torch.tensor([1, 100, 200])
    mask = torch.ones(3, 12, dtype=torch.bool)
    batched = m(x, t, mask)
    for b in range(3):
        assert torch.allclose(batched[b], m(x[b:b + 1], t[b:b + 1], mask[b:b + 1])[0], atol=1e-5)
    # one step per token: equal to per-sample when all tokens share it; step 0 rows differ
    per_tok = m(x, t[:, None].expand(3, 12), mask)
    assert torch.allclose(per_tok, batched, atol=1e-6)
    tt = t[:, None].expand(3, 12).clone()
    tt[:, :4] = 0
    assert not torch.allclose(m(x, tt, mask), batched)


def test_dropped_condition_is_gated_and_never_nan():
    m = _model(cond_dim=16)
    x = torch.randn(3, 8, D)
    t = torch.tensor([5, 50, 150])
    mask = torch.ones(3, 8, dtype=torch.bool)
    tokens = torch.randn(3, 4, 16)
    cmask = torch.ones(3, 4, dtype=torch.bool)
    cmask[2] = False  # sample 2 has no valid token at all (SDPA would return NaN for it)
    keep = torch.tensor([True, False, True])
    out = m(x, t, mask, ConditionTokens(tokens, cmask, keep))
    assert torch.isfinite(out).all()
    none = m(x, t, mask, None)
    # dropped (1) and empty (2) samples equal the unconditional output; the kept one differs
    assert torch.allclose(out[1:], none[1:], atol=1e-6) and not torch.allclose(out[0], none[0])
    # gradients flow through the kept condition only
    m.train()
    tok = tokens.clone().requires_grad_(True)
    m(x, t, mask, ConditionTokens(tok, cmask, keep)).sum().backward()
    assert tok.grad[0].abs().sum() > 0 and tok.grad[1].abs().sum() == 0 and tok.grad[2].abs().sum() == 0


def test_known_step_row_initialisation():
    m = _model()
    assert m.init_known_step_from_first() and torch.equal(m.step_embedding.weight[0], m.step_embedding.weight[1])
    m.train()
    m(torch.randn(1, 4, D), torch.zeros(1, 4, dtype=torch.long), torch.ones(1, 4, dtype=torch.bool))
    assert bool(m.known_step_trained) and not m.init_known_step_from_first()


def test_the_frame_aligned_path_starts_as_a_no_op_and_then_reads_each_frame():
    """frame_cond: frame k's condition token is projected and added to motion token k. Zero-initialised, a
    backbone gains it without changing; once trained, frame k's token moves frame k's output most."""
    from mofusion.nn import ConditionTokens

    torch.manual_seed(0)
    cfg = DenoiserConfig(layers=1, heads=2, width=32, ffn=64, cond_dim=16)
    plain = Denoiser(cfg, 30)
    framed = Denoiser(DenoiserConfig(**{**cfg.__dict__, "frame_cond": True}), 30)
    missing = framed.load_state_dict(plain.state_dict(), strict=False).missing_keys
    assert sorted(missing) == ["frame_proj.bias", "frame_proj.weight"]
    x, t = torch.randn(2, 8, 30), torch.full((2,), 50)
    tok = torch.randn(2, 8, 16)
    c = ConditionTokens(tok, torch.ones(2, 8, dtype=torch.bool), torch.ones(2, dtype=torch.bool), frame=tok)
    with torch.no_grad():
        assert torch.equal(framed(x, t, None, c), plain(x, t, None, c))  # zero-initialised: exactly the same
        framed.frame_proj.weight.normal_()
        base = framed(x, t, None, c)
        bumped = tok.clone()
        bumped[:, 3] += 1.0
        moved = framed(x, t, None, ConditionTokens(tok, c.mask, c.keep, frame=bumped)) - base
    per_frame = moved.abs().sum(-1)
    assert bool((per_frame.argmax(1) == 3).all())  # the additive path is local in time
