"""``mofusion pretrain``: compose, prepare the data, train, then write samples and the loss plot."""

from __future__ import annotations

import logging
import os
import re
import time
from dataclasses import asdict, replace
from pathlib import Path

import lightning as L
import numpy as np
import torch

from mofusion.data.datamodule import MotionDataModule
from mofusion.run.config import ConfigError, ExperimentConfig, to_dict
from mofusion.run.trainer import build_trainer, mark_finished, resume_path, run_folder
from mofusion.stages.common import FULL_SPAN
from mofusion.errors import MoFusionError
from mofusion.stages.adapter_warmup import AdapterWarmupModule
from mofusion.stages.checkpoint import load_stage, parent_of, read_checkpoint
from mofusion.stages.common import canonical_frames
from mofusion.stages.pretrain import PretrainModule, data_meta, module_config
from mofusion.utils.io import atomic_np_savez
from mofusion.formats.bvh_motion import save_bvh
from mofusion.motion.features import decode
from mofusion.run.trainer import launch_rank

log = logging.getLogger("mofusion.run")


def load_init(module: torch.nn.Module, path: str, expect: str | tuple[str, ...] = "pretrain", prefix: str = "",
              what: str = "the model"):
    """Stage hand-off through :func:`load_stage`: the ``expect`` stage saved at ``path`` is rebuilt, and its
    weights (those under ``prefix``, with it removed) go into ``module``, strictly. Returns the loaded stage."""
    src = load_stage(path, expect=expect)
    state = src.state_dict()
    if prefix:
        state = {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}
    load_weights(module, state, path, what)
    return src


def load_weights(module: torch.nn.Module, state: dict, path: str, what: str) -> None:
    """Strict stage hand-off: ``state`` into ``module``; missing or unexpected keys are a one-line error."""
    result = module.load_state_dict(state, strict=False)
    if result.missing_keys or result.unexpected_keys:
        raise ConfigError(f"init_from={path}: {what} does not fit: missing keys {result.missing_keys[:10]}, unexpected "
                          f"keys {result.unexpected_keys[:10]}")


def write_samples(module: PretrainModule, out: Path, num: int, frames: int, steps: int | None, seed: int = 0,
                  progress: bool = False, text: list[str] | None = None, guidance: float = 1.0,
                  names: list[str] | None = None, music=None, refine=None, best_of=None, keep: dict | None = None,
                  **mixing) -> list[Path]:
    """Sample ``num`` clips (conditioned on ``text``, one sentence per clip, and / or ``music`` (features
    (num, frames, 35), mask), with guidance scale ``guidance``), decode them through FK on the module's
    skeleton, write ``<name>.bvh`` and ``<name>.npz`` (default names ``sample_XX``). ``mixing``: the
    alternating-control arguments of :meth:`CanonicalSampling.sample` (``fine_text``, ``fine_music``,
    ``gamma``), or ``window=(frames, overlap)`` for :meth:`CanonicalSampling.sample_long`. ``refine``:
    ``(BeatRefineConfig, beat times (s))``: every clip retimed onto those beats
    (:func:`~mofusion.tasks.beats.beat_refine`), its warp saved as ``beat_time`` (the sampled frame each
    frame shows). ``best_of``: ``(K, beat times (s))``: K candidates are sampled for each clip and the one
    whose pauses lie best on those beats is kept (:func:`~mofusion.tasks.beats.select_on_beats`, before any
    refinement); each clip's candidates' objectives are saved as ``beat_choice`` and the kept one's index as
    ``beat_chosen``. ``keep``: more arrays every clip's .npz holds (``generate``: the song and its beats)."""
    names = names or [f"sample_{i:02d}" for i in range(num)]
    said = text or mixing.get("fine_text")  # the prompts, coarse or fine, saved with the clips
    g = torch.Generator(device=module.device).manual_seed(seed)
    window = mixing.pop("window", None)
    K = 1 if best_of is None else int(best_of[0])
    if K > 1:  # every per-clip argument once per candidate: candidate c of clip i is row i K + c
        if "contrasts" in mixing:  # its lists are per contrast, then per clip: not repeated here
            raise ValueError("best_of does not combine with contrasts")
        text, music = each_candidate(text, K), each_candidate(music, K)
        mixing = {key: each_candidate(v, K) for key, v in mixing.items()}
    if window is not None:  # overlapping in-painted windows
        x = module.sample_long(num * K, frames, window[0], window[1], steps=steps, generator=g, text=text,
                               guidance=guidance, music=music, progress=progress).float().cpu()
    else:
        x = module.sample(num * K, frames, steps=steps, generator=g, progress=progress, text=text,
                          guidance=guidance, music=music, **mixing).float().cpu()
    out.mkdir(parents=True, exist_ok=True)
    skel, fps = module.skeleton, float(module.meta["fps"])
    choice = None
    if K > 1:
        from mofusion.tasks.beats import select_on_beats

        x = x.reshape(num, K, *x.shape[1:])
        choice = select_on_beats(x, skel, fps, [best_of[1]] * num)
        x = choice.take(x)
        print(f"best of {K}: each clip the candidate whose pauses lie best on the song's {len(best_of[1])} beats; "
              f"objective {float(choice.objective.min(1).values.mean()):.3f} kept, "
              f"{float(choice.objective.mean()):.3f} the candidates' mean (0: a pause on every beat)")
    warp = None
    if refine is not None:
        from mofusion.tasks.beats import beat_refine

        cfg, beats = refine
        r = beat_refine(x, skel, fps, [beats] * num, cfg)
        x, warp = r.features.float(), r.time.float().numpy()
        print(f"beat refinement: {num} clips retimed onto {len(beats)} beats; playback rate {float(r.rate.min()):.2f}-"
              f"{float(r.rate.max()):.2f}, joints moved {100 * float(r.displacement.mean()):.1f} cm on average")
    paths = []
    for i, name in enumerate(names):
        m = decode(x[i].double(), skel, fps, name=name)
        p = out / f"{name}.bvh"
        save_bvh(p, m)
        extra = {**(keep or {}), **({"text": said[i]} if said else {})}
        if warp is not None:
            extra["beat_time"] = warp[i]
        if choice is not None:
            extra["beat_choice"] = choice.objective[i].numpy()
            extra["beat_chosen"] = int(choice.index[i])
        atomic_np_savez(out / f"{name}.npz", features=x[i].numpy(), positions=m.positions().numpy(), fps=fps,
                        guidance=float(guidance), seed=int(seed), **extra)
        paths.append(p)
    return paths


def each_candidate(v, k: int):
    """A per-clip sampling argument with each clip's entry repeated ``k`` times (clip i's at rows i k ..
    i k + k - 1): lists, tensors and tuples of tensors (music features and mask); anything else (a scale, a
    seed, a module) as it is."""
    if isinstance(v, list):
        return [a for a in v for _ in range(k)]
    if isinstance(v, torch.Tensor):
        return v.repeat_interleave(k, 0)
    if isinstance(v, tuple) and v and all(isinstance(t, torch.Tensor) for t in v):
        return tuple(t.repeat_interleave(k, 0) for t in v)
    return v


def render_samples(paths: list[Path], out: Path, loggers=()) -> Path:
    """The samples side by side as a GIF; a wandb logger among ``loggers`` gets it as a video (the file
    itself, so no video library is needed)."""
    from mofusion.viz.render import render_bvh

    render_bvh(paths, out, progress=False)
    print(f"render: {out}")
    for lg in loggers:
        if type(lg).__name__ == "WandbLogger":
            import wandb

            lg.experiment.log({"samples/video": wandb.Video(str(out), format="gif")})
    return out


def prompt_slug(prompt: str, k: int) -> str:
    """A file name for the k-th clip of ``prompt``: its first words, lower case, then the index."""
    words = re.findall(r"[a-z0-9]+", prompt.lower())[:6]
    return f"{'_'.join(words) or 'prompt'}_{k:02d}"


def per_prompt(flag: str, given: list[str] | None, prompts: list[str]) -> list[str] | None:
    """A flag's prompts, one per ``prompts`` entry: one given serves them all; a count that is neither one nor
    the prompts' gets a one-line error naming ``flag``. None or empty: None."""
    if not given:
        return None
    if len(given) not in (1, len(prompts)):
        raise MoFusionError(f"{len(given)} {flag} prompts for {len(prompts)} prompts: give one, or one each")
    return list(given) * len(prompts) if len(given) == 1 else list(given)


#: the classifier-free guidance scale of ``mofusion generate`` when a prompt is given (text, text with music, and
#: alternating control: the scale the text benchmarks and the mixing rows sample at, benchmarks/README.md)
PROMPT_GUIDANCE = 2.5
#: and its respaced sampling steps with a prompt (on the standard split's validation clips 50 steps read 2 points
#: more content than the text tables' 20, at 2.3x the time: benchmarks/README.md, stop 51)
PROMPT_STEPS = 50


def _dance_alone(prompts, music) -> bool:
    """A dance to music alone (the dance defaults), not a prompt with or without music."""
    return bool(music) and not prompts


def default_guidance(prompts, music) -> float:
    """``mofusion generate``'s guidance scale when none is given: :data:`PROMPT_GUIDANCE` with a prompt,
    :data:`~mofusion.tasks.long.DANCE_GUIDANCE` for a dance to music alone."""
    from mofusion.tasks.long import DANCE_GUIDANCE

    return DANCE_GUIDANCE if _dance_alone(prompts, music) else PROMPT_GUIDANCE


def default_steps(prompts, music) -> int:
    """``mofusion generate``'s respaced sampling steps when none are given: :data:`PROMPT_STEPS` with a prompt,
    :data:`~mofusion.tasks.long.DANCE_STEPS` for a dance to music alone."""
    from mofusion.tasks.long import DANCE_STEPS

    return DANCE_STEPS if _dance_alone(prompts, music) else PROMPT_STEPS


def generate(ckpt: str, prompts: list[str], seconds: float | None, num: int, guidance: float | None,
             steps: int | None,
             out: Path, seed: int = 0, progress: bool = True, music: str | None = None,
             fine_prompts: list[str] | None = None, gamma: float | None = None,
             window_seconds: float | None = None, overlap_seconds: float | None = None,
             contrast_prompts: list[str] | None = None, contrast: float = 1.0,
             music_coarse: bool = False, music_expert: str | None = None,
             contrast_span: tuple[float, float] = FULL_SPAN, beat_refine: bool = False,
             bpm: float | None = None, best_of: int = 1,
             fine_guidance: float | None = None, coarse_anchor: float = 0.0) -> tuple[list[Path], float]:
    """``mofusion generate``: ``num`` clips per prompt (or ``num`` clips of the song alone), ``seconds`` long
    (None with ``music``: the whole song), from a text- and / or music-trained pretraining
    or a text-to-motion or music-to-dance checkpoint, in one batch; returns (BVH paths, seconds of wall time per clip).

    ``gamma``: alternating control, the prompts coarse and the fine signal ``fine_prompts`` (one, or one
    per prompt) or else the music; ``music_coarse``: the music coarse and the prompts fine instead (a
    better trade on the shared songs, benchmarks/README.md, stop 30); ``music_expert``: with ``music_coarse``, a
    music-to-dance checkpoint fine-tuned from this one reads the music
    (:class:`~mofusion.tasks.alternating.ExpertAlternation`). ``window_seconds``: longer clips go in overlapping windows of that length,
    each in-painted from the previous one's last ``overlap_seconds`` (default 1 s). None: with ``music`` and
    without ``gamma``, the dance window :data:`~mofusion.tasks.long.DANCE_WINDOW_S` with
    :data:`~mofusion.tasks.long.DANCE_OVERLAP_S` (or ``overlap_seconds``), chosen on validation songs; otherwise one
    window. 0: one window. ``contrast_prompts`` (one, or one per
    prompt): contrast guidance away from them with scale ``contrast``, at the steps ``lo T < t <= hi T`` of
    ``contrast_span`` (:meth:`~mofusion.stages.common.CanonicalSampling.sample`'s ``contrasts``).
    ``beat_refine``: each clip retimed so its pauses fall on the song's beats (:mod:`mofusion.tasks.beats`;
    librosa's beats on the 30 fps analysis grid). ``bpm``: the song's known tempo, where its beat tracker
    starts (:func:`mofusion.formats.music.music_features`; None: librosa's estimate). ``best_of``: each clip
    the best of that many samples on the song's beats (:func:`~mofusion.tasks.beats.select_on_beats`).
    ``fine_guidance``: with ``gamma``, the guidance scale at the fine signal's steps (None: ``guidance``).
    ``coarse_anchor``: with ``gamma``, the weight of the coarse signal's guidance direction added at the fine
    signal's steps (:meth:`~mofusion.stages.common.CanonicalSampling.sample`; 0: plain alternating control).
    ``guidance`` None: :func:`default_guidance`; ``steps`` None is the full chain (the CLI's default is
    :func:`default_steps`). Each clip's .npz keeps the scale and seed it was sampled with."""
    if guidance is None:
        guidance = default_guidance(prompts, music)
    if window_seconds is not None and window_seconds < 0:
        raise MoFusionError(f"--window-seconds {window_seconds:g}: give a length in seconds, or 0 for one window")
    if window_seconds and gamma is not None:
        raise MoFusionError("--window-seconds and --gamma do not combine yet: pick one")
    if gamma is not None and not prompts:
        raise MoFusionError("--gamma mixes a coarse prompt (--text) with --text-fine or --music: give --text")
    if gamma is not None and not fine_prompts and not music:
        raise MoFusionError("--gamma needs a fine signal: --text-fine \"...\" or --music SONG")
    if fine_prompts and gamma is None:
        raise MoFusionError("--text-fine is the fine signal of alternating control: give --gamma too")
    if fine_guidance is not None and gamma is None:
        raise MoFusionError("--fine-guidance scales the fine steps of alternating control: give --gamma too")
    if coarse_anchor and gamma is None:
        raise MoFusionError("--coarse-anchor pulls the fine steps of alternating control towards the coarse signal: "
                            "give --gamma too")
    if music_coarse and (gamma is None or not music or fine_prompts):
        raise MoFusionError("--music-coarse makes the music alternating control's coarse signal and the prompt its "
                            "fine one: give --text, --music and --gamma, and no --text-fine")
    if music_expert and not music_coarse:
        raise MoFusionError("--music-expert reads the coarse music of alternating control: give --music-coarse too")
    if beat_refine and not music:
        raise MoFusionError("--beat-refine retimes the dance onto a song's beats: give --music SONG")
    if best_of < 1:
        raise MoFusionError(f"--best-of {best_of}: at least 1 sample a clip")
    if best_of > 1 and not music:
        raise MoFusionError("--best-of chooses among samples by a song's beats: give --music SONG")
    fine = per_prompt("--text-fine", fine_prompts, prompts)
    if not prompts and not music:
        raise MoFusionError("no prompt: give --text \"a person walks\", --text-file FILE or --music SONG")
    if contrast_prompts:
        if not prompts or music or gamma is not None or window_seconds:
            raise MoFusionError("--text-contrast guides --text away from another prompt: give --text, without "
                                "--music, --gamma or --window-seconds")
        if any(not c.strip() for c in contrast_prompts):
            raise MoFusionError("--text-contrast: an empty prompt")
    contrasts = per_prompt("--text-contrast", contrast_prompts, prompts)
    for i, p in enumerate(prompts):
        if not p.strip():
            raise MoFusionError(f"prompt {i + 1} is empty")
    module = load_stage(ckpt, expect=("pretrain", "finetune_text2motion", "finetune_music2dance"),
                        hint="mofusion generate needs a text- or music-trained pretraining, or a text-to-motion or "
                        "music-to-dance checkpoint")
    if prompts and "text" not in module.encoders:
        raise MoFusionError(f"{ckpt}: trained without text (text.enabled=false); train with text.enabled=true")
    if music and "music" not in module.encoders:
        raise MoFusionError(f"{ckpt}: trained without music (music.enabled=false); train with music.enabled=true")
    steps = steps if steps is not None and steps < module.schedule.T else None
    fps = float(module.meta["fps"])
    window = None
    if music:
        from mofusion.formats.music import MusicFeatureOptions, load_music_features, music_window

        feats = load_music_features(music, MusicFeatureOptions(fps=fps), bpm=bpm)
        warn_far_music(module.encoders["music"], feats, music)
        frames = feats.shape[0] if seconds is None else int(round(seconds * fps))
        window = music_window(feats, 0, frames)
    else:
        frames = int(round((4.0 if seconds is None else seconds) * fps))
    if frames < 1:
        raise MoFusionError(f"--seconds {seconds:g}: at {fps:g} fps that is no frame")
    if prompts:
        text = [p for p in prompts for _ in range(num)]
        names = [prompt_slug(p, k) for p in prompts for k in range(num)]
    else:
        text, names = None, [prompt_slug(f"music {Path(music).stem}", k) for k in range(num)]
    if len(set(names)) < len(names):  # prompts whose first words agree
        names = [f"{i:03d}_{n}" for i, n in enumerate(names)]
    cond_music = None
    if window is not None:
        n = len(names)
        cond_music = (torch.from_numpy(window[0])[None].expand(n, -1, -1).contiguous(),
                      torch.from_numpy(window[1])[None].expand(n, -1).contiguous())
    mixing = {}
    if gamma is not None:
        if fine:  # two texts: the music (if any) stays with the coarse one
            mixing = {"fine_text": [f for f in fine for _ in range(num)], "gamma": gamma, "alternation_seed": seed}
        elif music_coarse:  # music coarse, text fine
            mixing = {"fine_text": text, "gamma": gamma, "alternation_seed": seed}
            text = None
            if music_expert:
                from mofusion.stages.checkpoint import load_music_expert

                try:
                    expert = load_music_expert(music_expert, module)
                except ConfigError as e:
                    raise MoFusionError(f"--music-expert {e}") from None
                warn_far_music(expert.encoders["music"], feats, music)
                mixing["coarse_expert"] = expert
        else:  # text coarse, music fine
            mixing = {"fine_music": cond_music, "gamma": gamma, "alternation_seed": seed}
            cond_music = None
        if fine_guidance is not None:
            mixing["fine_guidance"] = float(fine_guidance)
        if coarse_anchor:
            mixing["coarse_anchor"] = float(coarse_anchor)
    if contrasts:
        mixing = {"contrasts": [([c for c in contrasts for _ in range(num)], float(contrast), tuple(contrast_span))]}
    if window_seconds is None and music and gamma is None:  # dances: the validated window (tasks/long.py)
        from mofusion.tasks.long import DANCE_OVERLAP_S, DANCE_WINDOW_S

        window_seconds = DANCE_WINDOW_S
        overlap_seconds = DANCE_OVERLAP_S if overlap_seconds is None else overlap_seconds
    overlap_seconds = 1.0 if overlap_seconds is None else overlap_seconds
    if window_seconds:
        w, o = int(round(window_seconds * fps)), int(round(overlap_seconds * fps))
        if not 0 < o < w:
            raise MoFusionError(f"--window-seconds {window_seconds:g} and --overlap-seconds {overlap_seconds:g}: at "
                                f"{fps:g} fps the overlap must be at least a frame and shorter than the window")
        if frames > w:
            mixing = {"window": (w, o)}
            print(f"sampling: {frames} frames in {window_seconds:g} s windows overlapping by {overlap_seconds:g} s, "
                  "each in-painted from the last (--window-seconds 0: one window)")
    refine = choose = None
    keep = {}
    if music:
        from mofusion.formats.music import beat_times

        # the song's beats over the clip (librosa's, on the 30 fps analysis grid), kept with every clip for an
        # animator's beat markers, and what --beat-refine and --best-of aim at
        beats = beat_times(load_music_features(music, MusicFeatureOptions(fps=30.0), bpm=bpm), 30.0)
        beats = beats[beats <= (frames - 1) / fps + 1e-9]
        keep = {"music": str(music), "music_beats": beats}
        if beat_refine or best_of > 1:
            from mofusion.tasks.beats import BeatRefineConfig

            refine = (BeatRefineConfig(), beats) if beat_refine else None
            choose = (best_of, beats) if best_of > 1 else None
    t0 = time.perf_counter()
    paths = write_samples(module, out, len(names), frames, steps, seed=seed, progress=progress, text=text,
                          guidance=guidance, names=names, music=cond_music, refine=refine, best_of=choose,
                          keep=keep, **mixing)
    return paths, (time.perf_counter() - t0) / len(paths)


def warn_far_music(encoder, feats, path) -> dict[str, float]:
    """Warn (one line, naming the file) when a song's features (F, 35) lie further than
    :data:`~mofusion.nn.encoders.music.FAR_Z` standard deviations from the music the checkpoint's encoder
    was fitted on; returns those groups and their distances."""
    from mofusion.nn.encoders.music import FAR_Z

    far = {k: v for k, v in encoder.farthest(feats).items() if v > FAR_Z}
    if far:
        log.warning("%s: its %s lie up to %s standard deviations from the music this checkpoint was trained on; "
                    "dances to music that far outside it may jump about (a model trained on the built-in corpus "
                    "alone has seen no real music: train on real songs, e.g. data=aistpp, or at least on the "
                    "built-in band, experiment=pretrain_joint_frame_band)", path,
                    " and ".join(far), " and ".join(f"{v:.1f}" for v in far.values()))
    return far


def music_statistics_frames(dm) -> torch.Tensor:
    """The music feature frames (F, 35) of every corpus with music, for the music encoder's standardisation;
    a one-line error when music conditioning finds no music at all."""
    tables = [torch.from_numpy(np.asarray(c.music_features()[0])) for c in dm.corpora.values() if c.music is not None]
    tables = [t for t in tables if t.shape[0]]
    if not tables:
        raise ConfigError(f"music.enabled=true, but none of the sources {sorted(dm.corpora)} has music "
                          "(the built-in corpus's dance clips do, as does aistpp)")
    return torch.cat(tables)


def run_pretrain(cfg: ExperimentConfig) -> Path:
    if cfg.run.threads:
        torch.set_num_threads(int(cfg.run.threads))
    if cfg.music.enabled and not cfg.data.music_features:  # the music encoder reads the features
        cfg = replace(cfg, data=replace(cfg.data, music_features=True))

    with run_folder(cfg) as run_dir:
        if launch_rank() == 0:
            os.environ["MOFUSION_RUN_DIR"] = str(run_dir)  # for the child ranks Lightning's ddp launches
        return _pretrain(cfg, run_dir)


def _pretrain(cfg: ExperimentConfig, run_dir: Path) -> Path:
    L.seed_everything(cfg.run.seed, workers=True, verbose=False)
    dm = MotionDataModule(cfg.data)
    dm.open()
    total = cfg.optim.total_steps or cfg.trainer.max_steps
    if total <= 0:
        raise ConfigError("trainer.max_steps=-1 (a time budget) needs optim.total_steps for the LR anneal")
    module = PretrainModule(**module_config(cfg), data_meta=data_meta(dm), seed=cfg.run.seed,
                            total_steps=total, run_config=to_dict(cfg))
    module.set_normalizer(dm.normalizer)
    if "music" in module.encoders:
        module.encoders["music"].fit(music_statistics_frames(dm))
    if cfg.run.init_from:
        load_init(module, cfg.run.init_from, what="the pretraining model")
        module.parent = parent_of(cfg.run.init_from)
        # the hand-off keeps the checkpoint's normaliser: the data is normalised as the model was trained
        dm.load_state_dict({"normalizer": module.normalizer.state_dict()})
    trainer, history = build_trainer(cfg, run_dir)
    if trainer.is_global_zero:
        corpora = "\n  ".join(c.describe() for c in dm.corpora.values())
        print(f"run folder: {run_dir}\ndata:\n  {corpora}\nmodel: {cfg.preset}, "
              f"{module.denoiser.num_parameters() / 1e6:.2f}M parameters, D={module.meta['feature_dim']}")
    trainer.fit(module, datamodule=dm, ckpt_path=resume_path(cfg, run_dir))
    if trainer.is_global_zero:
        steps = cfg.run.sample_steps if cfg.run.sample_steps < module.schedule.T else None
        last = run_dir / "checkpoints" / "last.ckpt"
        if cfg.run.num_samples > 0 and last.exists():
            # from the saved checkpoint, as `mofusion sample` would: it is whole even after FSDP sharding
            saved = load_stage(last, expect="pretrain")
            paths = write_samples(saved, run_dir / "samples", cfg.run.num_samples, cfg.run.sample_frames, steps)
            print(f"samples: {len(paths)} BVH + npz in {run_dir / 'samples'} (from {last.name})")
            if cfg.run.render:
                render_samples(paths, run_dir / "samples" / "samples.gif", trainer.loggers)
        mark_finished(run_dir, int(trainer.global_step))
        ck = run_dir / "checkpoints"
        print(f"checkpoints: {ck} ({', '.join(sorted(p.name for p in ck.glob('*.ckpt')))})")
        if cfg.logger.csv:
            print(f"CSV log: {run_dir / 'csv' / 'metrics.csv'}")
        if cfg.logger.wandb:
            print(f"wandb (offline unless WANDB_MODE=online): {run_dir / 'wandb'}")
        if cfg.run.plot and history.train:
            print(f"loss plot: {run_dir / 'loss.png'}")
            first = np.mean([v for _, v in history.train[:20]])
            last = np.mean([v for _, v in history.train[-20:]])
            print(f"train loss: {first:.4f} (first 20 steps) -> {last:.4f} (last 20), x{last / first:.2f}")
    return run_dir


def run_adapter_warmup(cfg: ExperimentConfig) -> Path:
    """``mofusion adapt init_from=PRETRAIN_CKPT data=... data.skeleton=native adapter=skeleton``."""
    if not cfg.run.init_from:
        raise ConfigError("adapter warm-up starts from a pretraining checkpoint: pass init_from=PATH")
    read_checkpoint(cfg.run.init_from, expect="pretrain")  # the one-line error before any folder or data work
    with run_folder(cfg) as run_dir:
        return _adapter_warmup(cfg, run_dir)


def _adapter_warmup(cfg: ExperimentConfig, run_dir: Path) -> Path:
    L.seed_everything(cfg.run.seed, workers=True, verbose=False)
    dm = MotionDataModule(cfg.data)
    dm.open()
    src = load_stage(cfg.run.init_from, expect="pretrain")
    hp = src.hparams
    module = AdapterWarmupModule(backbone={k: hp[k] for k in ("model", "diffusion", "optim", "data_meta")},
                                 adapter=asdict(cfg.adapter), native_meta=data_meta(dm), optim=asdict(cfg.optim),
                                 seed=cfg.run.seed, total_steps=cfg.optim.total_steps or cfg.trainer.max_steps,
                                 run_config=to_dict(cfg), text=hp.get("text"),
                                 text_encoder=read_checkpoint(cfg.run.init_from).meta.get("text_encoder"))
    load_weights(module.backbone, src.backbone.state_dict(), cfg.run.init_from, "the backbone")
    module.parent = parent_of(cfg.run.init_from)
    module.set_normalizers(dm.normalizer, canonical_frames(dm, cfg.adapter))
    trainer, _ = build_trainer(cfg, run_dir)
    trainer.fit(module, datamodule=dm, ckpt_path=resume_path(cfg, run_dir))
    if trainer.is_global_zero:
        mark_finished(run_dir, int(trainer.global_step))
        print(f"checkpoints: {run_dir / 'checkpoints'}")
    return run_dir
