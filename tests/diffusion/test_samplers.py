"""Samplers step by step against diffusers, hooks, RePaint-style step lists, and a golden loop."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

diffusers = pytest.importorskip("diffusers")

from mofusion.diffusion import CosineSchedule  # noqa: E402
from mofusion.diffusion.samplers import AncestralSampler, DDIMSampler, RespacedSampler, SamplerHooks  # noqa: E402

from tests.diffusion.reference import T, f64  # noqa: E402
GOLDEN = Path(__file__).parent / "golden_sampling.json"


def dummy_model(x, t, cond):
    """An analytic x0 predictor: shrink x_t toward a fixed pattern, depending on the step."""
    ab = CosineSchedule(T).alpha_bar[t].to(x.dtype)[..., None]
    pattern = torch.linspace(-1, 1, x.shape[-1], dtype=x.dtype)
    return ab.sqrt() * x + (1 - ab) * pattern


def _noise_seq(shape, n, seed=0):
    g = torch.Generator().manual_seed(seed)
    return [torch.randn(shape, generator=g, dtype=torch.float64) for _ in range(n + 1)]


def _run_ours(sampler, steps, shape, noises):
    return sampler.sample(dummy_model, shape, steps=steps, noise_fn=lambda i, shp: noises[i + 1])


def test_ancestral_matches_ddpm_scheduler():
    """The whole 200-step chain, with diffusers' own step() drawing its noise from a generator seeded
    per step, and ours given the same draws."""
    shape = (2, 6, 4)
    x_T = torch.randn(shape, generator=torch.Generator().manual_seed(99), dtype=torch.float64)

    def noise(i, shp):  # position i of our chain is diffusers' timestep T - 1 - i
        return torch.randn(shp, generator=torch.Generator().manual_seed(T - 1 - i), dtype=torch.float64)

    ours = AncestralSampler(CosineSchedule(T)).sample(dummy_model, shape, noise_fn=noise, x_T=x_T)
    d = f64(diffusers.DDPMScheduler(beta_schedule="squaredcos_cap_v2", prediction_type="sample",
                                    num_train_timesteps=T, clip_sample=False))
    d.set_timesteps(T)
    x = x_T.clone()
    for tt in d.timesteps:
        pred = dummy_model(x, torch.full(shape[:2], int(tt) + 1), None)
        out = d.step(pred, tt, x, generator=torch.Generator().manual_seed(int(tt)))
        x = out.prev_sample
    assert torch.allclose(ours, x, atol=1e-5)


def test_ancestral_step_equals_scheduler_step_with_its_noise():
    """One step at a time, with diffusers drawing the noise from a seeded generator."""
    s = CosineSchedule(T)
    d = f64(diffusers.DDPMScheduler(beta_schedule="squaredcos_cap_v2", prediction_type="sample",
                                    num_train_timesteps=T, clip_sample=False))
    d.set_timesteps(T)
    g = torch.Generator().manual_seed(3)
    x = torch.randn(2, 5, 3, generator=g, dtype=torch.float64)
    samp = AncestralSampler(s)
    for tt in (199, 120, 1, 0):
        t = tt + 1
        pred = dummy_model(x, torch.full((2, 5), t), None)
        theirs = d.step(pred, tt, x, generator=torch.Generator().manual_seed(tt)).prev_sample
        z = torch.randn(x.shape, generator=torch.Generator().manual_seed(tt), dtype=torch.float64) if tt > 0 else None
        ours = samp.transition(x, pred, torch.full((2, 5), t), torch.full((2, 5), t - 1), z)
        assert torch.allclose(ours, theirs, atol=1e-5), tt


class Record(SamplerHooks):
    """Keeps every next x, for step-by-step comparisons."""

    def __init__(self):
        self.xs = []

    def after_model(self, ctx, x_t, x0, transition):
        nxt = transition(x0)
        self.xs.append(nxt.clone())
        return x0, nxt


@pytest.mark.parametrize("eta,cls", [(1.0, RespacedSampler), (0.0, DDIMSampler)])
@pytest.mark.parametrize("K", [50, 20])
def test_respaced_and_ddim_match_ddim_scheduler_step_by_step(eta, cls, K):
    shape = (2, 6, 4)
    noises = _noise_seq(shape, K, seed=K)
    rec = Record()
    sampler = cls(CosineSchedule(T), K)
    sampler.sample(dummy_model, shape, hooks=rec, noise_fn=lambda i, shp: noises[i + 1])
    d = f64(diffusers.DDIMScheduler(beta_schedule="squaredcos_cap_v2", prediction_type="sample",
                                    num_train_timesteps=T, clip_sample=False, set_alpha_to_one=True,
                                    timestep_spacing="trailing"))
    d.set_timesteps(K)
    x = noises[0].clone()
    assert len(rec.xs) == K
    for i, tt in enumerate(d.timesteps):
        pred = dummy_model(x, torch.full(shape[:2], int(tt) + 1), None)
        x = d.step(pred, tt, x, eta=eta, variance_noise=noises[i + 1]).prev_sample
        assert torch.allclose(rec.xs[i], x, atol=1e-5), (i, int(tt))


def test_hooks_replace_prediction_and_pick_steps():
    s = CosineSchedule(T)
    known = torch.randn(1, 8, 3)
    keep = torch.zeros(1, 8, dtype=torch.bool)
    keep[:, :2] = True
    seen, got = [], []

    class Inpaint(SamplerHooks):
        def before_model(self, ctx, x_t, t, cond):
            seen.append((ctx.t, ctx.s, cond))
            return torch.where(keep, torch.zeros_like(t), t), "c"

        def after_model(self, ctx, x_t, x0, transition):
            x0 = torch.where(keep[..., None], known, torch.full_like(x0, 0.25))  # replace the prediction
            return x0, torch.where(keep[..., None], known, transition(x0))

    def model(x, t, c):
        got.append(c)
        return dummy_model(x, t, c)

    out = RespacedSampler(s, 10).sample(model, (1, 8, 3), cond="orig", hooks=Inpaint(),
                                        generator=torch.Generator().manual_seed(0))
    assert torch.equal(out[:, :2], known[:, :2])  # the after-hook's replacement is what comes out
    assert [t for t, _, _ in seen] == s.timesteps(10) and seen[-1][1] == 0 and seen[0][2] == "orig"
    assert got == ["c"] * 10  # the before-hook's condition reaches the model
    # the transition used the replaced prediction: the last step (to 0) returns it exactly
    assert torch.allclose(out[:, 2:], torch.full_like(out[:, 2:], 0.25))


def test_jump_up_keeps_known_tokens_clean():
    s = CosineSchedule(T)
    known = torch.randn(1, 6, 2)
    keep = torch.zeros(1, 6, dtype=torch.bool)
    keep[:, :3] = True

    class Known(SamplerHooks):
        def before_model(self, ctx, x_t, t, cond):
            assert torch.equal(x_t[:, :3], known[:, :3])  # never noised, not even by a jump back up
            return torch.where(keep, torch.zeros_like(t), t), cond

    x_T = torch.where(keep[..., None], known, torch.randn(1, 6, 2))
    out = AncestralSampler(s).sample(dummy_model, (1, 6, 2), steps=[6, 5, 6, 5, 4, 3, 2, 1], hooks=Known(), x_T=x_T,
                                     generator=torch.Generator().manual_seed(1))
    assert torch.equal(out[:, :3], known[:, :3])


def test_repaint_step_list_jumps_back_up():
    s = CosineSchedule(T)
    calls = []

    def model(x, t, c):
        calls.append(int(t[0, 0]))
        return torch.zeros_like(x)

    steps = [4, 3, 4, 3, 2, 1]
    AncestralSampler(s).sample(model, (1, 2, 1), steps=steps, generator=torch.Generator().manual_seed(0))
    assert calls == [4, 4, 3, 2, 1]  # 3 -> 4 renoises without a model call


def test_golden_sampling_loop():
    """An analytic model through 20 respaced and 200 ancestral steps; regenerate with tests/diffusion/make_golden.py."""
    golden = json.loads(GOLDEN.read_text())
    for name, ref in golden.items():
        out = golden_run(name)
        assert torch.allclose(out, torch.tensor(ref, dtype=torch.float64), atol=1e-5), name


def golden_run(name: str) -> torch.Tensor:
    s = CosineSchedule(T)
    sampler = {"ancestral_200": AncestralSampler(s), "respaced_20": RespacedSampler(s, 20), "ddim_20": DDIMSampler(s, 20)}[name]
    out = sampler.sample(dummy_model, (1, 3, 2), generator=torch.Generator().manual_seed(1234))
    return out.double()


def test_make_sampler_picks_the_chain():
    from mofusion.diffusion.samplers import make_sampler

    s = CosineSchedule(T)
    assert isinstance(make_sampler(s, "ddim", 10), DDIMSampler) and len(make_sampler(s, "ddim", 10).default_steps()) == 10
    assert type(make_sampler(s, "respaced", 20)) is RespacedSampler
    for kind, steps in (("ancestral", 10), ("respaced", None), ("ddim", T), ("respaced", T + 5)):
        full = make_sampler(s, kind, steps)
        assert type(full) is AncestralSampler and full.default_steps() == list(range(T, 0, -1))
    with pytest.raises(ValueError, match="unknown sampler 'euler'"):
        make_sampler(s, "euler", 10)
