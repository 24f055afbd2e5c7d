"""``mofusion sweep`` and ``mofusion report`` end to end on a 2 x 2 grid of tiny settings.

Rows: presets nano and micro x {pretrained, scratch}, fine-tuned on a LaFAN1-like folder and benchmarked on
its subject-5 clips (the LaFAN1 protocol), so the test needs no shared data."""

from __future__ import annotations

import csv
import json

import pytest
import yaml

from mofusion.run.config import compose
from tests.conftest import write_lafan1_like

STEPS = ["trainer.max_steps=2", "optim.total_steps=2", "optim.warmup_steps=1", "trainer.val_check_interval=2",
         "trainer.max_time=null"]


def _argv(tmp_path):
    clips = tmp_path / "clips"
    if not clips.exists():
        for i in range(4):
            write_lafan1_like(clips / f"walk{i}_subject1.bvh", seed=i, frames=70)
        for i in range(2):
            write_lafan1_like(clips / f"walk{i}_subject5.bvh", seed=10 + i, frames=70)
    return ["experiment=ablation_size_pretrain", "data=bvh_folder", f"data.root={clips}", "data.skeleton=native",
            "data.fps=30", "data.batch_size=4", "data.prepare_workers=0", "data.val_fraction=0.25",
            "data.min_frames=17", "data.max_frames=17", f"data.cache_dir={tmp_path / 'cache'}",
            "inbetween.min_gap=3", "inbetween.max_gap=6", "inbetween.sample_steps=2", "pipeline.warmup_steps=1",
            "pipeline.lengths=[5]", "pipeline.benchmark_data=lafan1", f"pipeline.benchmark_root={clips}",
            *STEPS, "trainer.accelerator=cpu", "trainer.enable_progress_bar=false", "trainer.precision=32-true",
            "logger=csv", f"run.out_dir={tmp_path / 'runs'}", "run.name=grid", "sweep.presets=[nano,micro]",
            "sweep.metrics=[L2Q@5,L2P@5]"]


def _cfg(tmp_path, argv):
    cfg = compose(argv, stage="finetune_inbetween")
    cfg.sweep.pretrain_overrides = ["experiment=pretrain", "data.builtin.num_clips=40", "data.batch_size=8",
                                    "data.max_frames=24", "data.fps=30", "data.prepare_workers=0",
                                    f"data.cache_dir={tmp_path / 'cache'}", *STEPS]
    return cfg


def test_sweep_grid_skips_resumes_records_failures_and_summarises(tmp_path, monkeypatch, capsys):
    import mofusion.run.inbetween as inbetween
    from mofusion.run.sweep import dry_run, run_sweep

    argv = _argv(tmp_path)
    cfg = _cfg(tmp_path, argv)
    root = tmp_path / "runs" / "grid"
    plan = dry_run(argv, cfg)
    assert plan.count("| to run |") == 6 and "pretrain_micro" in plan and "left to train:" in plan

    # one row fails on the first pass; the others still run
    real = inbetween.run_row

    def flaky(rcfg):
        if rcfg.run.name == "nano_scratch":
            raise RuntimeError("injected failure")
        return real(rcfg)

    monkeypatch.setattr(inbetween, "run_row", flaky)
    run_sweep(argv, cfg)
    state = json.loads((root / "sweep.json").read_text())
    assert state["rows"]["nano_scratch"]["status"] == "failed"
    assert "injected failure" in state["rows"]["nano_scratch"]["error"]
    assert {n for n, r in state["rows"].items() if r["status"] == "done"} == {"nano_pretrained", "micro_pretrained",
                                                                               "micro_scratch"}
    # each preset was pretrained once, shared by its pretrained row; the scratch rows have no warm-up
    assert (root / "pretrain_nano" / "finished.json").exists() and (root / "pretrain_micro" / "finished.json").exists()
    assert (root / "nano_pretrained_warmup").exists() and not (root / "micro_scratch_warmup").exists()
    rec = json.loads((root / "micro_scratch_bench" / "row.json").read_text())
    assert rec["init"] == "scratch" and rec["pretrain_steps"] == 0 and rec["warmup_steps"] == 0
    ck = __import__("torch").load(root / "micro_scratch_finetune" / "checkpoints" / "last.ckpt", map_location="cpu",
                                  weights_only=False)
    assert ck["mofusion"]["parent"] is None and ck["global_step"] == 2
    pre = json.loads((root / "micro_pretrained_bench" / "row.json").read_text())
    assert pre["pretrain_steps"] == 2 and pre["warmup_steps"] == 1 and pre["parameters"] > rec["parameters"] / 2

    # the summary: tables, both plots; the group in every row's CSV hyperparameters
    text = (root / "summary.md").read_text()
    assert "micro_scratch" in text and "interp" in text and "nano_scratch" not in text
    with open(root / "summary.csv") as f:
        table = list(csv.reader(f))
    assert table[0][:4] == ["row", "preset", "parameters", "init"] and len(table) == 1 + 3 + 1
    assert (root / "metrics_vs_parameters.png").stat().st_size > 1000 and (root / "losses.png").stat().st_size > 1000
    hp = yaml.safe_load((root / "micro_scratch_bench" / "csv" / "hparams.yaml").read_text())
    assert hp["group"] == "grid" and hp["init"] == "scratch" and hp["parameters"] == rec["parameters"]
    ft_hp = yaml.safe_load((root / "micro_pretrained_finetune" / "csv" / "hparams.yaml").read_text())
    assert ft_hp["run_config"]["logger"]["group"] == "grid"  # the training runs log the resolved config too

    # second pass: finished rows are skipped; the failed one is retried; an interrupted one resumes
    (root / "micro_scratch_bench" / "row.json").unlink()
    (root / "micro_scratch_finetune" / "finished.json").unlink()
    monkeypatch.setattr(inbetween, "run_row", real)
    capsys.readouterr()
    assert "partial (resumes)" in dry_run(argv, cfg)
    run_sweep(argv, cfg)
    out = capsys.readouterr().out
    assert "nano_pretrained: done, skipped" in out and "micro_pretrained: done, skipped" in out
    assert "resuming" in out and "micro_scratch_finetune" in out
    state = json.loads((root / "sweep.json").read_text())
    assert all(r["status"] == "done" for r in state["rows"].values())
    assert len(list(csv.reader(open(root / "summary.csv")))) == 1 + 4 + 1

    # mofusion report regenerates the summary from the finished rows alone
    from mofusion.cli.main import main

    out_dir = tmp_path / "report"
    assert main(["report", str(root), "--out", str(out_dir), "--metrics", "L2Q@5"]) == 0
    assert "nano_scratch" in (out_dir / "summary.md").read_text() and (out_dir / "losses.png").exists()
    # every logger: TensorBoard's hparams view gets one version per row, wandb (offline) a summary run
    monkeypatch.setenv("WANDB_MODE", "offline")
    assert main(["report", str(root), "--out", str(tmp_path / "r3"), "--loggers", "csv,tensorboard,wandb",
                 "--metrics", "L2Q@5,L2P@5"]) == 0
    tb = tmp_path / "r3" / "summary_logs" / "tensorboard"
    assert sorted(p.name for p in tb.iterdir()) == ["micro_pretrained", "micro_scratch", "nano_pretrained",
                                                    "nano_scratch"]
    assert all(any(q.name.startswith("events.out") for q in p.iterdir()) for p in tb.iterdir())
    assert list((tmp_path / "r3" / "summary_logs" / "wandb").glob("offline-run-*"))
    assert main(["report", str(tmp_path / "nope")]) == 2
    assert main(["report", str(root), "--metrics", "L2Q@45", "--out", str(tmp_path / "r2")]) == 2
    assert "no L2Q at n=45" in capsys.readouterr().err


def test_scratch_needs_fitted_statistics_and_unknown_inits_are_named(tmp_path):
    from mofusion.errors import ConfigError
    from mofusion.run.inbetween import run_finetune_inbetween
    from mofusion.run.sweep import grid

    argv = _argv(tmp_path)
    with pytest.raises(ConfigError, match="canonical_stats=data"):
        run_finetune_inbetween(compose([*argv, "init_from=scratch", "adapter.canonical_stats=backbone"]))
    with pytest.raises(ConfigError, match="sweep.inits"):
        grid(compose([*argv, "sweep.inits=[pretrained,frozen]"]))
    with pytest.raises(ConfigError, match="inbetween.sampler"):
        compose([*argv, "inbetween.sampler=euler"])
