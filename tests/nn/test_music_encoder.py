"""The music encoder: frame-aligned tokens, masks, and a projection that trains while the text encoder
stays frozen."""

from __future__ import annotations

import pytest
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


def test_far_music_is_measured_per_group_and_warned_about_by_name(caplog):
    import logging

    from mofusion.formats.music import CHROMA, MFCC
    from mofusion.nn.encoders.music import FAR_Z
    from mofusion.run.pretrain import warn_far_music

    torch.manual_seed(0)
    enc = MusicEncoder(8)
    train = torch.randn(400, 35) * 2 + 3
    enc.fit(train)
    near = enc.farthest(train[:50])
    assert set(near) == {"envelope", "mfcc", "chroma"} and max(near.values()) < FAR_Z
    song = train[:50].clone()
    song[7, MFCC.start + 3] = enc.mean[MFCC.start + 3] + 9.0 * enc.std[MFCC.start + 3]
    song[9, CHROMA.start] = enc.mean[CHROMA.start] - 2.0 * enc.std[CHROMA.start]
    far = enc.farthest(song)
    assert abs(far["mfcc"] - 9.0) < 1e-4 and far["chroma"] < FAR_Z and far["envelope"] == near["envelope"]
    with caplog.at_level(logging.WARNING, logger="mofusion.run"):
        assert warn_far_music(enc, train[:50].numpy(), "near.ogg") == {}
        assert caplog.text == ""
        assert set(warn_far_music(enc, song.numpy(), "far.ogg")) == {"mfcc"}
    assert "far.ogg: its mfcc lie up to 9.0 standard deviations" in caplog.text


def test_a_fine_tunings_music_becomes_the_far_reference_and_the_standardisation_stays():
    """fit_reference moves only what farthest measures against; a state dict from before the reference existed
    loads with the standardisation as its reference, as it was measured then."""
    torch.manual_seed(0)
    enc = MusicEncoder(8)
    pre, real = torch.randn(400, 35) * 0.5 + 1.0, torch.randn(400, 35) * 3.0 + 4.0
    enc.fit(pre)
    assert torch.equal(enc.far_mean, enc.mean) and torch.equal(enc.far_std, enc.std)
    mean, std, x = enc.mean.clone(), enc.std.clone(), real[:20]
    before = enc.farthest(x)
    enc.fit_reference(torch.cat([pre, real]))
    assert torch.equal(enc.mean, mean) and torch.equal(enc.std, std)  # the projection reads the same inputs
    both = torch.cat([pre, real])
    assert torch.allclose(enc.far_mean, both.mean(0)) and torch.allclose(enc.far_std, both.std(0).clamp_min(0.1))
    z = ((x - both.mean(0)) / both.std(0).clamp_min(0.1)).abs()
    from mofusion.formats.music import CHROMA

    after = enc.farthest(x)
    assert after["chroma"] == pytest.approx(float(z[:, CHROMA].max()), rel=1e-5) and after["chroma"] < before["chroma"]
    old = {k: v for k, v in enc.state_dict().items() if not k.startswith("far_")}
    again = MusicEncoder(8)
    again.load_state_dict(old)  # strict: the missing reference is the standardisation
    assert torch.equal(again.far_mean, enc.mean) and torch.equal(again.far_std, enc.std)


def test_window_norm_ignores_a_songs_level_and_timbre_and_its_padding():
    import numpy as np

    from mofusion.formats.music import BEATS, CHROMA, MFCC
    from mofusion.nn.encoders.music import WINDOW_COLUMNS, window_standardise

    torch.manual_seed(0)
    feats = torch.randn(2, 12, 35) * 3 + 5
    mask = torch.ones(2, 12, dtype=torch.bool)
    mask[1, 9:] = False
    z = window_standardise(feats, mask)
    # the valid frames of each window: mean 0 and std 1 per column, as numpy computes them
    for b, n in ((0, 12), (1, 9)):
        ref = feats[b, :n, WINDOW_COLUMNS].numpy()
        want = (ref - ref.mean(0)) / ref.std(0)
        assert np.allclose(z[b, :n, WINDOW_COLUMNS].numpy(), want, atol=1e-5)
    assert torch.equal(z[1, 9:], feats[1, 9:]) and torch.equal(z[..., CHROMA], feats[..., CHROMA])
    const = feats.clone()
    const[0, :, MFCC.start] = 7.0  # a column constant over the window: centred, not divided by 0
    assert torch.all(window_standardise(const)[0, :, MFCC.start] == 0)

    enc = MusicEncoder(16, window_norm=True)
    enc.fit(feats.reshape(-1, 35))
    shifted = feats.clone()
    shifted[..., WINDOW_COLUMNS] = shifted[..., WINDOW_COLUMNS] * 4.0 - 30.0  # louder, another timbre
    a, _ = enc.encode_features(feats, mask)
    b, _ = enc.encode_features(shifted, mask)
    assert torch.allclose(a, b, atol=1e-4)  # the tokens see how the sound changes, not its level
    plain = MusicEncoder(16)
    plain.load_state_dict(enc.state_dict())
    assert not torch.allclose(plain.encode_features(feats, mask)[0], plain.encode_features(shifted, mask)[0])
    moved = feats.clone()
    moved[0, 3, BEATS] = 1 - moved[0, 3, BEATS]  # the corpus-standardised columns still count
    assert not torch.allclose(enc.encode_features(moved, mask)[0][0, 3], a[0, 3])
    # the far-music measure: the level the model never sees is not measured, chroma still is
    assert set(enc.farthest(shifted[0])) == {"chroma"} and set(plain.farthest(shifted[0])) == {"envelope", "mfcc", "chroma"}
    assert enc.farthest(shifted[0])["chroma"] == plain.farthest(shifted[0])["chroma"] == plain.farthest(feats[0])["chroma"]


def test_blanked_groups_standardise_to_zero_and_the_beats_are_never_blanked():
    import pytest

    from mofusion.formats.music import BEATS
    from mofusion.nn.encoders.music import BLANK_GROUPS

    torch.manual_seed(0)
    feats = torch.randn(3, 10, 35) * 2 + 3
    mask = torch.ones(3, 10, dtype=torch.bool)
    mask[2, 7:] = False
    drop = torch.tensor([[True, False, True, True], [False] * 4, [True, True, False, False]])
    for window_norm in (False, True):
        enc = MusicEncoder(16, window_norm=window_norm)
        enc.fit(torch.randn(200, 35) * 3 - 1)
        z, ref = enc.standardise(enc.blank(feats, drop), mask), enc.standardise(feats, mask)
        for b in range(3):
            for g, (name, sl) in enumerate(BLANK_GROUPS):
                part, want = z[b, : 7 if b == 2 else 10, sl], ref[b, : 7 if b == 2 else 10, sl]
                if drop[b, g]:
                    assert part.abs().max() < 1e-4, (window_norm, b, name)  # the projection gets nothing from it
                else:
                    assert torch.allclose(part, want, atol=1e-5), (window_norm, b, name)
        assert torch.equal(z[..., BEATS], ref[..., BEATS])  # the beat column is never a blanked group
    assert torch.equal(enc.blank(feats, torch.zeros(3, 4, dtype=torch.bool)), feats)
    with pytest.raises(ValueError, match=r"expected \(3, 4\)"):
        enc.blank(feats, drop[:, :2])


def test_beat_phase_is_the_place_in_each_beat_interval_and_starts_at_zero():
    import math

    from mofusion.formats.music import BEATS
    from mofusion.nn.encoders.music import PHASE_DIM, beat_phase

    feats = torch.zeros(4, 16, 35)
    feats[0, [2, 6, 12], BEATS] = 1  # intervals of 4 and 6 frames
    feats[1, [5], BEATS] = 1  # one beat: no period
    feats[2, [3, 7, 13], BEATS] = 1  # the beat at 13 lies in the padding
    feats[3, [1, 9], BEATS] = 0.4  # not a beat (the column is one-hot)
    mask = torch.ones(4, 16, dtype=torch.bool)
    mask[2, 11:] = False
    ph = beat_phase(feats, mask)
    assert ph.shape == (4, 16, PHASE_DIM)

    def want(n, beats):  # by hand: the interval around frame n, the first before the first beat, the last after
        k = max(0, min(len(beats) - 2, sum(b <= n for b in beats) - 1))
        return ((n - beats[k]) / (beats[k + 1] - beats[k])) % 1.0

    for b, beats in ((0, [2, 6, 12]), (2, [3, 7])):
        for n in range(16):
            a = 2 * math.pi * want(n, beats)
            ref = torch.tensor([math.sin(a), math.cos(a), math.sin(2 * a), math.cos(2 * a), 1.0])
            assert torch.allclose(ph[b, n], ref, atol=1e-5), (b, n)
    assert torch.allclose(ph[0, [2, 6, 12], 1], torch.ones(3)) and abs(float(ph[0, 4, 1]) + 1) < 1e-6  # half a beat
    assert not ph[1].any() and not ph[3].any()  # fewer than two beats: no phase, and the flag says so
    # the zero-initialised projection: exactly the plain encoder's tokens until it trains
    torch.manual_seed(0)
    feats[..., :BEATS] = torch.randn(4, 16, BEATS)
    plain, phased = MusicEncoder(8), MusicEncoder(8, beat_phase=True)
    phased.load_state_dict({**plain.state_dict(), **{f"phase_proj.{k}": v for k, v in phased.phase_proj.state_dict().items()}})
    assert plain.phase_proj is None and torch.equal(plain.encode_features(feats, mask)[0], phased.encode_features(feats, mask)[0])
    tok, _ = phased.encode_features(feats, mask)
    tok.sum().backward()
    assert phased.phase_proj.weight.grad.abs().sum() > 0  # and it trains


def test_beat_phase_rest_is_unknown_outside_the_windows_beats():
    """``ends="rest"``: the carried phase between a window's first and last beat (padding's beats not counted),
    zero before and after them, the flag too; an encoder with ``phase_ends="rest"`` reads it, and a bad value
    names itself."""
    from mofusion.formats.music import BEATS
    from mofusion.nn.encoders.music import beat_phase

    feats = torch.zeros(2, 16, 35)
    feats[0, [2, 6, 12], BEATS] = 1
    feats[1, [3, 7, 13], BEATS] = 1  # the beat at 13 lies in the padding
    mask = torch.ones(2, 16, dtype=torch.bool)
    mask[1, 11:] = False
    carry, rest = beat_phase(feats, mask), beat_phase(feats, mask, ends="rest")
    for b, (lo, hi) in enumerate(((2, 12), (3, 7))):
        inside = torch.zeros(16, dtype=torch.bool)
        inside[lo: hi + 1] = True
        assert torch.equal(rest[b, inside], carry[b, inside]) and not rest[b, ~inside].any()
        assert carry[b, ~inside, 4].eq(1).all()  # carried on, the flag set
    torch.manual_seed(0)
    feats[..., :BEATS] = torch.randn(2, 16, BEATS)
    a, r = MusicEncoder(8, beat_phase=True), MusicEncoder(8, beat_phase=True, phase_ends="rest")
    torch.nn.init.normal_(a.phase_proj.weight)
    r.load_state_dict(a.state_dict())
    ta, tr = a.encode_features(feats, mask)[0], r.encode_features(feats, mask)[0]
    assert torch.equal(ta[0, 2:13], tr[0, 2:13]) and not torch.allclose(ta[0, :2], tr[0, :2])
    with pytest.raises(ValueError, match="ends='none'"):
        beat_phase(feats, mask, ends="none")
    with pytest.raises(ValueError, match="phase_ends='none'"):
        MusicEncoder(8, beat_phase=True, phase_ends="none")
