"""One checkpoint contract: every stage writes the same block, one reader validates it, and a stage
defined only here trains, checkpoints, resumes and loads with no edit under ``run/`` or ``cli/``."""

from __future__ import annotations

import pytest
import torch

from mofusion.configs import OptimConfig
from mofusion.data.batch import MotionBatch
from mofusion.errors import ConfigError
from mofusion.nn.backbone import Backbone
from mofusion.run.config import compose
from mofusion.run.trainer import train_stage
from mofusion.stages.checkpoint import (CHECKPOINT_FORMAT, META_KEYS, StageModule, file_sha256, load_stage,
                                        parent_of, read_checkpoint, register_stage)
from mofusion.stages.common import adamw_warmup_cosine, diffusion_inputs, masked_mse, step_generator
from mofusion.stages.pretrain import data_meta
from tests.stages.test_finetune_inbetween import runs  # noqa: F401  (the module-scoped fixture)
from tests.stages.test_pretrain import TINY

STAGES = {"pre": "pretrain", "warm": "adapter_warmup", "ft": "finetune_inbetween"}


def test_every_stage_writes_the_block_and_the_reader_checks_it(runs, tmp_path):  # noqa: F811
    parents = {"pre": None, "warm": "pre", "ft": "warm"}
    for run, stage in STAGES.items():
        path = runs[run] / "checkpoints" / "last.ckpt"
        ck = read_checkpoint(path, expect=stage)
        assert ck.stage == stage and set(META_KEYS) <= set(ck.meta) and ck.meta["format"] == CHECKPOINT_FORMAT
        assert ck.meta["run_config"]["run"]["name"] == run and ck.meta["normalizer"]["mean"].ndim == 1
        assert any(k.startswith("backbone.denoiser.") for k in ck.state_dict)  # one backbone layout everywhere
        if parents[run] is None:
            assert ck.meta["parent"] is None
        else:
            p = runs[parents[run]] / "checkpoints" / "last.ckpt"
            assert ck.meta["parent"] == {"path": str(p.resolve()), "sha256": file_sha256(p)}
        assert type(load_stage(path)).stage_name == stage
        for other in set(STAGES.values()) - {stage}:  # the wrong stage: one line naming the file and both stages
            article = "an" if stage[0] in "aeiou" else "a"
            with pytest.raises(ConfigError, match=rf"^{path}: {article} {stage} checkpoint; expected {other}$"):
                read_checkpoint(path, expect=other)
    # an older format, no block at all, not a checkpoint
    ck = torch.load(runs["pre"] / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    ck["mofusion"]["format"] = 1
    old = tmp_path / "old.ckpt"
    torch.save(ck, old)
    with pytest.raises(ConfigError, match=r"old\.ckpt: a pretrain checkpoint of format 1, this MoFusion reads format 2"):
        load_stage(old, expect="pretrain")
    del ck["mofusion"]
    torch.save(ck, old)
    with pytest.raises(ConfigError, match="not a MoFusion checkpoint"):
        read_checkpoint(old)
    with pytest.raises(ConfigError, match="no checkpoint there"):
        read_checkpoint(tmp_path / "none.ckpt", expect="pretrain")


@register_stage("test_denoise_l1")
class DenoiseL1Stage(StageModule):
    """A stage that exists only in this test: the pretraining backbone, fine-tuned with an L1 x0 loss."""

    def __init__(self, backbone: dict, optim: dict, data_meta: dict, seed: int = 0, run_config: dict | None = None):
        super().__init__()
        self.save_hyperparameters()
        self.optim_cfg = OptimConfig(**optim)
        self.backbone = Backbone.from_hparams(backbone["model"], backbone["diffusion"], data_meta["feature_dim"],
                                              self.optim_cfg.ema_decay)

    def data_description(self) -> dict:
        m = self.hparams.data_meta
        return {"num_joints": m["num_joints"], "skeleton": m["skeleton"], "fps": m["fps"]}

    def training_step(self, batch: MotionBatch, batch_idx: int):
        g = step_generator(self.hparams.seed, self.global_step, 0, batch.features.device)
        t, _, x_t = diffusion_inputs(self.backbone.schedule, batch.features, g)
        loss = (self.backbone.denoiser(x_t, t, batch.mask, None) - batch.features).abs().mean()
        self.log("train/loss", loss)
        return loss

    def validation_step(self, batch: MotionBatch, batch_idx: int):
        g = step_generator(self.hparams.seed, batch_idx, 0, batch.features.device, salt=1)
        t, _, x_t = diffusion_inputs(self.backbone.schedule, batch.features, g)
        pred = self.backbone.eval_denoiser()(x_t, t, batch.mask, None)
        self.log("val/loss", masked_mse(pred, batch.features, batch.mask).mean())

    def on_train_batch_end(self, outputs, batch, batch_idx):
        self.backbone.update_ema()

    def configure_optimizers(self):
        return adamw_warmup_cosine(self.backbone.denoiser, self.optim_cfg, 10, self.device.type, self._trainer)


def test_a_stage_defined_in_a_test_trains_resumes_and_loads(runs, tmp_path):  # noqa: F811
    from dataclasses import asdict

    from mofusion.run.config import to_dict
    from mofusion.run.pretrain import load_init

    init = runs["pre"] / "checkpoints" / "last.ckpt"

    def make(cfg, dm):
        hp = read_checkpoint(cfg.run.init_from, expect="pretrain").hparams
        m = DenoiseL1Stage(backbone={k: hp[k] for k in ("model", "diffusion")}, optim=asdict(cfg.optim),
                           data_meta=data_meta(dm), seed=cfg.run.seed, run_config=to_dict(cfg))
        load_init(m.backbone, cfg.run.init_from, prefix="backbone.", what="the backbone")
        m.parent = parent_of(cfg.run.init_from)
        return m

    common = [*TINY, f"data.cache_dir={tmp_path / 'cache'}", f"run.out_dir={tmp_path / 'runs'}", "logger=csv",
              "trainer.val_check_interval=3", f"init_from={init}", "run.name=l1", "optim.total_steps=6"]
    run = train_stage(compose([*common, "trainer.max_steps=3"]), make)
    run = train_stage(compose([*common, "trainer.max_steps=6", "run.resume=last"]), make)
    ck = read_checkpoint(run / "checkpoints" / "last.ckpt", expect="test_denoise_l1")
    assert ck.meta["parent"]["sha256"] == file_sha256(init)  # kept across the resume
    assert torch.load(run / "checkpoints" / "last.ckpt", weights_only=False)["global_step"] == 6
    m = load_stage(run / "checkpoints" / "last.ckpt", expect="test_denoise_l1")
    assert isinstance(m, DenoiseL1Stage) and not m.training
    with pytest.raises(ConfigError, match="a test_denoise_l1 checkpoint; expected pretrain"):
        load_stage(run / "checkpoints" / "last.ckpt", expect="pretrain")


def test_every_shipped_stage_module_is_imported_by_the_loader():
    """load_stage in a fresh process finds every stage the package registers (a missing entry only shows
    where no other import happened to load the module first)."""
    import re

    from mofusion.stages.checkpoint import BUILTIN_STAGE_MODULES
    from tests.conftest import REPO

    defining = {f"mofusion.stages.{p.stem}" for p in (REPO / "mofusion" / "stages").glob("*.py")
                if re.search(r"^@register_stage\(", p.read_text(), re.M)}
    assert defining and defining <= set(BUILTIN_STAGE_MODULES), sorted(defining - set(BUILTIN_STAGE_MODULES))
