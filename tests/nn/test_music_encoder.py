"""The music encoder: frame-aligned tokens, masks, and a projection that trains while the text encoder
stays frozen."""

from __future__ import annotations

import torch

from mofusion.data.batch import Conditions
from mofusion.nn.encoders import MusicEncoder
from mofusion.stages.common import condition_tokens


def test_tokens_are_frame_aligned_masked_and_the_projection_trains():
    torch.manual_seed(0)
    enc = MusicEncoder(16)
    feats = torch.randn(3, 10, 35)
    enc.fit(feats.reshape(-1, 35))
    feats[0, 4] = feats[0, 7]  # the same music at frames 4 and 7: tokens differ by the position code only
    mask = torch.ones(3, 10, dtype=torch.bool)
    mask[1, 6:] = False
    tok, m = enc.encode_features(feats, mask)
    assert tok.shape == (3, 10, 16) and torch.equal(m, mask) and not tok[1, 6:].any()
    from mofusion.nn.denoiser import sinusoid

    pe = sinusoid(10, 16)
    assert torch.allclose(tok[0, 4] - pe[4], tok[0, 7] - pe[7], atol=1e-5)
    cond = Conditions(text=None, music_features=feats, music_features_mask=mask)
    keep = torch.tensor([True, True, False])
    ct = condition_tokens(torch.nn.ModuleDict({"music": enc}), cond, keep)
    assert ct.tokens.shape == (3, 10, 16) and not ct.mask[2].any() and list(ct.keep) == [True, True, False]
    ct.tokens.sum().backward()
    assert enc.proj.weight.grad is not None and enc.proj.weight.grad.abs().sum() > 0
