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
    with pytest.raises(ConfigError, match="a finetune_text2motion checkpoint; expected pretrain"):
        read_checkpoint(run / "checkpoints" / "last.ckpt", expect="pretrain")
    with pytest.raises(ConfigError, match="canonical skeleton for now"):
        run_finetune_text2motion(compose([*args, "adapter=skeleton", "run.name=adapted", "trainer.max_steps=1"]))
    assert main(["finetune", "experiment=finetune_text2motion", "init_from=" + str(tmp_path / "none.ckpt")]) == 2
    assert "no checkpoint there" in capsys.readouterr().err
