"""Schedule, forward process and posterior against diffusers (our t = theirs + 1)."""

from __future__ import annotations

import pytest
import torch

diffusers = pytest.importorskip("diffusers")

from mofusion.diffusion import CosineSchedule  # noqa: E402

from tests.diffusion.reference import T, f64  # noqa: E402


def _ddpm():
    return f64(diffusers.DDPMScheduler(beta_schedule="squaredcos_cap_v2", prediction_type="sample",
                                       num_train_timesteps=T, clip_sample=False))


def test_tables_match_diffusers():
    s = CosineSchedule(T)
    d = _ddpm()
    assert s.alpha_bar.dtype == torch.float64 and s.alpha_bar[0] == 1.0
    assert torch.allclose(s.alpha_bar[1:], d.alphas_cumprod.double(), atol=1e-6)
    assert torch.allclose(s.betas[1:], d.betas.double(), atol=1e-6)


def test_q_sample_matches_and_t0_is_exact():
    s, d = CosineSchedule(T), _ddpm()
    g = torch.Generator().manual_seed(0)
    x0, noise = (torch.randn(4, 16, 7, generator=g, dtype=torch.float64) for _ in range(2))
    t = torch.tensor([1, 50, 150, 200])
    ours = s.q_sample(x0, t, noise)
    theirs = d.add_noise(x0, noise, t - 1)
    assert torch.allclose(ours, theirs, atol=1e-5)
    assert torch.equal(s.q_sample(x0, torch.zeros(4, dtype=torch.long), noise), x0)
    # per-token steps: token-wise the same as per-sample
    tt = torch.randint(0, T + 1, (4, 16), generator=g)
    per_tok = s.q_sample(x0, tt, noise)
    for b in range(4):
        for n in (0, 7, 15):
            one = s.q_sample(x0[b:b + 1, n:n + 1], tt[b:b + 1, n], noise[b:b + 1, n:n + 1])
            assert torch.allclose(per_tok[b, n], one[0, 0])
    assert torch.equal(per_tok[tt == 0], x0[tt == 0])


def test_posterior_matches_diffusers_and_passes_known_tokens():
    s, d = CosineSchedule(T), _ddpm()
    g = torch.Generator().manual_seed(1)
    x0, xt = (torch.randn(2, 5, 3, generator=g, dtype=torch.float64) for _ in range(2))
    for t in (1, 2, 37, 200):
        mean, var = s.posterior(xt, x0, torch.full((2,), t))
        # diffusers: prev = mean + std * z; recover mean with z = 0 via the closed form it uses
        ab_t, ab_p = d.alphas_cumprod[t - 1], (d.alphas_cumprod[t - 2] if t > 1 else torch.tensor(1.0, dtype=torch.float64))
        beta = 1 - ab_t / ab_p
        ref_mean = (ab_p.sqrt() * beta / (1 - ab_t)) * x0 + ((1 - beta).sqrt() * (1 - ab_p) / (1 - ab_t)) * xt
        ref_var = (1 - ab_p) / (1 - ab_t) * beta
        assert torch.allclose(mean, ref_mean, atol=1e-5) and torch.allclose(var, ref_var.expand_as(var), atol=1e-6)
        assert torch.allclose(d._get_variance(t - 1).double(), var[0, 0, 0].double().clamp_min(1e-20), atol=1e-6)
    tt = torch.tensor([[0, 5, 0, 9, 200]] * 2)
    mean, var = s.posterior(xt, x0, tt)
    assert torch.equal(mean[tt == 0], xt[tt == 0]) and torch.all(var[tt == 0] == 0)


def test_trailing_timesteps_match_diffusers():
    s = CosineSchedule(T)
    for K in (200, 50, 20, 7):
        d = diffusers.DDIMScheduler(beta_schedule="squaredcos_cap_v2", num_train_timesteps=T, timestep_spacing="trailing")
        d.set_timesteps(K)
        assert s.timesteps(K) == [int(v) + 1 for v in d.timesteps]
