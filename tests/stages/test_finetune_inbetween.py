"""In-betweening fine-tuning end to end on CPU: pretrain -> warm-up -> fine-tune -> fill a BVH.

A LaFAN1-like rig (22 joints, its own rest pose and axes) stands in for a native skeleton."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from mofusion.run.config import ConfigError, compose
from mofusion.run.inbetween import fill_bvh, load_finetuned, run_finetune_inbetween
from mofusion.run.pretrain import run_adapter_warmup, run_pretrain
from tests.conftest import write_lafan1_like
from tests.stages.test_pretrain import TINY

LAYOUT = ["inbetween.min_gap=3", "inbetween.max_gap=6", "data.min_frames=17", "data.max_frames=17",
          "inbetween.sample_steps=3"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ft")
    common = [f"data.cache_dir={tmp / 'cache'}", f"run.out_dir={tmp / 'runs'}", "logger=none",
              "trainer.accelerator=cpu", "trainer.enable_progress_bar=false", "trainer.precision=32-true"]
    pre = run_pretrain(compose([*TINY, *common, "data.fps=30", "trainer.max_steps=4", "trainer.val_check_interval=4",
                                "run.num_samples=0", "run.name=pre"]))
    clips = tmp / "clips"
    for i in range(8):
        write_lafan1_like(clips / f"walk{i}_subject1.bvh", seed=i, frames=60)
    data = ["data=bvh_folder", f"data.root={clips}", "data.skeleton=native", "data.fps=30", "data.batch_size=4",
            "data.prepare_workers=0", "data.val_fraction=0.25"]
    warm = run_adapter_warmup(compose(["experiment=adapter_warmup", f"init_from={pre / 'checkpoints' / 'last.ckpt'}",
                                       *data, "data.max_frames=17", "trainer.max_steps=3", "trainer.val_check_interval=3",
                                       "model.layers=2", "model.width=64", "model.heads=4", "model.ffn=128",
                                       *common, "run.name=warm"]))
    ft_args = ["experiment=finetune_inbetween", f"init_from={warm / 'checkpoints' / 'last.ckpt'}", *data, *LAYOUT,
               "trainer.max_steps=6", "trainer.val_check_interval=3", "optim.total_steps=6", "optim.warmup_steps=2",
               "trainer.max_time=null", "model.layers=2", "model.width=64", "model.heads=4", "model.ffn=128",
               *common, "run.name=ft"]
    ft = run_finetune_inbetween(compose(ft_args))
    return {"pre": pre, "warm": warm, "ft": ft, "clips": clips, "args": ft_args, "common": common}


def test_finetune_trains_denoiser_and_adapter(runs):
    w = torch.load(runs["warm"] / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)["state_dict"]
    f = torch.load(runs["ft"] / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    assert f["global_step"] == 6 and (runs["ft"] / "finished.json").exists() and (runs["ft"] / "config.yaml").exists()
    s = f["state_dict"]
    # the hand-off took the warm-up's frozen backbone (its EMA weights) and adapter, and both moved
    start = w["backbone.ema.module.in_proj.weight"]
    assert not torch.equal(s["backbone.denoiser.in_proj.weight"], start)
    assert not torch.equal(s["adapter.rest_offset"], w["adapter.rest_offset"])
    assert torch.equal(s["backbone.norm_mean"], w["backbone.norm_mean"])
    # the warm-up fitted the adapter's canonical statistics to the native frames (adapter.canonical_stats=data),
    # and fine-tuning kept them rather than the backbone's
    assert not torch.allclose(w["adapter.tgt_mean"], w["backbone.norm_mean"])
    assert torch.equal(s["adapter.tgt_mean"], w["adapter.tgt_mean"]) and torch.equal(s["adapter.tgt_std"], w["adapter.tgt_std"])
    # the known-frame step (0) is now trained
    assert bool(s["backbone.denoiser.known_step_trained"])


def test_fill_keeps_known_frames_and_writes_a_readable_bvh(runs, tmp_path):
    import bvhio

    ckpt = runs["ft"] / "checkpoints" / "last.ckpt"
    src = runs["clips"] / "walk0_subject1.bvh"
    out = tmp_path / "filled.bvh"
    info = fill_bvh(str(ckpt), str(src), "0-9,20-24", str(out), postprocessor="delta", steps=3)
    assert "15 kept" in info
    a, b = bvhio.readAsHierarchy(str(src)), bvhio.readAsHierarchy(str(out))
    assert [j.Name for j, _, _ in a.layout()] == [j.Name for j, _, _ in b.layout()]
    from mofusion.formats.bvh_motion import load_bvh, save_bvh
    from tests.bvh_oracle import names_in_file

    ma, mb = load_bvh(src), load_bvh(out)
    assert mb.num_frames == ma.num_frames
    kept = list(range(10)) + list(range(20, 25))
    assert torch.allclose(mb.rotations[kept], ma.rotations[kept], atol=1e-4)
    assert torch.allclose(mb.translations[kept], ma.translations[kept], atol=1e-4)
    assert not torch.allclose(mb.rotations[10:20], ma.rotations[10:20], atol=1e-3)
    for post in ("vanilla", "repaint"):
        fill_bvh(str(ckpt), str(src), "0-9,20-24", str(tmp_path / f"{post}.bvh"), postprocessor=post, steps=3)
    # on the file, by name (bvhio): the kept frames are the input's; the filled ones are the model's
    from tests.bvh_oracle import blender_world, world_by_name

    ws, wo = world_by_name(src), world_by_name(out)
    assert set(ws) == set(wo)
    assert max(np.abs(wo[n][kept] - ws[n][kept]).max() for n in ws) < 1e-3
    mem = {n: p for n, p in zip(mb.skeleton.joint_names, mb.positions().numpy().transpose(1, 0, 2))}
    assert max(np.abs(wo[n] - mem[n]).max() for n in ws) < 1e-3
    # an input that nests its joints in another order (right leg first) is matched by name
    sk = ma.skeleton

    def right_first(j):
        yield sk.joint_names[j]
        for c in sorted(sk.children[j], key=lambda c: "Right" not in sk.joint_names[c]):
            yield from right_first(c)

    swapped = ma.reordered(list(right_first(0)))
    src2 = tmp_path / "right_first.bvh"
    save_bvh(src2, swapped)
    assert names_in_file(src2) != names_in_file(src)
    out2 = tmp_path / "filled2.bvh"
    fill_bvh(str(ckpt), str(src2), "0-9,20-24", str(out2), postprocessor="delta", steps=3)
    w2 = world_by_name(out2)
    assert max(np.abs(w2[n] - wo[n]).max() for n in ws) < 1e-3  # the same fill, whatever the file's order
    if shutil.which("blender"):
        seen = blender_world([out], [0, 12], tmp_path)[str(out)]
        assert max(np.abs(seen[n] - wo[n][[0, 12]]).max() for n in ws) < 1e-2


def test_fill_is_seeded_and_batched_equals_unbatched(runs):
    from mofusion.motion.features import encode
    from mofusion.formats.bvh_motion import load_bvh
    from mofusion.tasks.inbetween import known_mask

    m = load_finetuned(runs["ft"] / "checkpoints" / "last.ckpt")
    clips = [encode(load_bvh(runs["clips"] / f"walk{i}_subject1.bvh"))[:17].double() for i in range(2)]
    raw = torch.stack(clips)
    known = known_mask(2, 10, 6, 1)
    a = m.fill(raw, known, "delta", 3, torch.Generator().manual_seed(0))
    b = m.fill(raw, known, "delta", 3, torch.Generator().manual_seed(0))
    assert torch.equal(a, b)
    assert torch.allclose(a[known], raw[known])
    # inbetween.sampler picks the chain: DDIM (deterministic after x_T) differs from respaced ancestral steps
    from dataclasses import replace

    m.task = replace(m.task, sampler="ddim")
    c = m.fill(raw, known, "delta", 3, torch.Generator().manual_seed(0))
    assert not torch.allclose(c, a) and torch.allclose(c[known], raw[known])
    m.task = replace(m.task, sampler="respaced")


def test_bf16_sampling_auto_follows_the_hardware(runs, monkeypatch):
    """``inbetween.bf16_sampling=None`` samples under bf16 exactly where bf16 is fast, and in fp32 elsewhere."""
    import dataclasses

    from mofusion.formats.bvh_motion import load_bvh
    from mofusion.motion.features import encode
    from mofusion.stages import finetune_inbetween as ft
    from mofusion.tasks.inbetween import known_mask

    m = load_finetuned(runs["ft"] / "checkpoints" / "last.ckpt")
    raw = encode(load_bvh(runs["clips"] / "walk0_subject1.bvh"))[:17].double()[None]
    known = known_mask(1, 10, 6, 1)

    def fill(flag):
        m.task = dataclasses.replace(m.task, bf16_sampling=flag)
        return m.fill(raw, known, "vanilla", 3, torch.Generator().manual_seed(0))

    fp32, bf16 = fill(False), fill(True)
    assert not torch.equal(fp32, bf16)  # the two precisions really differ here
    monkeypatch.setattr(ft, "bf16_is_fast", lambda device: (False, "test: no bf16 units"))
    assert torch.equal(fill(None), fp32)
    monkeypatch.setattr(ft, "bf16_is_fast", lambda device: (True, "test: AMX"))
    assert torch.equal(fill(None), bf16)


def test_handoff_and_layout_errors(runs):
    args = runs["args"]
    with pytest.raises(ConfigError, match="init_from"):
        run_finetune_inbetween(compose([a for a in args if not a.startswith("init_from")] + ["run.name=x1"]))
    with pytest.raises(ConfigError, match="min_frames"):
        run_finetune_inbetween(compose(args + ["data.min_frames=8", "data.max_frames=8", "run.name=x2"]))
    # the manual baseline takes no adapter: an adapter checkpoint is refused, loudly
    with pytest.raises((ConfigError, ValueError), match="adapter|skeleton"):
        run_finetune_inbetween(compose(args + ["adapter=none", "run.name=x3"]))


def test_every_shipped_row_config_composes():
    from mofusion.data.config import conf_dir

    rows = sorted(p.stem for p in (conf_dir() / "experiment").glob("row_*.yaml"))
    assert {"row_adapter_skeleton", "row_adapter_mlp", "row_adapter_manual", "row_post_vanilla", "row_post_repaint",
            "row_post_delta"} <= set(rows)
    conditional = {"row_text2motion": "finetune_text2motion", "row_music2dance": "finetune_music2dance"}
    for r in rows + ["finetune_inbetween"]:
        c = compose([f"experiment={r}"])
        if r in conditional:  # the text and music rows: their own stages
            assert c.stage == conditional[r]
            continue
        assert c.stage == "finetune_inbetween" and c.data.min_frames >= c.inbetween.context + c.inbetween.max_gap + 1
    assert compose(["experiment=row_adapter_manual"]).adapter.kind == "none"
    assert compose(["experiment=row_post_repaint"]).pipeline.postprocessors == ["repaint"]


def test_inbetween_command(runs, tmp_path, capsys):
    from mofusion.cli.main import main

    ckpt = str(runs["ft"] / "checkpoints" / "last.ckpt")
    src = str(runs["clips"] / "walk1_subject1.bvh")
    out = tmp_path / "o.bvh"
    assert main(["inbetween", "--ckpt", ckpt, "--bvh", src, "--keep", "0-9,30", "--out", str(out), "--steps", "2"]) == 0
    cap = capsys.readouterr()
    assert out.exists() and "filled" in cap.out and "inbetween (" in cap.err  # and a progress bar
    assert main(["inbetween", "--ckpt", ckpt, "--bvh", src, "--keep", "0-999", "--out", str(tmp_path / "x.bvh")]) == 2
    assert "outside frames" in capsys.readouterr().err and not (tmp_path / "x.bvh").exists()
    assert main(["inbetween", "--ckpt", str(tmp_path / "nope.ckpt"), "--bvh", src, "--keep", "0", "--out",
                 str(tmp_path / "y.bvh")]) == 2
    capsys.readouterr()
    # a warm-up is neither a fine-tuning nor a pretraining (which in-betweens zero-shot): said so, in one line
    assert main(["inbetween", "--ckpt", str(runs["warm"] / "checkpoints" / "last.ckpt"), "--bvh", src, "--keep", "0",
                 "--out", str(tmp_path / "y.bvh")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "an adapter_warmup checkpoint; expected finetune_inbetween or pretrain" in err
    assert main(["inbetween", "--ckpt", ckpt, "--bvh", src, "--keep", "9-0", "--out", str(tmp_path / "y.bvh")]) == 2
    assert "reversed range" in capsys.readouterr().err and not (tmp_path / "y.bvh").exists()


@pytest.mark.slow
def test_row_runs_end_to_end_on_bandai_and_reuses_finished_steps(tmp_path, capsys):
    """``mofusion row``: warm-up, fine-tune and the Bandai-Namco benchmark, tiny; a second call reuses both runs."""
    import json

    from mofusion.run.inbetween import run_row
    from tests.conftest import shared_path

    root = shared_path("bandai-namco")
    common = [f"data.cache_dir={tmp_path / 'cache'}", f"run.out_dir={tmp_path / 'runs'}", "logger=csv",
              "trainer.accelerator=cpu", "trainer.enable_progress_bar=false", "trainer.precision=32-true"]
    pre = run_pretrain(compose([*TINY, *common, "data.fps=30", "trainer.max_steps=2", "trainer.val_check_interval=2",
                                "run.num_samples=0", "run.name=pre"]))
    args = ["experiment=row_post_delta", f"init_from={pre / 'checkpoints' / 'last.ckpt'}", f"data.root={root}",
            "model.layers=2", "model.width=64", "model.heads=4", "model.ffn=128", "pipeline.warmup_steps=2",
            "trainer.max_steps=2", "optim.total_steps=2", "trainer.val_check_interval=2", "data.val_batches=1",
            "inbetween.sample_steps=2", "inbetween.seeds=[0]", "pipeline.lengths=[5]",
            "pipeline.postprocessors=[delta,vanilla]", *common, "run.name=r"]
    bdir = run_row(compose(args))
    res = json.loads((bdir / "delta+vanilla.json").read_text())
    assert set(res) >= {"zero_vel", "interp", "delta", "vanilla", "n_test_windows"}
    assert res["n_test_windows"] == 197 and res["delta"]["seeds"] == 1
    assert (tmp_path / "runs" / "r_bench" / "csv" / "metrics.csv").exists()  # logged for the dashboards
    capsys.readouterr()
    run_row(compose(args))
    out = capsys.readouterr().out
    assert "warm-up: reusing" in out and "fine-tuning: reusing" in out
