"""Adapter warm-up end to end on CPU: the backbone stays frozen, the adapter learns, the hand-off is strict."""

from __future__ import annotations

import pytest
import torch

from mofusion.run.config import ConfigError, compose
from mofusion.run.pretrain import run_adapter_warmup, run_pretrain
from tests.conftest import write_lafan1_like
from tests.stages.test_pretrain import TINY


def test_warmup_trains_only_the_adapter(tmp_path):
    common = [f"data.cache_dir={tmp_path / 'cache'}", f"run.out_dir={tmp_path / 'runs'}", "logger=none",
              "trainer.accelerator=cpu", "trainer.enable_progress_bar=false"]
    pre = run_pretrain(compose([*TINY, *common, "trainer.max_steps=5", "trainer.val_check_interval=5",
                                "run.num_samples=0", "run.name=pre"]))
    ckpt = pre / "checkpoints" / "last.ckpt"
    clips = tmp_path / "clips"
    for i in range(10):
        write_lafan1_like(clips / f"walk{i}_subject1.bvh", seed=i, frames=90)
    args = ["experiment=adapter_warmup", f"init_from={ckpt}", "data=bvh_folder", f"data.root={clips}",
            "data.skeleton=native", "data.batch_size=4", "data.max_frames=32", "data.prepare_workers=0",
            "data.val_fraction=0.2", "adapter=skeleton", "trainer.max_steps=6", "trainer.val_check_interval=3",
            *common, "run.name=adapt"]
    run = run_adapter_warmup(compose(args))
    a = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    p = torch.load(ckpt, map_location="cpu", weights_only=False)
    assert a["global_step"] == 6
    assert any(k.startswith("backbone.denoiser.") for k in p["state_dict"])
    for k, v in p["state_dict"].items():  # one backbone layout in every stage: the same keys
        assert torch.equal(a["state_dict"][k], v), k  # frozen
    ident = torch.tensor([1.0, 0, 0, 0, 1, 0])
    offsets = a["state_dict"]["adapter.rest_offset"]
    assert offsets.shape == (22, 6) and not torch.allclose(offsets, ident.expand_as(offsets), atol=1e-3)
    # the stage hand-off is strict, and a pretraining checkpoint is required
    with pytest.raises(ConfigError, match="init_from"):
        run_adapter_warmup(compose([a for a in args if not a.startswith("init_from")] + ["run.name=none"]))
    from mofusion.stages.adapter_warmup import AdapterWarmupModule

    m = AdapterWarmupModule.load_from_checkpoint(run / "checkpoints" / "last.ckpt", map_location="cpu",
                                                 weights_only=False)
    assert set(m.trainable()) == {"adapter.rest_offset"}  # the LaFAN1-like rig's groups match the canonical sizes
    next(m.backbone.parameters()).requires_grad_(True)
    with pytest.raises(RuntimeError, match="non-adapter parameters require gradients"):
        m.on_fit_start()
