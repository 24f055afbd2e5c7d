"""Music-to-dance: Beat Alignment Score (both variants), PFC, FID_k / FID_g and Div_k / Div_g, with rows
for the ground truth, the model unconditioned, the model with shuffled music and the model; long songs
in in-painted against independent windows; and alternating control of text and music (the gamma curve).

Held-out synthetic songs are made on the fly at tempos 75/80/150/160 bpm and first beats at 0.05/0.8 s
(the default training draws: 90-140 bpm, 0.2-0.6 s; each checkpoint's own tempos, and its parents', are read
from it, stated in the table, and a held-out tempo inside them is an error); the real songs are the shared
ones (never trained on). Intervals are bootstraps clustered by song (by prompt for content recognition). See
mofusion/evaluation/music_benchmark.py and benchmarks/README.md (music-to-dance).

Usage: python benchmarks/music2dance.py --ckpt PATH [--k 4] [--guidance 1,2.5] [--steps 20]
       [--real-root ../shared/data/music] [--long-seconds 30 --window-seconds 8 --overlap-seconds 2]
       [--dance-window-seconds 5 --dance-overlap-seconds 2] [--synthetic-music clicks,band] [--beat-refine] [--best-of 8] [--estimated-tempo] [--mix-ckpt PATH [--mix-only] --gammas 0.5,1,2,4 --mix-guidance 2.5 [--mix-fine-guidance 2.5,5,8] [--mix-coarse-anchor 0,2] [--mix-val-music DIR] [--mix-test-every] [--mix-test-seed 0] --mix-coarse text|music] [--loggers csv]
       [--out outputs/music2dance.md]
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path

from mofusion.tasks.long import DANCE_OVERLAP_S, DANCE_WINDOW_S


def _floats(s: str) -> list[float]:
    return [float(x) for x in s.split(",") if x.strip()]


def _setting_list(flag: str, value: str, mix_ckpt, what: str, example: str) -> list[float]:
    """An alternation setting's list of values (chosen with gamma on validation); SystemExit naming ``flag``
    without --mix-ckpt, or for a list that is empty, repeats a value or holds a non-finite one."""
    if not mix_ckpt:
        raise SystemExit(f"{flag} {what}: give --mix-ckpt")
    try:
        values = _floats(value)
    except ValueError:
        values = []
    if not values or not all(math.isfinite(v) for v in values) or len(set(values)) < len(values):
        raise SystemExit(f"{flag} {value!r}: give distinct finite {example}")
    return values


def setting_tag(fine_guidance, anchor: float) -> str:
    """The JSON key of one alternation setting's validation (``validation_by_setting``)."""
    w = "none" if fine_guidance is None else f"{fine_guidance:g}"
    return f"fine_guidance={w}, coarse_anchor={anchor:g}"


def _agreement_markdown(tests: dict, agree: dict) -> list[str]:
    """``--mix-test-every``'s table: each cell of ``agree`` (:func:`music_benchmark.margin_agreement` over the
    ``tests`` keyed by :func:`setting_tag`) with its validation margin beside its test shares and margin, and how
    the two rank the cells."""
    from mofusion.evaluation import music_benchmark as mb

    lines = ["Test at every setting (a diagnostic of validation: the choice above is validation's alone). Shares: "
             "content of text-only's, kinematic and music BAS of music-only's; the bars pass where all of "
             "`mixing_passes` hold:", "",
             "| setting | gamma | validation margin | test shares | test margin | bars |",
             "| --- | --- | --- | --- | --- | --- |"]
    chosen = agree["chosen"]
    for c in agree["cells"]:
        r = tests[c["setting"]]["rows"][f"gamma={c['gamma']:g}"]
        mark = "**" if (c["setting"], c["gamma"]) == (chosen["setting"], chosen["gamma"]) else ""
        shares = (f"{r['content_of_text_only']:.0%} / {r['bas_kinematic_of_music_only']:.0%} / "
                  f"{r['bas_music_of_music_only']:.0%}")
        lines.append(f"| {mark}{c['setting']}{mark} | {c['gamma']:g} | {c['validation_margin']:.2f} | {shares} | "
                     f"{c['test_margin']:.2f} | {'pass' if mb.mixing_passes(r) else '-'} |")
    return [*lines, "", mb.agreement_summary(agree), ""]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", required=True, help="a music-trained checkpoint (finetune_music2dance or pretrain)")
    ap.add_argument("--k", type=int, default=4, help="samples per song")
    ap.add_argument("--seconds", type=float, default=8.0, help="dance length")
    ap.add_argument("--guidance", default="1,2.5", help="model rows' guidance scales")
    ap.add_argument("--steps", type=int, default=20, help="respaced sampling steps")
    ap.add_argument("--reference", type=int, default=48, help="size of FID's synthetic reference set")
    ap.add_argument("--real-root", default=None, help="folder of real songs (default: ../shared/data/music if present)")
    ap.add_argument("--no-real", action="store_true", help="skip the real songs")
    ap.add_argument("--trim-db", type=float, default=60.0,
                    help="cut the real songs' leading and trailing silence at this many dB below their peak (0: keep it)")
    ap.add_argument("--real-beats", choices=("trimmed", "untrimmed"), default="trimmed",  # mb.REFERENCE_BEATS
                    help="the beats the real songs' dances are scored against: the beat column the model reads "
                         "(trimmed: librosa's, AIST++'s protocol), or a diagnostic, the same tracker without "
                         "librosa's end trim (untrimmed, benchmarks/README.md stop 49)")
    ap.add_argument("--long-seconds", type=float, default=30.0, help="length of the long-song join test (0: skip)")
    ap.add_argument("--dance-window-seconds", type=float, default=DANCE_WINDOW_S,
                    help="the dance rows' sampling window (s): longer dances go in overlapping windows, each "
                         "in-painted from the last (0: one window; the default was chosen on validation songs by "
                         "benchmarks/dance_window.py; the mixing rows stay one window)")
    ap.add_argument("--dance-overlap-seconds", type=float, default=DANCE_OVERLAP_S,
                    help="the overlap of --dance-window-seconds")
    ap.add_argument("--window-seconds", type=float, default=8.0)
    ap.add_argument("--overlap-seconds", type=float, default=2.0)
    ap.add_argument("--synthetic-music", default="clicks",
                    help="held-out synthetic songs' styles, comma-separated (clicks, band); the first also makes "
                         "the validation and long songs")
    ap.add_argument("--mix-ckpt", default=None,
                    help="a text- and music-trained checkpoint for alternating control (with --mix-music-ckpt, any "
                         "text-trained one of the same pretraining, a text-to-motion fine-tuning included)")
    ap.add_argument("--mix-music-ckpt", default=None,
                    help="a music-to-dance checkpoint fine-tuned from --mix-ckpt that reads the music (music-only "
                         "rows and the music steps; needs --mix-coarse music) while --mix-ckpt reads the prompts")
    ap.add_argument("--mix-only", action="store_true",
                    help="with --mix-ckpt: the mixing rows alone (no dance rows, no long-song test)")
    ap.add_argument("--gammas", default="0.5,1,2,4")
    ap.add_argument("--mix-guidance", type=float, default=2.5)
    ap.add_argument("--mix-fine-guidance", default=None,
                    help="alternating control: the guidance scale at the fine signal's steps (default: --mix-guidance); "
                         "a list (2.5,5,8): the scale is chosen with gamma on validation, and test runs the chosen one")
    ap.add_argument("--mix-coarse-anchor", default=None,
                    help="alternating control: the weight of the coarse signal's guidance direction added at the fine "
                         "steps (CanonicalSampling.sample's coarse_anchor; default 0, plain alternating control); a "
                         "list (0,2): chosen with gamma (and --mix-fine-guidance) on validation")
    ap.add_argument("--mix-val-music", default=None,
                    help="a folder of real songs, none of them a test song, that choose gamma and the alternation "
                         "setting in place of the synthetic validation songs (cropped as the real test songs)")
    ap.add_argument("--mix-test-every", action="store_true",
                    help="diagnostic: after testing the chosen setting, test every other one too, and report how "
                         "validation's margins rank the cells against test's (the choice stays validation's)")
    ap.add_argument("--mix-coarse", default="text", choices=("text", "music"),  # music_benchmark.MIX_COARSE
                    help="the coarse signal of alternating control (the other one is the fine signal)")
    ap.add_argument("--beat-refine", action="store_true",
                    help="also rows with each dance beat-refined towards its song's tracked beats (mofusion.tasks.beats), "
                         "the unconditioned model's too, and the music-only and gamma rows of the mixing refined "
                         "(the long-song join test is not refined)")
    ap.add_argument("--refine-iters", type=int, default=None, help="beat refinement's Adam steps (tests)")
    ap.add_argument("--best-of", type=int, default=1,
                    help="also rows with each dance the best of this many samples on its song's tracked beats "
                         "(mofusion.tasks.beats.select_on_beats), the unconditioned model's too, and the music-only "
                         "and gamma rows of the mixing chosen so; the plain rows take each dance's first sample (1: "
                         "no such rows)")
    ap.add_argument("--boots", type=int, default=1000)
    ap.add_argument("--estimated-tempo", action="store_true",
                    help="start the synthetic songs' beat tracker at librosa's tempo estimate, as for a song of "
                         "unknown tempo, not at their known tempo")
    ap.add_argument("--classifier-steps", type=int, default=None, help="evaluator training steps (tests)")
    ap.add_argument("--mix-limit", type=int, default=None, help="at most this many prompts per set (tests)")
    ap.add_argument("--mix-test-seed", type=int, default=0,
                    help="the seed of the mixing's test dances (validation's stay at 1): other seeds show how much "
                         "a test row moves with the sampling noise alone")
    ap.add_argument("--loggers", default="csv", help="comma list of csv, tensorboard, wandb (offline), none")
    ap.add_argument("--log-dir", default="outputs/benchmarks")
    ap.add_argument("--out", default="outputs/music2dance.md")
    args = ap.parse_args(argv)
    from dataclasses import replace

    from mofusion.errors import ConfigError
    from mofusion.formats.audio import AUDIO_SUFFIXES, AudioError, audio_files
    from mofusion.evaluation import music_benchmark as mb
    from mofusion.evaluation.loggers import benchmark_loggers, log_rows
    from mofusion.utils.io import atomic_write_text, table_json_paths

    for flag, p in (("--ckpt", args.ckpt), ("--mix-ckpt", args.mix_ckpt), ("--mix-music-ckpt", args.mix_music_ckpt)):
        if p and not Path(p).is_file():
            raise SystemExit(f"{flag} {p}: no checkpoint file")
    if args.best_of < 1:
        raise SystemExit(f"--best-of {args.best_of}: at least 1 sample a dance")
    if args.mix_only and not args.mix_ckpt:
        raise SystemExit("--mix-only keeps the mixing rows alone: give --mix-ckpt")
    fines: list = [None]
    if args.mix_fine_guidance is not None:
        fines = _setting_list("--mix-fine-guidance", args.mix_fine_guidance, args.mix_ckpt,
                              "scales the fine steps of alternating control", "scales, e.g. 2.5,5,8")
    anchors: list = [0.0]
    if args.mix_coarse_anchor is not None:
        anchors = _setting_list("--mix-coarse-anchor", args.mix_coarse_anchor, args.mix_ckpt,
                                "pulls the fine steps of alternating control", "weights, e.g. 0,2")
    settings = [(w, a) for w in fines for a in anchors]  # validation runs each; test the chosen one
    if args.mix_test_every and not args.mix_ckpt:
        raise SystemExit("--mix-test-every tests the mixing's settings: give --mix-ckpt")
    if args.mix_val_music and not args.mix_ckpt:
        raise SystemExit("--mix-val-music chooses the mixing's setting: give --mix-ckpt")
    if args.mix_val_music and not Path(args.mix_val_music).is_dir():
        raise SystemExit(f"--mix-val-music {args.mix_val_music}: no such folder")
    if args.mix_music_ckpt and (not args.mix_ckpt or args.mix_coarse != "music"):
        raise SystemExit("--mix-music-ckpt reads the coarse music: it needs --mix-ckpt and --mix-coarse music")
    real_root = args.real_root
    if real_root is None and not args.no_real:
        default = Path(os.environ.get("MOFUSION_SHARED_DATA", Path(__file__).resolve().parents[1] / ".." / "shared" / "data")) / "music"
        real_root = str(default) if default.is_dir() else None
    if args.no_real:
        real_root = None
    try:
        loggers = benchmark_loggers(args.loggers, args.log_dir, "music2dance")
        guidance, gammas = tuple(_floats(args.guidance)), _floats(args.gammas)
        music_styles = tuple(v.strip() for v in args.synthetic_music.split(",") if v.strip())
        from mofusion.data.procedural import MUSIC_STYLES

        val_real = None  # the real validation songs, read (and a bad file named) before any sampling
        if args.mix_val_music:
            mb.check_disjoint_songs(args.mix_val_music, real_root)
            if not audio_files(args.mix_val_music):
                raise ValueError(f"--mix-val-music {args.mix_val_music}: no audio files "
                                 f"({', '.join(AUDIO_SUFFIXES)})")
            val_real = mb.shared_songs(args.mix_val_music, args.seconds, mb.MusicBenchmarkOptions.real_start,
                                       args.trim_db or None, group="validation", reference_beats=args.real_beats)
        if not music_styles or set(music_styles) - set(MUSIC_STYLES):
            raise ValueError(f"--synthetic-music {args.synthetic_music!r}: valid styles are {list(MUSIC_STYLES)}")
        # the mixing checkpoints are loaded and matched before any scoring
        mix_sampler = mb.DanceSampler(args.mix_ckpt, guidance=args.mix_guidance, steps=args.steps,
                                      music_expert=args.mix_music_ckpt, best_of=args.best_of,
                                      fine_guidance=fines[0], coarse_anchor=anchors[0]) if args.mix_ckpt else None
        # every synthetic test or validation tempo must lie outside each model's training dances
        from mofusion.stages.checkpoint import read_checkpoint

        metas = {f"{flag} {p}": read_checkpoint(p).meta for flag, p in
                 (("--ckpt", args.ckpt), ("--mix-ckpt", args.mix_ckpt), ("--mix-music-ckpt", args.mix_music_ckpt)) if p}
        mb.check_held_out_tempos(mb.training_tempos(metas[f"--ckpt {args.ckpt}"]), mb.HELD_OUT_BPM,
                                 f"--ckpt {args.ckpt}: held-out")
        # and no real test or validation song may be one a model trained on (the music_folder source)
        for name, meta in metas.items():
            mb.check_untrained_songs(meta, {"test": real_root, "validation": args.mix_val_music}, name)
        for m in ([mix_sampler.module, mix_sampler.expert] if mix_sampler else []):
            if m is not None:
                draws = mb.module_tempos(m)
                mb.check_held_out_tempos(draws, mb.VAL_BPM, "mixing: validation")
                mb.check_held_out_tempos(draws, mb.HELD_OUT_BPM, "mixing: held-out")
    except (ValueError, ConfigError, AudioError) as e:
        raise SystemExit(str(e)) from None
    refine = None
    if args.beat_refine:
        from mofusion.tasks.beats import BeatRefineConfig

        refine = BeatRefineConfig() if args.refine_iters is None else BeatRefineConfig(iters=args.refine_iters)
    known_tempo = not args.estimated_tempo  # the synthetic songs' beat tracker starts at their tempo
    opts = mb.MusicBenchmarkOptions(seconds=args.seconds, k=args.k, guidance=guidance, steps=args.steps,
                                    reference=args.reference, real_root=real_root, boots=args.boots,
                                    real_trim_db=args.trim_db or None, real_beats=args.real_beats,
                                    synthetic_music=music_styles, beat_refine=refine,
                                    known_tempo=known_tempo, window_s=args.dance_window_seconds or None,
                                    overlap_s=args.dance_overlap_seconds, best_of=args.best_of)
    if args.mix_only:
        results, parts = {"wall_s": 0.0}, []
    else:
        results = mb.music_benchmark(args.ckpt, opts)
        parts = ["## Music-to-dance", "", mb.markdown(results)]
    if args.long_seconds > 0 and not args.mix_only:
        if real_root:
            song = mb.shared_songs(real_root, args.long_seconds, opts.real_start, opts.real_trim_db,
                                   reference_beats=opts.real_beats)[0]
        else:
            song = mb.synthetic_songs(mb.HELD_OUT_BPM[:1], mb.HELD_OUT_OFFSETS[:1], args.long_seconds, "long",
                                       music_styles[0], known_tempo=known_tempo)[0]
        j = mb.long_sequence_joins(args.ckpt, song, args.window_seconds, args.overlap_seconds, args.k, args.steps)
        results["long"] = j
        parts += ["## Long songs in windows", "",
                  f"{j['song']}, {j['seconds']:.0f} s in {j['window_s']:g} s windows with {j['overlap_s']:g} s overlap "
                  f"({j['joins']} joins), {args.k} samples; joint acceleration (m/s^2) at the joins and inside:", "",
                  "| windows | at joins | inside | ratio |", "| --- | --- | --- | --- |"]
        for name in ("inpainted", "independent"):
            r = j[name]
            parts.append(f"| {name} | {r['at_joins']:.2f} | {r['inside']:.2f} | {r['ratio']:.2f} |")
        parts.append("")
    if args.mix_ckpt:
        from mofusion.evaluation import recognition as R
        from mofusion.evaluation.text2motion import bandai_labelled_clips

        ev, skel = bandai_labelled_clips("bandai_evaluator")
        cls = R.ClassifierConfig() if args.classifier_steps is None else replace(R.ClassifierConfig(),
                                                                                steps=args.classifier_steps)
        recognizer = R.train_classifier(ev["train"], skel, cls)
        contents, styles = recognizer.scored_contents, recognizer.scored_styles
        limit = args.mix_limit or len(contents)
        sampler = mix_sampler
        if val_real is not None:  # real songs, cropped as the real test songs are
            val_songs = val_real
            where = f"Validation ({len(val_songs)} songs of {args.mix_val_music}"
        else:
            val_songs = mb.synthetic_songs(mb.VAL_BPM, mb.VAL_OFFSETS, args.seconds, "validation", music_styles[0],
                                           known_tempo=known_tempo)
            where = (f"Validation ({len(val_songs)} synthetic {music_styles[0]} songs at "
                     f"{', '.join(f'{b:g}' for b in mb.VAL_BPM)} bpm")
        vals, singles = {}, {}  # the single-signal rows are sampled once, whatever the setting
        for w, a in settings:  # each setting of the fine steps on validation; test runs the chosen one
            sampler.fine_guidance, sampler.coarse_anchor = w, a
            vals[w, a] = mb.mixing_rows(sampler, recognizer, mb.mixing_prompts(contents, styles, 1)[:limit],
                                        val_songs, gammas, seed=1, boots=args.boots, coarse=args.mix_coarse,
                                        refine=refine, best=args.best_of > 1, singles=singles)
        (wf, anchor), gamma = mb.choose_mixing(vals, gammas)
        sampler.fine_guidance, sampler.coarse_anchor, val = wf, anchor, vals[wf, anchor]
        test_songs = mb.shared_songs(real_root, args.seconds, opts.real_start, opts.real_trim_db,
                                     reference_beats=opts.real_beats) if real_root else \
            mb.synthetic_songs(mb.HELD_OUT_BPM, mb.HELD_OUT_OFFSETS, args.seconds, "synthetic", music_styles[0],
                               known_tempo=known_tempo)
        test_singles: dict = {}

        def test_rows():
            return mb.mixing_rows(sampler, recognizer, mb.mixing_prompts(contents, styles, 0)[:limit], test_songs,
                                  gammas, seed=args.mix_test_seed, boots=args.boots, coarse=args.mix_coarse,
                                  refine=refine, best=args.best_of > 1, singles=test_singles)

        test = test_rows()
        tests = {(wf, anchor): test}
        if args.mix_test_every:  # a diagnostic of validation, after the chosen setting's test, which it leaves alone
            for w, a in settings:
                if (w, a) not in tests:
                    sampler.fine_guidance, sampler.coarse_anchor = w, a
                    tests[w, a] = test_rows()
            sampler.fine_guidance, sampler.coarse_anchor = wf, anchor
        test["chosen_gamma"] = gamma  # judge_mixing below adds "passes" (and, refined, "refined_text_only_passes")
        results["mixing"] = {"validation": val, "test": test, "guidance": args.mix_guidance,
                             "prompt_ckpt": args.mix_ckpt, "music_expert": args.mix_music_ckpt,
                             "validation_music": args.mix_val_music or f"synthetic {music_styles[0]}",
                             "test_seed": args.mix_test_seed, "real_beats": opts.real_beats}
        if len(fines) > 1 and len(anchors) == 1:
            results["mixing"]["validation_by_fine_guidance"] = {f"{w:g}": v for (w, _), v in vals.items()}
        if len(settings) > 1:
            results["mixing"]["validation_by_setting"] = {setting_tag(w, a): v for (w, a), v in vals.items()}
        if args.mix_test_every:
            tagged = {setting_tag(w, a): v for (w, a), v in tests.items()}
            results["mixing"]["test_by_setting"] = tagged
            agree = mb.margin_agreement({setting_tag(w, a): v for (w, a), v in vals.items()}, tagged, gammas)
            results["mixing"]["agreement"] = agree
        fine = "music" if args.mix_coarse == "text" else "text"
        expert = f" (the music read by {args.mix_music_ckpt})" if args.mix_music_ckpt else ""
        retimed = f"; the music-only and gamma rows {test['post']} (text-only is not)" if test["post"] else ""
        scales = (f"; guidance {args.mix_guidance:g} at the {args.mix_coarse} steps, {wf:g} at the {fine} steps"
                  if wf is not None else "")
        if len(anchors) > 1 or anchor != 0.0:
            scales += f"; the {args.mix_coarse} direction at the {fine} steps with weight {anchor:g}"
        beats = ("librosa's beats without its end trim" if opts.real_beats == "untrimmed"
                 else "the beat column the model reads (librosa's, end-trimmed)")
        parts += [f"## Alternating control: {args.mix_coarse} coarse, {fine} fine{expert}{retimed}{scales}", "",
                  *([f"Real songs' dances are scored on {beats}.", ""] if real_root or val_real is not None else [])]
        for (w, a), v in vals.items():
            what = [*([] if len(fines) == 1 else [f"{w:g} at the {fine} steps"]),
                    *([] if len(anchors) == 1 else [f"anchor {a:g}"])]
            parts += [f"{where}{''.join('; ' + x for x in what)}):", "", mb.mixing_markdown(v), ""]
        chosen = (f"gamma = {gamma:g}" + ("" if len(fines) == 1 else f" and {wf:g} at the {fine} steps")
                  + ("" if len(anchors) == 1 else f" and anchor {anchor:g}"))
        def dd(res: dict, v: str, control: str) -> str:
            return mb.diff_text(res["rows"][f"gamma={gamma:g}"][f"matched_minus_{control}_{v}"])

        seeded = "" if args.mix_test_seed == 0 else f" (sampling seed {args.mix_test_seed})"
        parts += [f"{chosen} chosen on validation. Test{seeded}:", "",
                  mb.mixing_markdown(test), "", *mb.judge_mixing(test, gamma), "",
                  f"Test per song. Two diagnostics beside the shuffled control, at gamma = {gamma:g}: matched minus "
                  f"every other song, kinematic {dd(test, 'kinematic', 'others')}, music {dd(test, 'music', 'others')}; "
                  f"matched minus the own song at a random phase, kinematic {dd(test, 'kinematic', 'chance')}, music "
                  f"{dd(test, 'music', 'chance')}:", "",
                  mb.by_song_markdown(test["rows"], ["text only", "music only", f"gamma={gamma:g}"]), ""]
        if args.mix_test_every:
            parts += _agreement_markdown(tagged, agree)
    table = "\n".join(parts)
    print(table)
    out, js = table_json_paths(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, table + "\n")
    atomic_write_text(js, json.dumps(results, indent=1, default=float))
    log_rows(loggers, mb.flat_metrics(results), {"ckpt": args.ckpt, "k": args.k, "steps": args.steps,
                                                 "mix_ckpt": args.mix_ckpt or ""})
    print(f"table: {out}, json: {js} ({results['wall_s']:.0f} s for the dance rows)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
