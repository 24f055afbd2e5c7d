"""The ``mofusion`` command line.

``mofusion bvh info FILE``, ``mofusion bvh positions FILE --out F.npy`` and
``mofusion bvh retarget FILE --out OUT.bvh``. Every failure prints one line
``mofusion: error: ...`` and exits with status 2 (1 for unexpected errors); a ``--check`` that
fails exits with 3.
"""

from __future__ import annotations

import argparse
import os
import sys

from mofusion.errors import MoFusionError

#: exit statuses: 0 success, 1 an unexpected error (a bug: please report it), 2 bad input (a file,
#: option or config; the message names it), 3 a ``--check`` that the output failed
EXIT_BAD_INPUT = 2
EXIT_CHECK_FAILED = 3


def _cmd_bvh_info(args) -> int:
    import numpy as np

    from mofusion.formats.bvh import read_bvh
    from mofusion.skeleton.motion import guess_unit
    from mofusion.formats.bvh_motion import motion_from_bvh

    bvh = read_bvh(args.file)
    motion = motion_from_bvh(bvh)
    skel = motion.skeleton
    unit_name, unit = guess_unit(skel.height())
    print(f"file:      {args.file}")
    print(f"frames:    {bvh.num_frames} at {bvh.fps:.3f} fps ({bvh.num_frames / bvh.fps:.2f} s)")
    print(f"joints:    {bvh.num_joints} in the file, {sum(len(c) for c in bvh.channels)} channels")
    if skel.collapsed_root is not None:
        print(f"root:      redundant root {skel.collapsed_root.name!r} collapsed into {skel.joint_names[0]!r}")
    print(f"height:    {skel.height():.3f} file units (foot-to-head bone lengths); unit guess: {unit_name} "
          f"({unit:g} m/unit) -> {skel.height() * unit:.2f} m")
    for j, name in enumerate(bvh.names):
        depth = 0
        p = bvh.parents[j]
        while p >= 0:
            depth += 1
            p = bvh.parents[p]
        off = np.array2string(bvh.offsets[j], precision=3, suppress_small=True)
        print(f"  {'  ' * depth}{name:<20s} offset {off:<28s} {' '.join(bvh.channels[j])}")
    print("topology groups:")
    for g, idx in skel.groups.items():
        print(f"  {g:<10s} {', '.join(skel.joint_names[i] for i in idx) or '-'}")
    return 0


def _cmd_bvh_positions(args) -> int:
    import numpy as np

    from mofusion.formats.bvh import read_bvh
    from mofusion.formats.bvh_motion import motion_from_bvh
    from mofusion.utils.io import atomic_np_save

    bvh = read_bvh(args.file)
    motion = motion_from_bvh(bvh, collapse_root=False)
    pos = motion.positions().numpy().astype(np.float64)
    atomic_np_save(args.out, pos)
    print(f"wrote {args.out}: positions {pos.shape} (frames, joints, xyz) in file units")
    return 0


def _cmd_bvh_retarget(args) -> int:
    import math

    from mofusion.motion.features import MAX_FPS
    from mofusion.run.retarget import retarget_file

    if args.fps is not None and not (math.isfinite(args.fps) and 0 < args.fps <= MAX_FPS):
        raise MoFusionError(f"--fps {args.fps:g}: give a frame rate above 0 and at most {MAX_FPS:g}")

    res = retarget_file(args.file, args.out, unit=args.unit, fps=args.fps)
    rep, out = res.report, res.written
    print(res.plan.summary())
    print(f"wrote {args.out}: {out.num_frames} frames at {out.fps:g} fps on the canonical skeleton (metres)")
    worst = rep.per_bone_angle.get(rep.worst_bone, 0.0)
    print(f"bone directions of {args.out} (read back) against {args.file}: mean {rep.mean_angle:.2f} deg over "
          f"{len(rep.bones)} bones, worst {rep.worst_bone} {worst:.2f} deg; floor error {rep.floor_error * 100:.2f} cm")
    if args.check is not None and rep.mean_angle > args.check:
        print(f"mofusion: check failed: mean bone-direction error {rep.mean_angle:.2f} deg > --check "
              f"{args.check:g} deg", file=sys.stderr)
        return EXIT_CHECK_FAILED
    return 0


def _data_overrides(args) -> tuple[list[str], list[str]]:
    """Split ``prepare`` arguments: ``key=value`` overrides of the source (or ``data.<key>``)."""
    bad = [a for a in args.overrides if "=" not in a]
    if bad:
        raise MoFusionError(f"expected key=value overrides, got {bad}")
    return args.overrides


def _cmd_data_prepare(args) -> int:
    import logging

    from mofusion.data.cache import PrepareOptions, format_summary, prepare
    from mofusion.data.config import compose_data

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    cfg = compose_data(args.name, _data_overrides(args))
    opts = PrepareOptions(fps=cfg.fps, skeleton=cfg.skeleton, min_frames=cfg.min_frames, music_sr=cfg.music_sr,
                          strict=cfg.strict, workers=cfg.prepare_workers, cache_dir=cfg.cache_dir)
    for name, scfg in cfg.sources.items():
        corpus = prepare(name, scfg, opts, force=args.force)
        print(format_summary(corpus.summary))
        print(corpus.describe())
        print(f"cache: {corpus.path}")
    return 0


def _cmd_data_list(args) -> int:
    from mofusion.data.config import conf_dir
    from mofusion.data.source import source_class, source_names

    for n in source_names():
        cls = source_class(n)
        doc = (cls.__module__ and __import__(cls.__module__, fromlist=["_"]).__doc__ or "").strip().splitlines()
        print(f"{n:12s} {doc[0] if doc else ''}  [{conf_dir() / 'data' / (n + '.yaml')}]")
    return 0


def _mib(n: int) -> str:
    return f"{n / 2**20:.1f} MiB"


def _cmd_cache_list(args) -> int:
    from mofusion.data.cache import cache_entries, default_cache_dir

    root = args.cache_dir or default_cache_dir()
    entries = cache_entries(root)
    print(f"cache folder: {root}")
    for e in entries:
        print(f"  {e.kind:7s} {_mib(e.size):>11s} {e.age_days:7.1f} days  {e.path.name}  ({e.detail})")
    print(f"{len(entries)} entries, {_mib(sum(e.size for e in entries))}")
    return 0


def _cmd_cache_clean(args) -> int:
    from mofusion.data.cache import clean_cache, default_cache_dir

    if args.older_than is not None and not args.older_than >= 0:
        raise MoFusionError(f"--older-than {args.older_than:g}: give a number of days, 0 or more")
    root = args.cache_dir or default_cache_dir()
    done = clean_cache(root, everything=args.all, older_than=args.older_than, dry_run=args.dry_run)
    verb = "would remove" if args.dry_run else "removed"
    for e, why in done:
        print(f"{verb} {e.path.name} ({_mib(e.size)}): {why}")
    print(f"{verb} {len(done)} entries, {_mib(sum(e.size for e, _ in done))}, in {root}")
    return 0


def _cmd_bvh_validate(args) -> int:
    from pathlib import Path

    from mofusion.errors import MoFusionError as Bad
    from mofusion.formats.bvh import read_bvh
    from mofusion.formats.bvh_motion import motion_from_bvh

    root = Path(args.dir)
    if root.is_file():
        files = [root]
    elif root.is_dir():
        files = sorted(p for p in root.rglob("*") if p.is_file() and p.name.lower().endswith((".bvh", ".bvh.gz")))
    else:
        raise MoFusionError(f"{root}: no such file or folder")
    bad = 0
    for f in files:
        try:
            motion_from_bvh(read_bvh(f))
        except Bad as e:
            bad += 1
            print(f"bad: {e}")
    print(f"{len(files)} BVH files under {root}: {len(files) - bad} good, {bad} bad")
    return EXIT_BAD_INPUT if bad else 0


def _run_stage(args, stage: str, run) -> int:
    """Compose the config of ``stage`` from the arguments, print it (``--print-config``) or run it."""
    import logging

    from mofusion.run.config import compose, to_yaml

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    cfg = compose(args.overrides, stage=stage)
    if getattr(args, "print_config", False):
        print(to_yaml(cfg))
        return 0
    run(cfg)
    return 0


def _cmd_pretrain(args) -> int:
    from mofusion.run.pretrain import run_pretrain

    return _run_stage(args, "pretrain", run_pretrain)


def _cmd_adapt(args) -> int:
    from mofusion.run.pretrain import run_adapter_warmup

    return _run_stage(args, "adapter_warmup", run_adapter_warmup)


def _cmd_finetune(args) -> int:
    from mofusion.run.inbetween import run_finetune_inbetween
    from mofusion.run.text2motion import run_finetune_music2dance, run_finetune_text2motion

    runners = {"finetune_inbetween": run_finetune_inbetween, "finetune_text2motion": run_finetune_text2motion,
               "finetune_music2dance": run_finetune_music2dance}

    def run(cfg):
        if cfg.stage not in runners:
            raise MoFusionError(f"mofusion finetune runs the stages {sorted(runners)}; experiment has stage {cfg.stage!r}")
        return runners[cfg.stage](cfg)

    return _run_stage(args, "finetune_inbetween", run)


def _cmd_row(args) -> int:
    from mofusion.run.inbetween import run_row
    from mofusion.run.text2motion import run_condition_row

    return _run_stage(args, "finetune_inbetween",
                      lambda cfg: run_row(cfg) if cfg.stage == "finetune_inbetween" else run_condition_row(cfg))


def _cmd_sweep(args) -> int:
    from mofusion.run.sweep import dry_run, run_sweep

    def run(cfg):
        if args.dry_run:
            print(dry_run(args.overrides, cfg))
            return None
        return run_sweep(args.overrides, cfg)

    return _run_stage(args, "finetune_inbetween", run)


def _cmd_report(args) -> int:
    from mofusion.run.sweep import report

    metrics = args.metrics.split(",") if args.metrics else None
    path = report(args.runs, args.out, metrics, args.loggers)
    print(path.read_text())
    print(f"summary: {path.parent} (summary.md, summary.csv, metrics_vs_parameters.png, losses.png)")
    return 0


def _cmd_inbetween(args) -> int:
    from pathlib import Path

    from mofusion.run.inbetween import fill_bvh

    if not Path(args.ckpt).exists():
        raise MoFusionError(f"--ckpt {args.ckpt}: no such checkpoint")
    info = fill_bvh(args.ckpt, args.bvh, args.keep, args.out, postprocessor=args.post, steps=args.steps, seed=args.seed,
                    progress=not args.no_progress, strength=args.strength, samples=args.samples,
                    blend_s=args.blend_s)
    print(info)
    _render_next_to(args, [Path(args.out)], together=[args.bvh, args.out])  # input and result side by side
    return 0


def _cmd_sample(args) -> int:
    from pathlib import Path

    from mofusion.run.pretrain import write_samples
    from mofusion.stages.checkpoint import load_stage

    for flag, v in (("--num", args.num), ("--frames", args.frames), ("--steps", args.steps)):
        if v < 1:
            raise MoFusionError(f"{flag} {v}: must be at least 1")
    if not Path(args.ckpt).exists():
        raise MoFusionError(f"--ckpt {args.ckpt}: no such checkpoint")
    module = load_stage(args.ckpt, expect="pretrain", hint="mofusion sample needs a pretraining checkpoint")
    steps = args.steps if args.steps < module.schedule.T else None
    paths = write_samples(module, Path(args.out), args.num, args.frames, steps, seed=args.seed,
                          progress=not args.no_progress)
    print(f"wrote {len(paths)} samples ({args.frames} frames at {module.meta['fps']:g} fps, "
          f"{args.steps} steps) to {args.out}: " + ", ".join(p.name for p in paths))
    _render_next_to(args, paths)
    return 0


def _cmd_generate(args) -> int:
    import math
    from pathlib import Path

    from mofusion.run.pretrain import default_guidance, default_steps, generate

    prompts = list(args.text or [])
    if args.text_file:
        f = Path(args.text_file)
        if not f.is_file():
            raise MoFusionError(f"--text-file {f}: no such file")
        prompts += [line.strip() for line in f.read_text(encoding="utf-8").splitlines() if line.strip()]
    for flag, v in (("--num", args.num), ("--steps", args.steps)):
        if v is not None and v < 1:
            raise MoFusionError(f"{flag} {v}: must be at least 1")
    if args.seconds is not None and not (math.isfinite(args.seconds) and 0 < args.seconds <= 600):
        raise MoFusionError(f"--seconds {args.seconds:g}: give a duration above 0 and at most 600")
    if args.music and not Path(args.music).is_file():
        raise MoFusionError(f"--music {args.music}: no such audio file")
    if args.bpm is not None:
        if not args.music:
            raise MoFusionError("--bpm is the tempo of --music: give --music too")
        if not (math.isfinite(args.bpm) and 0 < args.bpm <= 400):
            raise MoFusionError(f"--bpm {args.bpm:g}: give the song's tempo, above 0 and at most 400")
    if args.guidance is not None and not math.isfinite(args.guidance):
        raise MoFusionError(f"--guidance {args.guidance}: must be a finite number")
    if not math.isfinite(args.contrast):
        raise MoFusionError(f"--contrast {args.contrast}: must be a finite number")
    from mofusion.stages.common import FULL_SPAN, parse_spans

    try:
        (span,) = parse_spans(args.contrast_span, "--contrast-span")
    except ValueError as e:
        raise MoFusionError(str(e) if "," not in args.contrast_span else
                            f"--contrast-span {args.contrast_span!r}: one span, LO-HI") from None
    if span != FULL_SPAN and not args.text_contrast:
        raise MoFusionError("--contrast-span limits --text-contrast to some steps: give --text-contrast too")
    if not Path(args.ckpt).exists():
        raise MoFusionError(f"--ckpt {args.ckpt}: no such checkpoint")
    if args.music_expert and not Path(args.music_expert).exists():
        raise MoFusionError(f"--music-expert {args.music_expert}: no such checkpoint")
    if args.gamma is not None and not (args.gamma >= 0):
        raise MoFusionError(f"--gamma {args.gamma}: give a number >= 0 (inf: the fine signal alone)")
    if args.fine_guidance is not None and not math.isfinite(args.fine_guidance):
        raise MoFusionError(f"--fine-guidance {args.fine_guidance}: must be a finite number")
    if not math.isfinite(args.coarse_anchor):
        raise MoFusionError(f"--coarse-anchor {args.coarse_anchor}: must be a finite number")
    guidance = args.guidance if args.guidance is not None else default_guidance(prompts, args.music)
    steps = args.steps if args.steps is not None else default_steps(prompts, args.music)
    paths, per_clip = generate(args.ckpt, prompts, args.seconds, args.num, guidance, steps,
                               Path(args.out), seed=args.seed, progress=not args.no_progress, music=args.music,
                               fine_prompts=list(args.text_fine or []), gamma=args.gamma,
                               window_seconds=args.window_seconds, overlap_seconds=args.overlap_seconds,
                               contrast_prompts=list(args.text_contrast or []), contrast=args.contrast,
                               music_coarse=args.music_coarse, music_expert=args.music_expert,
                               contrast_span=span, beat_refine=args.beat_refine, bpm=args.bpm,
                               best_of=args.best_of, fine_guidance=args.fine_guidance,
                               coarse_anchor=args.coarse_anchor)
    length = "the whole song" if args.seconds is None and args.music else f"{args.seconds or 4.0:g} s"
    what = f"{len(prompts)} prompts x {args.num}" if prompts else f"{args.num} clips"
    music = f", music {args.music}" if args.music else ""
    scale = f"guidance {guidance:g}"
    if args.fine_guidance is not None:
        scale += f" ({args.fine_guidance:g} at the fine steps)"
    if args.coarse_anchor:
        scale += f", the coarse direction at the fine steps x{args.coarse_anchor:g}"
    print(f"wrote {len(paths)} clips ({what}, {length}{music}, {scale}, {steps} steps) to "
          f"{args.out}: BVH on the checkpoint's skeleton and .npz (features, positions, the prompt, guidance, seed"
          f"{', the song and its beats' if args.music else ''}); {per_clip:.2f} s per clip")
    for p in paths:
        print(f"  {p}")
    _render_next_to(args, paths)
    return 0


def _cmd_merge(args) -> int:
    from mofusion.stages.merge import merge_checkpoints

    weights = None
    if args.weights:
        try:
            weights = [float(x) for x in args.weights.split(",")]
        except ValueError:
            raise MoFusionError(f"--weights {args.weights}: comma-separated numbers, one per checkpoint") from None
    print(merge_checkpoints(args.ckpts, args.out, weights).summary())
    return 0


def _render_next_to(args, paths, together: list | None = None) -> None:
    """``--render``: an MP4 next to each written BVH (``together``: one video of these side by side)."""
    if not getattr(args, "render", False):
        return
    from mofusion.viz.render import render_bvh

    jobs = [(together, paths[0].with_suffix(".mp4"))] if together else [([p], p.with_suffix(".mp4")) for p in paths]
    song = getattr(args, "music", None)  # a dance's video plays its song (the clip starts with the song)
    for srcs, out in jobs:
        try:
            render_bvh(srcs, out, progress=not getattr(args, "no_progress", False), audio=song)
        except ValueError as e:
            raise MoFusionError(str(e)) from None
        print(f"  render: {out}" + (f" (with {song})" if song else ""))


def _cmd_edit(args) -> int:
    from pathlib import Path

    from mofusion.run.edit import edit_bvh

    for flag, f in (("--ckpt", args.ckpt), ("--bvh", args.bvh)):
        if not Path(f).is_file():
            raise MoFusionError(f"{flag} {f}: no such file")
    if args.text is not None and not args.text.strip():
        raise MoFusionError("--text is empty")
    joints = [j.strip() for j in args.joints.split(",") if j.strip()]
    given = {k: v for k, v in (("guidance", args.guidance), ("blend_s", args.blend_s)) if v is not None}
    print(edit_bvh(args.ckpt, args.bvh, joints, args.frames, args.out, text=args.text, steps=args.steps,
                   postprocessor=args.post, seed=args.seed, **given))
    _render_next_to(args, [Path(args.out)], together=[args.bvh, args.out])
    return 0


def _cmd_ik(args) -> int:
    from pathlib import Path

    from mofusion.run.ik import ik_command

    if not Path(args.skeleton).is_file():
        raise MoFusionError(f"--skeleton {args.skeleton}: no such BVH file")
    if args.ckpt and not Path(args.ckpt).is_file():
        raise MoFusionError(f"--ckpt {args.ckpt}: no such checkpoint")
    print(ik_command(args.ckpt, args.targets, args.skeleton, args.out, method=args.method, steps=args.steps,
                     iters=args.iters, fps=args.fps, seed=args.seed))
    _render_next_to(args, [Path(args.out)])
    return 0


def _cmd_render(args) -> int:
    from pathlib import Path

    from mofusion.viz.render import render_bvh

    for f in args.files:
        if not Path(f).is_file():
            raise MoFusionError(f"{f}: no such BVH file")
    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise MoFusionError(f"--size {args.size}: give WIDTHxHEIGHT in pixels, e.g. 480x360") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096) or not 0 < args.max_fps <= 120:
        raise MoFusionError(f"--size {args.size} / --max-fps {args.max_fps:g}: 16-4096 pixels a side, 0-120 fps")
    if args.audio_start and not args.audio:
        raise MoFusionError("--audio-start is where --audio's song starts: give --audio too")
    try:
        out = render_bvh(args.files, args.out, frame_counter=not args.no_frame_counter, progress=not args.no_progress,
                         size=(w, h), max_fps=args.max_fps, audio=args.audio, audio_start=args.audio_start)
    except ValueError as e:
        raise MoFusionError(str(e)) from None
    said = f", with {args.audio} from {args.audio_start:g} s" if args.audio else ""
    print(f"wrote {out} ({len(args.files)} clip{'s' if len(args.files) > 1 else ''} side by side{said})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mofusion", description="MoFusion: unified motion synthesis with diffusion.")
    sub = p.add_subparsers(dest="command", required=True)
    bvh = sub.add_parser("bvh", help="inspect, measure and retarget BVH files")
    bsub = bvh.add_subparsers(dest="bvh_command", required=True)
    info = bsub.add_parser("info", help="joints, channels, frames, fps, unit guess, topology groups")
    info.add_argument("file")
    info.set_defaults(func=_cmd_bvh_info)
    pos = bsub.add_parser("positions", help="world joint positions (N, J, 3) in file units, every joint")
    pos.add_argument("file")
    pos.add_argument("--out", required=True)
    pos.set_defaults(func=_cmd_bvh_positions)
    va = bsub.add_parser("validate", help="read every .bvh / .bvh.gz under a folder; report each bad file by line")
    va.add_argument("dir")
    va.set_defaults(func=_cmd_bvh_validate)
    rt = bsub.add_parser("retarget", help="the clip on the canonical skeleton, as BVH in metres")
    rt.add_argument("file")
    rt.add_argument("--out", required=True)
    rt.add_argument("--unit", default=None, help="source unit: m, cm, mm, inch, cmu (default: guessed)")
    rt.add_argument("--fps", type=float, default=None, help="resample to this frame rate (0 < F <= 1000)")
    rt.add_argument("--check", type=float, default=None, metavar="DEG",
                    help=f"exit with status {EXIT_CHECK_FAILED} when the written file's mean bone-direction error exceeds DEG degrees")
    rt.set_defaults(func=_cmd_bvh_retarget)
    data = sub.add_parser("data", help="list motion sources and prepare their caches")
    dsub = data.add_subparsers(dest="data_command", required=True)
    prep = dsub.add_parser("prepare", help="read, retarget, resample and encode a source into the cache",
                           description="e.g. mofusion data prepare bvh_folder root=/path/to/clips; "
                           "data-module keys (fps=30 skeleton=native strict=true cache_dir=...) work too")
    prep.add_argument("name", help="a source (conf/data/<name>.yaml), or several joined by commas")
    prep.add_argument("overrides", nargs="*", help="key=value options")
    prep.add_argument("--force", action="store_true", help="rebuild even when the cache is current")
    prep.set_defaults(func=_cmd_data_prepare)
    ls = dsub.add_parser("list", help="the registered sources")
    ls.set_defaults(func=_cmd_data_list)
    cache = dsub.add_parser("cache", help="list or clean the prepared-corpus cache folder")
    csub = cache.add_subparsers(dest="cache_command", required=True)
    cl = csub.add_parser("list", help="prepared corpora, unfinished builds and lock files, with sizes and ages")
    cl.add_argument("--cache-dir", default=None, help="default: $MOFUSION_CACHE or ~/.cache/mofusion/prepared")
    cl.set_defaults(func=_cmd_cache_list)
    cc = csub.add_parser("clean", help="remove unfinished builds of dead prepares, orphan folders and free lock files "
                         "(and corpora with --all or --older-than); live locks are respected")
    cc.add_argument("--cache-dir", default=None)
    cc.add_argument("--dry-run", action="store_true", help="say what would be removed, remove nothing")
    cc.add_argument("--all", action="store_true", help="also every prepared corpus no live prepare holds")
    cc.add_argument("--older-than", type=float, default=None, metavar="DAYS", help="also corpora built before DAYS days")
    cc.set_defaults(func=_cmd_cache_clean)
    pre = sub.add_parser("pretrain", help="pretrain the diffusion model (default: tiny preset, built-in corpus)",
                         description="groups: experiment= data= model= trainer= logger=; overrides: a.b=c, e.g. "
                         "mofusion pretrain data=bandai model=small trainer.max_steps=20000 trainer.devices=8")
    pre.add_argument("overrides", nargs="*", help="group=name or key=value")
    pre.add_argument("--print-config", action="store_true", help="print the composed config and exit")
    pre.set_defaults(func=_cmd_pretrain)
    ad = sub.add_parser("adapt", help="adapter warm-up: the pretrained backbone frozen, the skeleton adapter trained",
                        description="e.g. mofusion adapt init_from=PRETRAIN_CKPT data=bandai data.skeleton=native "
                        "adapter=skeleton")
    ad.add_argument("overrides", nargs="*", help="group=name or key=value")
    ad.set_defaults(func=_cmd_adapt)
    ft = sub.add_parser("finetune", help="fine-tuning: in-betweening (default), experiment=finetune_text2motion or experiment=finetune_music2dance",
                        description="e.g. mofusion finetune experiment=finetune_inbetween init_from=WARMUP_CKPT")
    ft.add_argument("overrides", nargs="*", help="group=name or key=value")
    ft.add_argument("--print-config", action="store_true", help="print the composed config and exit")
    ft.set_defaults(func=_cmd_finetune)
    rw = sub.add_parser("row", help="one ablation row end to end: warm-up, fine-tune, benchmark (in-betweening, "
                        "text-to-motion or music-to-dance)",
                        description="e.g. mofusion row experiment=row_adapter_skeleton init_from=PRETRAIN_CKPT")
    rw.add_argument("overrides", nargs="*", help="group=name or key=value")
    rw.add_argument("--print-config", action="store_true", help="print the composed config and exit")
    rw.set_defaults(func=_cmd_row)
    sw = sub.add_parser("sweep", help="a grid of rows (model presets x pretrained/scratch) run one after another, "
                        "skipping finished rows and resuming interrupted ones, with a summary table and plots",
                        description="e.g. mofusion sweep experiment=ablation_size_pretrain [--dry-run]")
    sw.add_argument("overrides", nargs="*", help="group=name or key=value (sweep.presets=[nano,tiny], ...)")
    sw.add_argument("--dry-run", action="store_true", help="print the rows, their steps and disk, and exit")
    sw.add_argument("--print-config", action="store_true", help="print the composed config and exit")
    sw.set_defaults(func=_cmd_sweep)
    rp = sub.add_parser("report", help="regenerate a sweep's summary (tables, plots, logger entries) from "
                        "finished rows, without training", description="e.g. mofusion report runs/ablation_size_pretrain")
    rp.add_argument("runs", nargs="+", help="sweep folders or row benchmark folders (holding row.json)")
    rp.add_argument("--out", default=None, help="where the summary goes (default: the first folder)")
    rp.add_argument("--metrics", default=None, help="comma list as L2Q@30 (default: sweep.metrics' default)")
    rp.add_argument("--loggers", default="csv", help="comma list of csv, tensorboard, wandb (offline), none")
    rp.set_defaults(func=_cmd_report)
    ib = sub.add_parser("inbetween", help="fill the frames of a BVH that are not kept, with an in-betweening "
                        "fine-tuning or zero-shot with a pretraining")
    ib.add_argument("--ckpt", required=True, help="an in-betweening fine-tuning (mofusion finetune or row), or a "
                    "pretraining checkpoint for zero-shot in-filling")
    ib.add_argument("--bvh", required=True, help="input clip on the model's skeleton, at the model's fps")
    ib.add_argument("--keep", required=True, help="kept frames, 0-based, e.g. 0-9,40")
    ib.add_argument("--out", required=True, help="output BVH (the input's skeleton; kept frames unchanged)")
    ib.add_argument("--post", default=None, help="vanilla, repaint or delta (default: the checkpoint's)")
    ib.add_argument("--steps", type=int, default=None, help="respaced sampling steps (default: the checkpoint's)")
    ib.add_argument("--seed", type=int, default=0)
    ib.add_argument("--strength", type=float, default=None,
                    help="zero-shot (a pretraining checkpoint) only: start the chain at this fraction of T from the "
                    "kept frames' interpolation (SDEdit); 1 starts from noise (default: the zero-shot default)")
    ib.add_argument("--samples", type=int, default=None,
                    help="zero-shot only: average this many fills (the posterior mean: lower L2 error, less detail)")
    ib.add_argument("--blend-s", type=float, default=None,
                    help="zero-shot only: seconds over which each gap meets the kept motion continued at its own "
                    "velocity (0: off; default mofusion.tasks.inbetween.ZeroShotTask.blend_s, 0.25)")
    ib.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    ib.add_argument("--render", action="store_true", help="also write OUT.mp4: the input and the result side by side")
    ib.set_defaults(func=_cmd_inbetween)
    ed = sub.add_parser("edit", help="re-synthesise body parts over some frames of a BVH (zero-shot, any skeleton)",
                        description="e.g. mofusion edit --ckpt PRETRAIN.ckpt --bvh IN.bvh --joints left_arm "
                        "--frames 30-90 --text 'a person waves the left hand' --out OUT.bvh")
    ed.add_argument("--ckpt", required=True,
                    help="a pretraining or text-to-motion checkpoint (one trained with text for --text)")
    ed.add_argument("--bvh", required=True, help="the clip, on its own skeleton")
    ed.add_argument("--joints", required=True,
                    help="comma list of parts (left_arm, right_arm, left_leg, right_leg, spine, head, root, upper_body, "
                    "lower_body, trajectory) or joint names")
    ed.add_argument("--frames", required=True, help="A-B, 0-based and inclusive, in the clip's frames")
    ed.add_argument("--text", default=None, help="guide the edited part with a prompt")
    ed.add_argument("--guidance", type=float, default=None,
                    help="text guidance scale (default mofusion.run.edit.EDIT_GUIDANCE, 8: chosen on the validation take)")
    ed.add_argument("--steps", type=int, default=50, help="respaced sampling steps")
    ed.add_argument("--post", default="delta", choices=["vanilla", "repaint", "delta"])
    ed.add_argument("--blend-s", type=float, default=None,
                    help="seconds over which the edit meets the kept frames' velocity at each border (0: position "
                         "only; default mofusion.tasks.edit.BLEND_S, 0.25)")
    ed.add_argument("--seed", type=int, default=0)
    ed.add_argument("--out", required=True)
    ed.add_argument("--render", action="store_true", help="also write OUT.mp4: the input and the edit side by side")
    ed.set_defaults(func=_cmd_edit)
    ik = sub.add_parser("ik", help="joint positions (all or sparse) -> a clip on a skeleton, with the diffusion prior",
                        description="e.g. mofusion ik --ckpt PRETRAIN.ckpt --targets T.json --skeleton REF.bvh --out OUT.bvh")
    ik.add_argument("--ckpt", default=None, help="a pretraining checkpoint (the prior; not needed for rest/random)")
    ik.add_argument("--targets", required=True, help=".json {fps, unit, joints: {name: [[x,y,z],...]}} or .npy (N,J,3) m")
    ik.add_argument("--skeleton", required=True, help="a BVH whose skeleton the clip is solved on")
    ik.add_argument("--out", required=True)
    ik.add_argument("--method", default="prior", choices=["prior", "rest", "random"],
                    help="prior: in-paint, then refine; rest / random: refinement alone from that start")
    ik.add_argument("--steps", type=int, default=50, help="in-painting steps")
    ik.add_argument("--iters", type=int, default=300, help="FK-L1 refinement iterations")
    ik.add_argument("--fps", type=float, default=None, help="the targets' frame rate (.npy, or JSON without fps)")
    ik.add_argument("--seed", type=int, default=0)
    ik.add_argument("--render", action="store_true", help="also write OUT.mp4")
    ik.set_defaults(func=_cmd_ik)
    rd = sub.add_parser("render", help="a stick-figure video (MP4 or GIF) of BVH clips side by side",
                        description="e.g. mofusion render input.bvh edited.bvh --out clip.mp4")
    rd.add_argument("files", nargs="+", help="BVH files (each on its own skeleton and units)")
    rd.add_argument("--out", required=True, help="clip.mp4 (imageio-ffmpeg) or clip.gif (Pillow)")
    rd.add_argument("--no-frame-counter", action="store_true", help="no frame number in the corner")
    rd.add_argument("--size", default="480x360", help="WIDTHxHEIGHT in pixels")
    rd.add_argument("--max-fps", type=float, default=30.0, help="faster clips show every k-th frame (real time kept)")
    rd.add_argument("--audio", default=None, help="a song for the MP4's sound track (any format ffmpeg reads)")
    rd.add_argument("--audio-start", type=float, default=0.0, help="where in --audio the first frame plays (s)")
    rd.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    rd.set_defaults(func=_cmd_render)
    gen = sub.add_parser("generate", help="text (and / or music) to motion from a text- or music-trained checkpoint, as BVH and .npz",
                         description='e.g. mofusion generate --ckpt C --text "a person walks in a happy way" '
                         "--seconds 4 --num 3 --guidance 2.5 --out DIR")
    gen.add_argument("--ckpt", required=True,
                     help="a text- and / or music-trained checkpoint: a pretraining (text.enabled / music.enabled), "
                          "or a text-to-motion or music-to-dance fine-tuning")
    gen.add_argument("--text", action="append", help="a prompt (repeatable); \"A | B\" encodes the phrases A and B one by one, as a model fine-tuned with phrased sentences was trained")
    gen.add_argument("--text-file", default=None, help="one prompt per line; all prompts go in one batch")
    gen.add_argument("--text-fine", action="append", default=None,
                     help="alternating control's fine signal (with --gamma): one prompt, or one per --text")
    gen.add_argument("--gamma", type=float, default=None,
                     help="alternating control: the coarse signal (--text) with probability (t/T)^gamma at step t, "
                     "else the fine one (--text-fine or --music); 0: coarse only, inf: fine only")
    gen.add_argument("--fine-guidance", type=float, default=None,
                     help="with --gamma: the guidance scale at the fine signal's steps (default: --guidance, which "
                          "then scales the coarse steps only)")
    gen.add_argument("--coarse-anchor", type=float, default=0.0,
                     help="with --gamma: at the fine signal's steps, also guide towards the coarse signal with this "
                          "weight L, x0_u + w_f (x0_f - x0_u) + L (x0_c - x0_u) (0: plain alternating control)")
    gen.add_argument("--music-coarse", action="store_true",
                     help="with --text, --music and --gamma: the music is the coarse signal and the prompt the fine one")
    gen.add_argument("--music-expert", default=None,
                     help="with --music-coarse: a music-to-dance checkpoint fine-tuned from --ckpt reads the music "
                     "while --ckpt reads the prompt")
    gen.add_argument("--text-contrast", action="append", default=None,
                     help="contrast guidance: also guide away from this prompt (one, or one per --text), e.g. the "
                     "prompt's style alone to stress its action: x0_u + w (x0_c - x0_u) + lambda (x0_c - x0_n)")
    gen.add_argument("--contrast", type=float, default=1.0, help="lambda of --text-contrast")
    gen.add_argument("--contrast-span", default="0-1",
                     help="the steps --text-contrast applies at, LO-HI fractions of T (LO T < t <= HI T): 0.5-1 the "
                     "noisier half of the chain, where the action is set (benchmarks/README.md, stop 33)")
    gen.add_argument("--window-seconds", type=float, default=None,
                     help="longer clips go in overlapping windows of this length, each in-painted from the last "
                          "(default: with --music and no --gamma, 5 s windows overlapping by 2 s, chosen on validation "
                          "songs; otherwise one window; 0: one window)")
    gen.add_argument("--overlap-seconds", type=float, default=None,
                     help="the in-painted overlap of --window-seconds (default 1 s; 2 s for the dance window)")
    gen.add_argument("--music", default=None, help="a song (any format libsndfile reads): dance to it (music.enabled)")
    gen.add_argument("--bpm", type=float, default=None,
                     help="with --music: the song's known tempo, where its beat tracker starts (as AIST++'s features "
                          "start it at each AIST++ song's; default: librosa's estimate)")
    gen.add_argument("--seconds", type=float, default=None, help="default 4; with --music the whole song")
    gen.add_argument("--beat-refine", action="store_true",
                     help="with --music: retime each dance so its pauses fall on the song's beats (a time warp of the "
                          "sample, mofusion.tasks.beats); the warp is saved in the .npz as beat_time")
    gen.add_argument("--best-of", type=int, default=1,
                     help="with --music: sample this many candidates a clip and keep the one whose pauses lie best on "
                          "the song's beats (mofusion.tasks.beats.select_on_beats; nothing is moved, before "
                          "--beat-refine); the candidates' scores are saved in the .npz as beat_choice")
    gen.add_argument("--num", type=int, default=1, help="clips per prompt (with --music alone: clips of the song)")
    gen.add_argument("--guidance", type=float, default=None,
                     help="classifier-free guidance scale (1: none, 0: unconditioned); default 2.5 with a prompt, "
                          "1 for a dance to --music alone (chosen on validation songs, benchmarks/dance_guidance.py)")
    gen.add_argument("--steps", type=int, default=None,
                     help="respaced sampling steps (T or more: the full chain); default 50 with a prompt, 20 for a "
                          "dance to --music alone")
    gen.add_argument("--seed", type=int, default=0)
    gen.add_argument("--out", required=True)
    gen.add_argument("--no-progress", action="store_true")
    gen.add_argument("--render", action="store_true",
                     help="also write an MP4 next to each BVH (with --music, the song is its sound track)")
    gen.set_defaults(func=_cmd_generate)
    mg = sub.add_parser("merge", help="the weighted mean of checkpoints' weights, as a checkpoint: a fine-tuning "
                        "interpolated with its prior (WiSE-FT), or checkpoints of one run averaged",
                        description="Every floating tensor all checkpoints share is replaced by the weighted mean; "
                                    "the LAST checkpoint is the base (its stage, metadata and the tensors the others "
                                    "lack). E.g. 'mofusion merge PRIOR FINETUNED --weights 0.5,0.5 --out M.ckpt'.")
    mg.add_argument("ckpts", nargs="+", metavar="CKPT", help="two or more checkpoints; the last is the base")
    mg.add_argument("--weights", help="one weight per checkpoint, comma-separated, normalised to sum 1 (default: equal)")
    mg.add_argument("--out", required=True, help="the merged checkpoint to write")
    mg.set_defaults(func=_cmd_merge)
    sm = sub.add_parser("sample", help="sample clips from a checkpoint, as BVH (canonical skeleton, FK) and .npz")
    sm.add_argument("--ckpt", required=True)
    sm.add_argument("--num", type=int, default=4)
    sm.add_argument("--frames", type=int, default=120)
    sm.add_argument("--steps", type=int, default=50, help="model calls (T or more: the full ancestral chain)")
    sm.add_argument("--out", required=True)
    sm.add_argument("--seed", type=int, default=0)
    sm.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    sm.add_argument("--render", action="store_true", help="also write an MP4 next to each BVH")
    sm.set_defaults(func=_cmd_sample)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except MoFusionError as e:
        print(f"mofusion: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:
        # the reader went away (`mofusion bvh info F | head`): stop quietly, as shell tools do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + 13
    except KeyboardInterrupt:
        print("mofusion: interrupted", file=sys.stderr)
        return 130
    except OSError as e:
        where = f"{e.filename}: " if e.filename else ""
        print(f"mofusion: error: {where}{e.strerror or e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except ValueError as e:
        print(f"mofusion: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
