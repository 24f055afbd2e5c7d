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


def _restated(y: dict, base: dict, path=()) -> list[str]:
    out = []
    for k, v in y.items():
        b = base.get(k, object()) if isinstance(base, dict) else object()
        if isinstance(v, dict) and isinstance(b, dict):
            out += _restated(v, b, path + (k,))
        elif v == b:
            out.append(".".join(path + (k,)))
    return out


def test_shipped_yaml_states_only_what_it_changes():
    """Defaults live in the dataclasses: a shipped YAML that restates one can silently contradict it
    later. Model presets are definitions, not restatements, and are left out."""
    from dataclasses import asdict

    from omegaconf import OmegaConf

    from mofusion.configs import AdapterConfig
    from mofusion.data.config import DataConfig, conf_dir
    from mofusion.data.source import source_class
    from mofusion.run.config import ExperimentConfig, LoggerConfig, TrainerConfig, _deep_merge

    conf = conf_dir()
    load = lambda f: OmegaConf.to_container(OmegaConf.load(f)) or {}  # noqa: E731
    bad = []
    for group, schema in (("adapter", AdapterConfig), ("logger", LoggerConfig), ("trainer", TrainerConfig)):
        for f in sorted((conf / group).glob("*.yaml")):
            bad += [f"{f.name}: {k}" for k in _restated(load(f), asdict(schema()))]
    for f in sorted((conf / "data").glob("*.yaml")):
        bad += [f"data/{f.name}: {k}" for k in _restated(load(f), asdict(source_class(f.stem).config_class()))]
    defaults = asdict(ExperimentConfig())
    defaults["data"] = asdict(DataConfig())

    def effective(name: str) -> dict:
        y = load(conf / "experiment" / f"{name}.yaml")
        parent = y.pop("extends", None)
        y.pop("defaults", None)
        return _deep_merge(effective(parent) if parent else defaults, y)

    for f in sorted((conf / "experiment").glob("*.yaml")):
        y = load(f)
        parent = y.pop("extends", None)
        y.pop("defaults", None)
        bad += [f"experiment/{f.name}: {k}" for k in _restated(y, effective(parent) if parent else defaults)]
    assert not bad, bad


def test_the_pipeline_scripts_name_shipped_experiments():
    """Each `experiment=NAME` in benchmarks/*.sh is a shipped config (a `$split`-style name expands over its loop's
    words), so a renamed recipe cannot leave a pipeline script pointing at nothing."""
    import re
    from pathlib import Path

    scripts = sorted((Path(__file__).resolve().parents[2] / "benchmarks").glob("*.sh"))
    assert any(p.name == "joint_pipeline.sh" for p in scripts)
    named = set()
    for p in scripts:
        text = p.read_text()
        loops = dict(re.findall(r"for (\w+) in ([^;]+);", text))
        for name in re.findall(r'experiment="?([\w$]+)"?', text):
            var = re.search(r"\$(\w+)", name)
            words = loops[var.group(1)].split() if var else [None]
            named |= {name if w is None else name.replace(f"${var.group(1)}", w) for w in words}
    assert {"pretrain_joint_frame", "finetune_music2dance_phase_mixed_long", "text2motion_compositional"} <= named
    assert named <= set(GROUPS["experiment"]), sorted(named - set(GROUPS["experiment"]))


def test_the_training_music_shares_no_song_with_the_validation_music(tmp_path):
    """benchmarks/training_music.sh links every track of the eight game-music packages but the one
    benchmarks/validation_music.sh takes from each: no file is in both folders, by name or by content."""
    import hashlib
    import subprocess
    from pathlib import Path

    games = ("gunroar", "mu-cade", "noiz2sa", "parsec47", "rrootage", "titanion", "torus-trooper", "tumiki-fighters")
    missing = [g for g in games if not Path("/usr/share/games", g).is_dir()]
    if missing:
        pytest.skip(f"Debian game-music packages not installed: {', '.join(f'{g}-data' for g in missing)}")
    bench = Path(__file__).resolve().parents[2] / "benchmarks"
    folders = {}
    for script in ("validation_music.sh", "training_music.sh"):
        out = tmp_path / script
        subprocess.run(["bash", str(bench / script), str(out)], check=True, capture_output=True)
        folders[script] = {hashlib.sha256(p.read_bytes()).hexdigest(): p.name for p in out.iterdir()}
    val, train = folders["validation_music.sh"], folders["training_music.sh"]
    assert len(val) == 8 and len(train) >= 8 and not set(val) & set(train)
    assert not set(val.values()) & set(train.values())
