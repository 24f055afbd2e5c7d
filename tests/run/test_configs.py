"""Every shipped config composes onto its schema (torchtune's rule: each one tested)."""

from __future__ import annotations

import pytest

from mofusion.data.config import conf_dir
from mofusion.run.config import compose

GROUPS = {g: sorted(p.stem for p in (conf_dir() / g).glob("*.yaml")) for g in ("experiment", "model", "trainer", "logger")}


@pytest.mark.parametrize("group,name", [(g, n) for g, names in GROUPS.items() for n in names])
def test_every_shipped_config_composes(group, name):
    cfg = compose([f"{group}={name}"])
    assert cfg.data is not None and cfg.model.width % cfg.model.heads == 0
    if group == "model":
        assert cfg.preset == name


def test_groups_are_not_empty():
    assert {"pretrain", "pretrain_30fps"} <= set(GROUPS["experiment"])
    assert {"tiny", "small", "paper"} <= set(GROUPS["model"])
    assert {"default", "cpu", "ddp", "fsdp"} <= set(GROUPS["trainer"])
    assert {"default", "csv", "tensorboard", "none"} <= set(GROUPS["logger"])


def test_thirty_fps_continuation_is_a_config():
    cfg = compose(["experiment=pretrain_30fps", "run.init_from=/some/ckpt"])
    assert cfg.data.fps == 30.0 and cfg.stage == "pretrain" and cfg.run.init_from == "/some/ckpt"


def test_fsdp_wraps_every_block_and_ddp_tolerates_unused_cross_attention():
    from lightning.pytorch.strategies import DDPStrategy, FSDPStrategy

    from mofusion.nn.denoiser import Block
    from mofusion.run.trainer import build_strategy

    s = build_strategy(compose(["trainer=fsdp"]))
    assert isinstance(s, FSDPStrategy) and Block in s.kwargs["auto_wrap_policy"]._module_classes
    d = build_strategy(compose(["trainer=ddp"]))
    assert isinstance(d, DDPStrategy) and d._ddp_kwargs["find_unused_parameters"]


def test_tensorboard_without_the_package_says_how_to_install(tmp_path, monkeypatch):
    import importlib.util

    from mofusion.run.config import ConfigError
    from mofusion.run.trainer import build_loggers

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda n, *a: None if n.startswith("tensorboard") else real(n, *a))
    with pytest.raises(ConfigError, match="pip install 'mofusion\\[tensorboard\\]'"):
        build_loggers(compose(["logger=tensorboard"]), tmp_path)
