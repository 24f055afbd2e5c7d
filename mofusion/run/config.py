"""Experiment configuration: ``conf/`` groups composed with omegaconf onto dataclass schemas.

``mofusion pretrain data=bandai model=small trainer=ddp trainer.max_steps=20000 trainer.devices=8``

* ``group=name`` picks ``conf/<group>/<name>.yaml`` for the groups ``experiment``,
  ``data``, ``model``, ``trainer`` and ``logger`` (``data=bandai,builtin`` mixes sources);
* ``a.b=c`` overrides one key; ``data.*`` keys go through :func:`mofusion.data.config.compose_data`;
* an experiment YAML may hold ``defaults: {group: name}`` and values for any section.

Order, later wins: schema defaults, the experiment, the chosen groups, the overrides.
An unknown key or a wrong type is an error that lists the valid keys. The
resolved config is saved in the run folder and in every checkpoint.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from typing import Any, List, Optional

from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from mofusion.data.config import compose_data, conf_dir
from mofusion.configs import (AdapterConfig, DiffusionConfig, InbetweenConfig, Music2DanceConfig, MusicConfig,
                              OptimConfig, Text2MotionConfig, TextConfig)
from mofusion.errors import ConfigError, MoFusionError
from mofusion.nn.denoiser import DenoiserConfig

GROUPS = ("experiment", "data", "model", "trainer", "logger", "adapter")


@dataclass
class TrainerConfig:
    """Lightning Trainer options. ``strategy``: auto, ddp, ddp_spawn, fsdp (blocks auto-wrapped);
    ``precision``: auto (bf16-mixed where bf16 is fast: a CUDA device with bf16, a CPU with AMX or
    AVX512-BF16; else 32-true; every run prints what it resolved and why), 32-true, bf16-mixed, 16-mixed;
    ``num_nodes`` with torchrun or SLURM;
    ``max_time``: a wall-clock budget "DD:HH:MM:SS" (training stops at whichever limit comes first)."""

    accelerator: str = "auto"
    devices: Any = "auto"
    num_nodes: int = 1
    strategy: str = "auto"
    precision: str = "auto"
    max_steps: int = 2000
    max_time: Optional[str] = None
    val_check_interval: int = 250
    log_every_n_steps: int = 10
    gradient_clip_val: float = 1.0
    enable_progress_bar: bool = True
    deterministic: bool = False


@dataclass
class LoggerConfig:
    """Loggers: CSV always (unless ``logger=none``), wandb offline unless ``wandb_mode`` or ``$WANDB_MODE``
    says otherwise, TensorBoard when asked."""

    csv: bool = True
    wandb: bool = True
    tensorboard: bool = False
    wandb_mode: Optional[str] = None
    project: str = "mofusion"
    #: runs that belong together (a sweep's rows): wandb's group, and a ``group`` hyperparameter in every logger
    group: Optional[str] = None


@dataclass
class CheckpointConfig:
    """``last.ckpt`` plus the best ``save_top_k`` by validation loss, written after every validation
    (``trainer.val_check_interval`` steps)."""

    save_top_k: int = 2


@dataclass
class RunConfig:
    """Where and how: ``out_dir/name``; ``resume``: None, "last", "auto" (continue the folder's last.ckpt
    when there is one, else start: the same command resumes a run a session's end cut off) or a checkpoint
    path; samples and the loss plot written at the end (``render``: and a GIF of the samples, which the
    wandb logger gets as a video); ``threads``: torch intra-op threads (None: torch's default)."""

    name: Optional[str] = None
    out_dir: str = "runs"
    seed: int = 0
    resume: Optional[str] = None
    init_from: Optional[str] = None
    num_samples: int = 4
    sample_frames: int = 120
    sample_steps: int = 50
    plot: bool = True
    threads: Optional[int] = None
    #: also render the end-of-run samples side by side (``samples/samples.gif``), logged to wandb as a video
    render: bool = False


@dataclass
class PipelineConfig:
    """``mofusion row``: one row of an ablation table end to end, from a pretraining checkpoint. For
    in-betweening: adapter warm-up (``warmup_*``; skipped without an adapter), fine-tuning (this
    experiment's trainer and optim), then the in-betweening benchmark on ``benchmark_data`` (Bandai-Namco
    by default; ``benchmark_root`` its folder) for each of ``postprocessors``, ``lengths``. For text and
    music rows: fine-tuning, then the recognition benchmark on the experiment's Bandai-Namco split or the
    music-to-dance benchmark, at ``guidance``."""

    warmup_steps: int = 300
    warmup_lr: float = 1.0e-3
    # a guard only: the warm-up stops at warmup_steps (the old 3-minute budget cut the headline row's at 80)
    warmup_max_time: Optional[str] = "00:01:00:00"
    postprocessors: List[str] = field(default_factory=lambda: ["delta"])
    lengths: List[int] = field(default_factory=lambda: [5, 15, 30])
    #: the benchmark's data: any registered source with a test split (lafan1 with benchmark_root=DIR)
    benchmark_data: str = "bandai"
    benchmark_root: Optional[str] = None
    #: text and music rows (stages finetune_text2motion / finetune_music2dance): the guidance scales
    #: scored (text: the one chosen on validation is marked), samples per test clip or song (None: the
    #: benchmark's default, 10 / 4) and respaced sampling steps
    guidance: List[float] = field(default_factory=lambda: [1.0, 2.5, 5.0])
    samples: Optional[int] = None
    sample_steps: int = 20
    #: at most this many test and validation clips in a text row (quick checks)
    limit: Optional[int] = None
    #: music rows: also every dance retimed onto its song's beats (mofusion.tasks.beats), as rows of their own
    beat_refine: bool = False
    #: music rows: also every dance the best of this many samples on its song's beats
    #: (mofusion.tasks.beats.select_on_beats), as rows of their own; 1: not
    best_of: int = 1


@dataclass
class SweepConfig:
    """``mofusion sweep``: a grid of ``mofusion row`` runs, model ``presets`` x ``inits`` (``pretrained``: from
    a pretraining of that preset, run once per preset and shared by its rows; ``scratch``: the same fine-tuning
    from a random backbone). Each preset's pretraining is ``pretrain_experiment`` with ``pretrain_overrides``
    (key=value, e.g. a step budget). The rows and the summary live in ``run.out_dir/<run.name>``; the loggers'
    group is ``logger.group`` (default: the sweep's name). ``metrics``: the summary's headline columns and
    plots, as ``L2Q@30`` (the first post-processor's scores)."""

    presets: List[str] = field(default_factory=lambda: ["nano", "micro", "tiny"])
    inits: List[str] = field(default_factory=lambda: ["pretrained", "scratch"])
    pretrain_experiment: str = "inbetween_pretrain"
    pretrain_overrides: List[str] = field(default_factory=list)
    #: a folder holding finished ``pretrain_<preset>`` runs to share (another sweep's): None, this sweep's own
    pretrain_from: Optional[str] = None
    metrics: List[str] = field(default_factory=lambda: ["L2Q@15", "L2Q@30", "L2P@15", "L2P@30"])


@dataclass
class ExperimentConfig:
    stage: str = "pretrain"
    preset: str = "tiny"
    data: Any = None
    model: DenoiserConfig = field(default_factory=DenoiserConfig)
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    run: RunConfig = field(default_factory=RunConfig)
    adapter: AdapterConfig = field(default_factory=AdapterConfig)
    inbetween: InbetweenConfig = field(default_factory=InbetweenConfig)
    pipeline: PipelineConfig = field(default_factory=PipelineConfig)
    text: TextConfig = field(default_factory=TextConfig)
    music: MusicConfig = field(default_factory=MusicConfig)
    text2motion: Text2MotionConfig = field(default_factory=Text2MotionConfig)
    music2dance: Music2DanceConfig = field(default_factory=Music2DanceConfig)
    sweep: SweepConfig = field(default_factory=SweepConfig)


def _load_group(group: str, name: str) -> dict:
    path = conf_dir() / group / f"{name}.yaml"
    if not path.exists():
        have = sorted(p.stem for p in (conf_dir() / group).glob("*.yaml"))
        raise ConfigError(f"{group}={name}: no {path}; valid: {have}")
    return OmegaConf.to_container(OmegaConf.load(path)) or {}


def _load_experiment(name: str, seen: tuple = ()) -> dict:
    """An experiment YAML; ``extends: other`` first loads ``conf/experiment/other.yaml`` and merges this one
    onto it (dicts key by key, anything else replaced), so ablation rows state only what they change."""
    if name in seen:
        raise ConfigError(f"experiment={name}: 'extends' loops through {list(seen)}")
    exp = _load_group("experiment", name)
    parent = exp.pop("extends", None)
    if not parent:
        return exp
    return _deep_merge(_load_experiment(parent, seen + (name,)), exp)


def _deep_merge(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = _deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _merge(base, other, where: str):
    try:
        return OmegaConf.merge(base, other)
    except OmegaConfBaseException as e:
        key = getattr(e, "full_key", None) or ""
        head = key.split(".")[0] if key else ""
        node = base[head] if head and head in base and OmegaConf.is_config(base[head]) else base
        valid = sorted(str(k) for k in node.keys())
        msg = str(getattr(e, "msg", None) or e).splitlines()[0]
        raise ConfigError(f"{where}: {msg}; valid keys{f' of {head}' if node is not base else ''}: {valid}") from None


def compose(argv: list[str], stage: str = "pretrain") -> ExperimentConfig:
    """Compose an :class:`ExperimentConfig` from ``group=name`` and ``a.b=c`` arguments."""
    picks: dict[str, str] = {}
    dotted: list[str] = []
    for a in argv:
        if "=" not in a:
            raise ConfigError(f"argument {a!r} is not key=value")
        k, v = a.split("=", 1)
        if k == "init_from":  # the stage hand-off, as the commands spell it
            dotted.append(f"run.init_from={v}")
            continue
        if k in GROUPS:
            picks[k] = v
        else:
            dotted.append(a)
    exp = _load_experiment(picks.get("experiment", stage))
    defaults = {**exp.pop("defaults", {}), **picks}
    exp_data = exp.pop("data", {}) or {}
    schema = OmegaConf.structured(ExperimentConfig)
    schema.data = None
    cfg = _merge(schema, {k: v for k, v in exp.items()}, f"experiment={picks.get('experiment', stage)}")
    model_name = defaults.get("model", "tiny")
    cfg = _merge(cfg, {"model": _load_group("model", model_name), "preset": model_name}, f"model={model_name}")
    for g in ("trainer", "logger", "adapter"):
        if g in defaults:
            cfg = _merge(cfg, {g: _load_group(g, defaults[g])}, f"{g}={defaults[g]}")
    data_over = [d for d in dotted if d.startswith("data.")]
    rest = [d for d in dotted if not d.startswith("data.")]
    if rest:
        try:
            over = OmegaConf.from_dotlist(rest)
        except Exception as e:  # omegaconf's errors, and yaml's for a malformed list or dict value
            msg = str(e).replace("\n", " ")
            raise ConfigError(f"bad override in {rest}: {msg} (quote items that hold '=' or brackets: "
                              "key=[\"a=1\",\"b=[2]\"])") from None
        bad = [k for k in over.keys() if k not in cfg or k == "data"]
        if bad:
            raise ConfigError(f"unknown key {bad[0]!r}; valid top-level keys: {sorted(k for k in cfg.keys())}")
        cfg = _merge(cfg, over, "overrides")
    out: ExperimentConfig = OmegaConf.to_object(cfg)
    if "data" in picks and isinstance(exp_data.get("sources"), dict):
        # data= on the command line picks the sources: the experiment's options for the others do not apply
        from mofusion.data.config import parse_selection

        chosen = set(parse_selection(picks["data"]))
        exp_data = {**exp_data, "sources": {k: v for k, v in exp_data["sources"].items() if k in chosen}}
    try:
        out.data = compose_data(defaults.get("data", "builtin"), data_over, base=exp_data)
    except MoFusionError as e:
        raise ConfigError(str(e)) from None
    check_ranges(out)
    return out


def check_ranges(cfg: ExperimentConfig) -> None:
    """Ranges of the training keys, checked once the config is composed, each error naming its key
    (the data keys are checked by :func:`mofusion.data.config.compose_data`)."""
    import math

    def need(ok: bool, key: str, value, rule: str) -> None:
        if not ok:
            raise ConfigError(f"{key}={value}: {rule}")

    o, t, r, d = cfg.optim, cfg.trainer, cfg.run, cfg.diffusion
    need(math.isfinite(o.lr) and o.lr > 0, "optim.lr", o.lr, "a positive learning rate")
    need(math.isfinite(o.min_lr) and 0 <= o.min_lr <= o.lr, "optim.min_lr", o.min_lr, f"in [0, optim.lr={o.lr:g}]")
    need(o.warmup_steps >= 0, "optim.warmup_steps", o.warmup_steps, "0 or more")
    need(o.weight_decay >= 0, "optim.weight_decay", o.weight_decay, "0 or more")
    need(len(o.betas) == 2 and all(0 <= b < 1 for b in o.betas), "optim.betas", o.betas, "two values in [0, 1)")
    need(o.ema_decay is None or 0 <= o.ema_decay < 1, "optim.ema_decay", o.ema_decay, "in [0, 1), or null for no EMA")
    need(o.total_steps is None or o.total_steps >= 1, "optim.total_steps", o.total_steps, "at least 1, or null")
    need(t.max_steps == -1 or t.max_steps >= 1, "trainer.max_steps", t.max_steps,
         "give a positive step count, or -1 to train until trainer.max_time")
    need(t.val_check_interval >= 1, "trainer.val_check_interval", t.val_check_interval, "at least 1")
    need(t.log_every_n_steps >= 1, "trainer.log_every_n_steps", t.log_every_n_steps, "at least 1")
    need(t.gradient_clip_val >= 0, "trainer.gradient_clip_val", t.gradient_clip_val, "0 (off) or more")
    need(t.num_nodes >= 1, "trainer.num_nodes", t.num_nodes, "at least 1")
    need(r.num_samples >= 0, "run.num_samples", r.num_samples, "0 or more")
    need(r.sample_frames >= 1, "run.sample_frames", r.sample_frames, "at least 1")
    need(r.sample_steps >= 1, "run.sample_steps", r.sample_steps, "at least 1")
    need(d.num_steps >= 1, "diffusion.num_steps", d.num_steps, "at least 1")
    need(0 <= d.cond_drop <= 1, "diffusion.cond_drop", d.cond_drop, "a probability in [0, 1]")
    need(0 <= d.clean_spans <= 1, "diffusion.clean_spans", d.clean_spans, "a probability in [0, 1]")
    from mofusion.diffusion.samplers import SAMPLERS
    need(cfg.inbetween.sampler in SAMPLERS, "inbetween.sampler", cfg.inbetween.sampler, f"one of {sorted(SAMPLERS)}")
    need(cfg.inbetween.sample_steps >= 1, "inbetween.sample_steps", cfg.inbetween.sample_steps, "at least 1")
    need(cfg.pipeline.best_of >= 1, "pipeline.best_of", cfg.pipeline.best_of, "at least 1 sample a dance")


def to_dict(cfg: ExperimentConfig) -> dict:
    """The resolved config as plain data (saved with the run and in checkpoints)."""
    d = asdict(cfg)
    return d


def to_yaml(cfg: ExperimentConfig) -> str:
    return OmegaConf.to_yaml(OmegaConf.create(to_dict(cfg)))


def section_names() -> list[str]:
    return [f.name for f in fields(ExperimentConfig)]
