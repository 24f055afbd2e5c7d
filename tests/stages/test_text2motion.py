"""Text-to-motion fine-tuning end to end on CPU, built from the shared stage pieces alone."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import torch

from mofusion.cli.main import main
from mofusion.errors import ConfigError
from mofusion.run.config import compose
from mofusion.run.pretrain import run_pretrain
from mofusion.run.text2motion import run_finetune_text2motion
from mofusion.stages.checkpoint import file_sha256, load_stage, read_checkpoint
from tests.stages.test_pretrain import TINY


def test_text2motion_finetunes_resumes_and_loads(tmp_path, capsys):
    common = [f"data.cache_dir={tmp_path / 'cache'}", f"run.out_dir={tmp_path / 'runs'}", "trainer.accelerator=cpu",
              "trainer.enable_progress_bar=false", "trainer.precision=32-true", "run.plot=false"]
    pre = run_pretrain(compose([*TINY, *common, "text.enabled=true", "trainer.max_steps=4",
                                "trainer.val_check_interval=4", "logger=none", "run.num_samples=0", "run.name=pre"]))
    init = pre / "checkpoints" / "last.ckpt"
    args = ["experiment=finetune_text2motion", f"init_from={init}", *TINY, *common, "data=builtin",
            "data.max_frames=48", "logger=csv", "trainer.log_every_n_steps=1", "trainer.val_check_interval=3",
            "optim.total_steps=6", "text2motion.root_weight=3.0", "run.name=t2m"]
    assert main(["finetune", *args, "trainer.max_steps=3"]) == 0
    assert main(["finetune", *args, "trainer.max_steps=6", "run.resume=last"]) == 0
    run = tmp_path / "runs" / "t2m"
    ck = read_checkpoint(run / "checkpoints" / "last.ckpt", expect="finetune_text2motion")
    assert ck.meta["parent"]["sha256"] == file_sha256(init) and ck.meta["text_encoder"]["hidden_size"] == 384
    assert torch.load(run / "checkpoints" / "last.ckpt", weights_only=False)["global_step"] == 6
    rows = [r for r in csv.DictReader(open(run / "csv" / "metrics.csv")) if r.get("train/loss")]
    assert sorted(int(r["step"]) for r in rows) == list(range(6))  # the resume kept the log
    assert all(np.isfinite(float(r["train/loss"])) for r in rows)
    m = load_stage(run / "checkpoints" / "last.ckpt", expect="finetune_text2motion")
    w = m.feature_weight
    assert torch.isclose(w.mean(), torch.tensor(1.0)) and w[0] > w[10]  # root features weighted 3x the rest
    # generation from the fine-tuned stage: guided samples, written and read back by name
    from mofusion.skeleton import canonical_skeleton
    from tests.bvh_oracle import world_by_name

    out = tmp_path / "gen"
    assert main(["generate", "--ckpt", str(run / "checkpoints" / "last.ckpt"), "--text", "a person walks",
                 "--num", "2", "--seconds", "2", "--steps", "3", "--out", str(out), "--no-progress"]) == 0
    assert "s per clip" in capsys.readouterr().out
    for b in sorted(out.glob("*.bvh")):
        z = np.load(b.with_suffix(".npz"))
        seen = world_by_name(b)
        assert max(np.abs(seen[n] - z["positions"][:, k]).max() for k, n in enumerate(canonical_skeleton().joint_names)) < 1e-4
    assert len(list(out.glob("*.bvh"))) == 2
    # contrast guidance from the command line: guided away from the prompt's style alone
    gen = ["generate", "--ckpt", str(run / "checkpoints" / "last.ckpt"), "--text", "a person walks happily",
           "--seconds", "1", "--steps", "2", "--no-progress"]
    assert main([*gen, "--text-contrast", "a person moves happily", "--contrast", "1.5", "--out",
                 str(tmp_path / "contrast")]) == 0
    assert main([*gen, "--out", str(tmp_path / "plain")]) == 0
    (b,) = sorted((tmp_path / "contrast").glob("*.bvh"))
    z, z_plain = np.load(b.with_suffix(".npz")), np.load(tmp_path / "plain" / b.with_suffix(".npz").name)
    seen = world_by_name(b)  # the written file, read back by joint name, is the contrast-guided sample
    assert max(np.abs(seen[n] - z["positions"][:, k]).max() for k, n in enumerate(canonical_skeleton().joint_names)) < 1e-4
    assert not np.allclose(z["positions"], z_plain["positions"], atol=1e-3)  # the same seed, another guidance
    # the contrast at the noisier step of the two alone: neither plain nor contrast at every step
    assert main([*gen, "--text-contrast", "a person moves happily", "--contrast", "1.5", "--contrast-span", "0.5-1",
                 "--out", str(tmp_path / "span")]) == 0
    z_span = np.load(tmp_path / "span" / b.with_suffix(".npz").name)
    assert not np.allclose(z_span["positions"], z["positions"], atol=1e-4)
    assert not np.allclose(z_span["positions"], z_plain["positions"], atol=1e-4)
    for bad, says in ((["--text-contrast", "a person moves", "--contrast-span", "1-0.5"], "--contrast-span '1-0.5'"),
                      (["--text-contrast", "a person moves", "--contrast-span", "0-0.5,0.5-1"], "one span"),
                      (["--contrast-span", "0.5-1"], "give --text-contrast too")):
        capsys.readouterr()
        assert main([*gen, *bad, "--out", str(tmp_path / "bad")]) == 2
        err = capsys.readouterr().err
        assert says in err and err.count("\n") == 1, err
    assert main(["generate", "--ckpt", str(run / "checkpoints" / "last.ckpt"), "--text", "a person walks",
                 "--text-contrast", "", "--out", str(tmp_path / "x"), "--no-progress"]) == 2
    assert "--text-contrast: an empty prompt" in capsys.readouterr().err
    # a text-to-motion fine-tuning on the canonical skeleton also edits with its prompt (mofusion edit): the
    # unselected joints' channels are the input's, read back by joint name
    src, edited = sorted(out.glob("*.bvh"))[0], tmp_path / "edited.bvh"
    assert main(["edit", "--ckpt", str(run / "checkpoints" / "last.ckpt"), "--bvh", str(src), "--joints", "left_arm",
                 "--frames", "3-15", "--text", "a person waves", "--steps", "3", "--out", str(edited)]) == 0
    before, after = world_by_name(src), world_by_name(edited)
    assert np.allclose(before["R_hip"], after["R_hip"], atol=1e-4) and not np.allclose(before["L_wrist"], after["L_wrist"])
    with pytest.raises(ConfigError, match="a finetune_text2motion checkpoint; expected pretrain"):
        read_checkpoint(run / "checkpoints" / "last.ckpt", expect="pretrain")
    assert main(["finetune", "experiment=finetune_text2motion", "init_from=" + str(tmp_path / "none.ckpt")]) == 2
    assert "no checkpoint there" in capsys.readouterr().err


def decode_first(module, prompt: str) -> np.ndarray:
    """The same seeded sample as ModelMethod's first, decoded on the module's own skeleton (metres)."""
    from mofusion.motion.features import decode

    x = module.sample(1, 10, steps=2, generator=torch.Generator().manual_seed(0), text=[prompt], guidance=1.0)
    return decode(x[0].double(), module.skeleton, float(module.meta["fps"])).positions().numpy()


def test_text2motion_on_a_native_skeleton_through_the_warmed_up_adapter(tmp_path, capsys):
    """Pretraining (text, canonical) -> adapter warm-up (native, the encoder's identity carried) -> text
    fine-tuning through the adapter -> generate on the native skeleton, read back by joint name."""
    from mofusion.run.pretrain import run_adapter_warmup
    from tests.bvh_oracle import world_by_name
    from tests.conftest import write_lafan1_like

    common = [f"data.cache_dir={tmp_path / 'cache'}", f"run.out_dir={tmp_path / 'runs'}", "trainer.accelerator=cpu",
              "trainer.enable_progress_bar=false", "trainer.precision=32-true", "run.plot=false", "logger=none"]
    pre = run_pretrain(compose([*TINY, *common, "text.enabled=true", "trainer.max_steps=2",
                                "trainer.val_check_interval=2", "run.num_samples=0", "run.name=pre"]))
    clips = tmp_path / "clips"
    for i in range(8):
        write_lafan1_like(clips / f"walk{i}_subject1.bvh", seed=i, frames=60)
        (clips / f"walk{i}_subject1.txt").write_text("a person walks forward\n")
    tiny = [a for a in TINY if not a.startswith("data.builtin")]
    native = ["data=bvh_folder", f"data.root={clips}", "data.skeleton=native", "data.batch_size=4",
              "data.max_frames=24", "data.prepare_workers=0", "data.val_fraction=0.25", "adapter=skeleton"]
    warm = run_adapter_warmup(compose(["experiment=adapter_warmup", f"init_from={pre / 'checkpoints' / 'last.ckpt'}",
                                       *native, *common, "trainer.max_steps=2", "trainer.val_check_interval=2",
                                       "run.name=warm"]))
    wck = warm / "checkpoints" / "last.ckpt"
    assert read_checkpoint(wck, expect="adapter_warmup").meta["text_encoder"]["hidden_size"] == 384
    run = run_finetune_text2motion(compose(["experiment=finetune_text2motion", f"init_from={wck}", *tiny, *native,
                                            *common, "trainer.max_steps=3", "trainer.val_check_interval=3",
                                            "run.name=t2m_native"]))
    ck = run / "checkpoints" / "last.ckpt"
    meta = read_checkpoint(ck, expect="finetune_text2motion").meta
    assert meta["parent"]["sha256"] == file_sha256(wck) and meta["text_encoder"]["hidden_size"] == 384
    m = load_stage(ck, expect="finetune_text2motion")
    warmed = load_stage(wck, expect="adapter_warmup")
    assert m.adapter is not None and m.skeleton.num_joints == 22 and m.skeleton.joint_names[0] == "Hips"
    assert not torch.equal(m.adapter.rest_offset, warmed.adapter.rest_offset)  # it trained on from the warm-up
    assert torch.equal(m.native_mean, m.adapter.src_mean)  # the data's own statistics
    from mofusion.errors import MoFusionError
    from mofusion.run.edit import load_edit_module

    with pytest.raises(MoFusionError, match="with a skeleton adapter; editing retargets"):
        load_edit_module(str(ck))  # its model's features are the native skeleton's, not the canonical one
    out = tmp_path / "gen"
    assert main(["generate", "--ckpt", str(ck), "--text", "a person walks forward", "--num", "1", "--seconds",
                 "1.5", "--steps", "2", "--out", str(out), "--no-progress"]) == 0
    (b,) = sorted(out.glob("*.bvh"))
    z = np.load(b.with_suffix(".npz"))
    seen = world_by_name(b)
    assert set(seen) == set(m.skeleton.joint_names)  # the native rig, by joint name
    assert max(np.abs(seen[n] - z["positions"][:, k]).max() for k, n in enumerate(m.skeleton.joint_names)) < 1e-4
    from mofusion.evaluation.text2motion import ModelMethod

    # the text benchmarks score it on the canonical skeleton, its output retargeted there (joints by index)
    from mofusion.skeleton import canonical_skeleton

    method = ModelMethod(m, guidance=1.0, steps=2, bf16=False)
    (x,) = method.generate(["a person walks forward"], [10], seed=0)
    assert method.plan is not None
    assert x.shape == (10, len(canonical_skeleton().joint_names), 3) and np.isfinite(x).all()
    # the retargeted pelvis is the native hips' trajectory (decoded in metres) scaled by the plan
    own = decode_first(m, "a person walks forward")
    assert np.allclose(x[:, 0, [0, 2]], own[:, 0, [0, 2]] * method.plan.scale, atol=1e-4)
    assert 0.5 < method.plan.scale < 2.0 and 0.3 < float(x[:, 0, 1].mean()) < 2.0  # a body-sized rig, in metres
    # the hand-offs fail loudly: a warm-up without an adapter, a pretraining without text
    with pytest.raises(ConfigError, match="adapter warm-up, but adapter.kind=none"):
        run_finetune_text2motion(compose(["experiment=finetune_text2motion", f"init_from={wck}", *tiny, *native,
                                          *common, "adapter=none", "run.name=bad"]))
    plain = run_pretrain(compose([*TINY, *common, "trainer.max_steps=1", "trainer.val_check_interval=1",
                                  "run.num_samples=0", "run.name=plain"]))
    with pytest.raises(ConfigError, match="pretrained without text"):
        run_finetune_text2motion(compose(["experiment=finetune_text2motion", *TINY, *common, "data=builtin",
                                          f"init_from={plain / 'checkpoints' / 'last.ckpt'}", "run.name=bad2"]))


def first_model_call(run, x, t, **kw):
    """What the guided model that ``run(**kw)`` samples with returns for ``(x, t)``: the sampler's model is
    caught where :func:`model_call_progress` wraps it."""
    import mofusion.stages.common as C

    calls, orig = [], C.model_call_progress

    def spy(model, calls_, desc, progress):
        calls.append(model(x, t, None))
        return orig(model, calls_, desc, progress)

    C.model_call_progress = spy
    try:
        run(**kw)
    finally:
        C.model_call_progress = orig
    return calls[0]


def test_composed_guidance_with_one_part_is_plain_guidance_and_parts_add(tiny_text_ckpt):
    """Composable Diffusion's conjunction: x0_u + w sum_k (x0_k - x0_u). One part is classifier-free
    guidance on it, exactly; two parts match the formula built from single-part calls."""
    m = load_stage(tiny_text_ckpt, expect="pretrain")
    a, b = ["a person walks forward", "a person jumps"], ["a person moves slowly", "a person waves"]

    def run(**kw):
        return m.sample(2, 10, steps=3, generator=torch.Generator().manual_seed(0), normalized=True, **kw)

    assert torch.equal(run(text_parts=[a], guidance=2.5), run(text=a, guidance=2.5))
    # with the sampler's noise fixed, compare the composed model call with its formula at one step
    x = torch.randn(2, 10, m.backbone.feature_dim, generator=torch.Generator().manual_seed(1))
    t = torch.full((2,), 50)
    mask = torch.ones(2, 10, dtype=torch.bool)
    net = m.eval_denoiser()
    u = net(x, t, mask, None)
    ca, cb = (net(x, t, mask, m._tokens(2, p, None)) for p in (a, b))
    first = first_model_call(run, x, t, text_parts=[a, b], guidance=2.0)
    torch.testing.assert_close(first, u + 2.0 * ((ca - u) + (cb - u)), rtol=1e-5, atol=1e-5)
    with pytest.raises(ConfigError, match="replaces text"):
        run(text_parts=[a], text=a)


def test_contrast_guidance_is_plain_guidance_at_zero_and_its_formula_otherwise(tiny_text_ckpt):
    """x0_u + w (x0_c - x0_u) + lambda (x0_c - x0_n): lambda = 0, or a contrast prompt equal to the prompt,
    is plain guidance exactly; otherwise the model call matches the formula built from single calls."""
    m = load_stage(tiny_text_ckpt, expect="pretrain")
    a, n = ["a person walks forward", "a person jumps"], ["a person moves slowly", "a person moves happily"]

    def run(**kw):
        return m.sample(2, 10, steps=3, generator=torch.Generator().manual_seed(0), normalized=True, **kw)

    plain = run(text=a, guidance=2.5)
    assert torch.equal(run(text=a, guidance=2.5, text_contrast=n, contrast=0.0), plain)
    torch.testing.assert_close(run(text=a, guidance=2.5, text_contrast=a, contrast=1.5), plain, rtol=1e-5, atol=1e-5)
    assert not torch.allclose(run(text=a, guidance=2.5, text_contrast=n, contrast=1.5), plain, atol=1e-4)
    x = torch.randn(2, 10, m.backbone.feature_dim, generator=torch.Generator().manual_seed(1))
    t = torch.full((2,), 50)
    mask = torch.ones(2, 10, dtype=torch.bool)
    net = m.eval_denoiser()
    u, c, neg = net(x, t, mask, None), net(x, t, mask, m._tokens(2, a, None)), net(x, t, mask, m._tokens(2, n, None))
    first = first_model_call(run, x, t, text=a, guidance=2.0, text_contrast=n, contrast=1.5)
    torch.testing.assert_close(first, u + 2.0 * (c - u) + 1.5 * (c - neg), rtol=1e-5, atol=1e-5)
    # several contrasts add their terms: the prompt's style alone and its content alone
    k = ["a person walks", "a person jumps"]
    neg2 = net(x, t, mask, m._tokens(2, k, None))
    first = first_model_call(run, x, t, text=a, guidance=2.0, contrasts=[(n, 1.5), (k, 0.5)])
    torch.testing.assert_close(first, u + 2.0 * (c - u) + 1.5 * (c - neg) + 0.5 * (c - neg2), rtol=1e-5, atol=1e-5)
    assert torch.equal(run(text=a, guidance=2.5, contrasts=[(n, 0.0), (k, 0.0)]), plain)
    with pytest.raises(ValueError, match="1 contrast sentences for 2 samples"):
        run(text=a, contrasts=[(n, 1.0), (k[:1], 1.0)])
    with pytest.raises(ConfigError, match="contrast guidance"):
        run(text_contrast=n, contrast=1.0)
    with pytest.raises(ValueError, match="1 contrast sentences for 2 samples"):
        run(text=a, text_contrast=n[:1], contrast=1.0)


def test_a_contrast_span_applies_its_term_only_at_its_steps(tiny_text_ckpt):
    """A contrast triple (sentences, lambda, (lo, hi)) adds its term where lo T < t <= hi T, token by token,
    and nowhere else; (0, 1) is the pair; bad spans are refused."""
    from mofusion.stages.common import contrast_term

    m = load_stage(tiny_text_ckpt, expect="pretrain")
    a, n = ["a person walks forward", "a person jumps"], ["a person moves slowly", "a person moves happily"]
    T = m.schedule.T

    def run(**kw):
        return m.sample(2, 10, steps=3, generator=torch.Generator().manual_seed(0), normalized=True, **kw)

    x = torch.randn(2, 10, m.backbone.feature_dim, generator=torch.Generator().manual_seed(1))
    mask = torch.ones(2, 10, dtype=torch.bool)
    net = m.eval_denoiser()
    t = torch.full((2, 10), T // 4, dtype=torch.long)
    t[:, 5:] = 3 * T // 4  # half the tokens in the noisier half of the chain
    u, c, neg = net(x, t, mask, None), net(x, t, mask, m._tokens(2, a, None)), net(x, t, mask, m._tokens(2, n, None))
    late = torch.zeros(2, 10, 1)
    late[:, 5:] = 1.0
    for span, on in (((0.5, 1.0), late), ((0.0, 0.5), 1 - late), ((0.0, 1.0), torch.ones(2, 10, 1))):
        got = first_model_call(run, x, t, text=a, guidance=2.0, contrasts=[(n, 1.5, span)])
        torch.testing.assert_close(got, u + 2.0 * (c - u) + 1.5 * on * (c - neg), rtol=1e-5, atol=1e-5)
    # the full span is the pair, exactly; a span no step of the chain falls in is plain guidance
    assert torch.equal(run(text=a, guidance=2.5, contrasts=[(n, 1.5, (0.0, 1.0))]),
                       run(text=a, guidance=2.5, contrasts=[(n, 1.5)]))
    chain = m.schedule.timesteps(3)  # trailing spacing, T first
    gap = ((chain[1] + 1) / T, (chain[0] - 1) / T)  # between the chain's two noisiest steps
    assert torch.equal(run(text=a, guidance=2.5, contrasts=[(n, 1.5, gap)]), run(text=a, guidance=2.5))
    assert contrast_term((n, 2)) == (n, 2.0, (0.0, 1.0))
    for bad in ((0.5, 0.5), (-0.1, 0.5), (0.2, 1.5), (1.0,)):
        with pytest.raises(ValueError, match="contrast span"):
            contrast_term((n, 1.0, bad))
    with pytest.raises(ValueError, match="a contrast is"):
        contrast_term((n,))
