"""The text benchmark on Bandai-Namco with the recognition protocol: rows, guidance chosen on validation.

* **Evaluator.** One classifier (:mod:`mofusion.evaluation.recognition`) trained on the clips of
  ``conf/splits/bandai_evaluator.yaml``'s train split (dataset-1, dataset-2 takes 001-003), cached.
  A split's test and validation clips are scored only where the evaluator never saw them.
* **Splits.** ``bandai`` (test take 006, validation take 005) and ``bandai_compositional`` (7
  content-style pairs held out of every stage; validation take 005 of the others).
* **Rows.** ``real`` (crops of the real test clips, a second draw from FID's reference), ``mean motion``,
  ``retrieval`` (nearest training sentence), then per checkpoint ``w=0`` (the text ignored) and each
  guidance scale. The scale marked *chosen* maximises content + style accuracy on validation.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from mofusion.evaluation import recognition as R
from mofusion.evaluation import text2motion as t2m
from mofusion.stages.checkpoint import load_stage
from mofusion.stages.common import FULL_SPAN, parse_spans  # noqa: F401 (the benchmark's option parser)


@dataclass
class BenchmarkOptions:
    """``k`` samples per test clip; ``steps`` respaced sampling steps; ``guidance`` the scales tried on
    validation and reported on test (w = 0 is always added); ``max_seconds`` caps a query's duration
    (the fine-tuning windows' length)."""

    k: int = 10
    steps: int = 20
    guidance: list[float] = field(default_factory=lambda: [1.0, 2.5, 5.0])
    max_seconds: float = 5.12
    seed: int = 0
    boots: int = 200
    classifier: R.ClassifierConfig = field(default_factory=R.ClassifierConfig)
    cache_dir: str | None = None
    classifier_cache: str | None = None
    limit: int | None = None  # at most this many test and validation clips (tests)
    #: composed guidance: each prompt sampled from its content alone and its style alone (Bandai-Namco's
    #: sentences of one label), ``x0_u + w sum (x0_part - x0_u)``, in place of guidance on the whole prompt
    compose: bool = False
    #: contrast guidance's scales, swept with ``guidance`` on validation (0: plain guidance): each prompt guided
    #: away from its style alone, ``x0_u + w (x0_c - x0_u) + lambda (x0_c - x0_style)``
    contrast: list[float] = field(default_factory=lambda: [0.0])
    #: style contrast's scales, swept with the others (0: none): each prompt also guided away from its content
    #: alone, ``+ mu (x0_c - x0_content)``, which stresses its style as ``contrast`` stresses its action
    style_contrast: list[float] = field(default_factory=lambda: [0.0])
    #: the steps each contrast term applies at, ``(lo, hi)`` fractions of T (``lo T < t <= hi T``), swept
    #: with the scales (a guidance interval; (0, 1): every step). Only scales other than 0 take a span.
    contrast_span: list[tuple[float, float]] = field(default_factory=lambda: [FULL_SPAN])
    style_contrast_span: list[tuple[float, float]] = field(default_factory=lambda: [FULL_SPAN])


def _span_text(scale: float, span) -> str:
    return "" if tuple(span) == FULL_SPAN or not scale else f"@{span[0]:g}-{span[1]:g}"


def row_name(label: str, w: float, contrast: float = 0.0, style_contrast: float = 0.0,
             contrast_span=FULL_SPAN, style_contrast_span=FULL_SPAN) -> str:
    """A checkpoint's row at guidance ``w``, contrast scale ``contrast`` and style contrast scale
    ``style_contrast`` (each omitted when 0), each with its span of steps where it is not all of them
    (``c=1@0.5-1``)."""
    return (f"{label} w={w:g}" + (f" c={contrast:g}{_span_text(contrast, contrast_span)}" if contrast else "")
            + (f" s={style_contrast:g}{_span_text(style_contrast, style_contrast_span)}" if style_contrast else ""))


def setting_grid(opts: "BenchmarkOptions") -> list[tuple]:
    """The validation sweep's settings ``(w, c, s, c_span, s_span)``: every combination, a zero scale with
    the full span alone (its span changes nothing)."""
    grid = []
    for w in opts.guidance:
        for c in opts.contrast:
            for s in opts.style_contrast:
                for cs in (opts.contrast_span if c else [FULL_SPAN]):
                    for ss in (opts.style_contrast_span if s else [FULL_SPAN]):
                        grid.append((w, c, s, tuple(cs), tuple(ss)))
    return grid


def from_fixed_rate(method, fps: float = t2m.GEN_FPS):
    """A TEMOS-style method ((sentences, frames at ``fps``) -> one sample each) as a recognition method;
    ``k`` calls give the ``k`` samples (a deterministic method repeats itself)."""

    def run(prompts, seconds, k, seed):
        frames = [int(np.floor(s * fps + 1e-9)) + 1 for s in seconds]
        draws = [method(prompts, frames) for _ in range(k)]
        return [[d[i] for d in draws] for i in range(len(prompts))], fps

    return run


def sentence_mode(module) -> str:
    """The Bandai-Namco sentence mode a checkpoint was trained with (``data.sources.bandai.sentences`` of
    its resolved config; ``full`` where it has none): its prompts are written the same way."""
    cfg = (module.hparams.get("run_config") or {}).get("data", {}).get("sources", {}).get("bandai") or {}
    return str(cfg.get("sentences", "full"))


def _as_text_clips(clips) -> list[t2m.TextClip]:
    return [t2m.TextClip(c.id, (c.text,), c.joints, R.FPS) for c in clips]


def recognition_benchmark(split: str, checkpoints: dict[str, str], opts: BenchmarkOptions | None = None,
                          log=print) -> dict:
    """Score the baselines and every checkpoint on ``split``; returns a JSON-able dict with the evaluator's
    meta, the per-row numbers (``rows``), the validation sweep, the chosen scale and the paired
    differences chosen-w minus w = 0 per checkpoint."""
    opts = opts or BenchmarkOptions()
    t0 = time.perf_counter()
    ev, skel = t2m.bandai_labelled_clips("bandai_evaluator", opts.cache_dir)
    recognizer = R.train_classifier(ev["train"], skel, opts.classifier, opts.classifier_cache)
    seen = {c.id for c in ev["train"]}
    data, _ = t2m.bandai_labelled_clips(split, opts.cache_dir)
    test = [c for c in data["test"] if c.scored and c.id not in seen][: opts.limit]
    val = [c for c in data["val"] if c.scored and c.id not in seen][: opts.limit]
    train = [c for c in data["train"] if c.scored]
    dropped = sum(1 for c in data["test"] if c.scored and c.id in seen)
    if not test or not val:
        raise ValueError(f"split {split}: {len(test)} test and {len(val)} validation clips the evaluator never saw")
    log(f"{split}: {len(test)} test clips scored ({dropped} more the evaluator trained on are not), "
        f"{len(val)} validation, {len(train)} training clips for the baselines; evaluator {recognizer.meta['path']}")
    from mofusion.data.sources.bandai import prompt

    labels = {c.text: (c.content, c.style) for cl in data.values() for c in cl}  # a prompt's own labels
    embed = t2m.text_embedder()
    methods = {"mean motion": from_fixed_rate(t2m.MeanMotion(_as_text_clips(train), skel)),
               "retrieval": R.RetrievalMethod(train, embed)}
    sweep: dict[str, dict] = {}
    best_setting: dict[str, tuple] = {}  # label -> the chosen (w, c, s, c_span, s_span)
    best_val: dict[str, float] = {}  # label -> its chosen setting's validation content + style
    for label, path in checkpoints.items():
        path = load_stage(path, expect=("pretrain", "finetune_text2motion"),
                          hint="text benchmarks need a text-trained checkpoint")  # loaded once, every scale
        mode = sentence_mode(path)
        # the prompts in the checkpoint's sentence mode; contrast: the prompt's style alone, and composed
        # guidance's parts: its content alone and its style alone, the same way
        prompt_of = None if mode == "full" else (lambda p, mode=mode: prompt(*labels[p], mode))
        contrast_of = (lambda p, mode=mode: prompt(None, labels[p][1], mode)) if any(opts.contrast) else None
        style_of = (lambda p, mode=mode: prompt(labels[p][0], None, mode)) if any(opts.style_contrast) else None
        parts_of = ((lambda p, mode=mode: [prompt(labels[p][0], None, mode), prompt(None, labels[p][1], mode)])
                    if opts.compose else None)
        if mode != "full":
            log(f"  {label}: trained with sentences={mode}; prompted like {prompt(*labels[test[0].text], mode)!r}")
        val_rows = {}
        grid = setting_grid(opts)
        kw = dict(parts_of=parts_of, contrast_of=contrast_of, prompt_of=prompt_of, style_contrast_of=style_of)

        def method(w, c, s, cs, ss):
            return t2m.ModelMethod(path, w, opts.steps, contrast=c, style_contrast=s, contrast_span=cs,
                                   style_contrast_span=ss, **kw)

        for setting in grid:
            rows, _ = R.evaluate_rows(recognizer, val, {"m": method(*setting)}, opts.k, opts.max_seconds,
                                      seed=opts.seed + 7, boots=0)
            val_rows[setting] = rows["m"]
            log(f"  {row_name(label, *setting)} validation: content {rows['m']['content_acc']:.1%}, "
                f"style {rows['m']['style_acc']:.1%}")
        score = {st: r["content_acc"] + r["style_acc"] for st, r in val_rows.items()}
        best_setting[label] = max(grid, key=score.get)
        best_val[label] = score[best_setting[label]]
        sweep[label] = {row_name("", *st).strip(): {k: v for k, v in r.items() if not k.endswith("_ci")}
                        for st, r in val_rows.items()}
        methods[row_name(label, 0.0)] = t2m.ModelMethod(path, 0.0, opts.steps)
        for setting in grid:
            methods[row_name(label, *setting)] = method(*setting)
    rows, scored = R.evaluate_rows(recognizer, test, methods, opts.k, opts.max_seconds, seed=opts.seed,
                                   boots=opts.boots)

    def chosen_row(label: str) -> str:
        return row_name(label, *best_setting[label])

    truth_c = np.array([c.content for c in test])
    truth_s = np.array([c.style for c in test])
    diffs = {label: R.paired_difference(scored[chosen_row(label)],
                                        scored[row_name(label, 0.0)], truth_c, truth_s, seed=opts.seed,
                                        clusters=R.prompt_clusters([c.text for c in test]))
             for label in checkpoints}
    confusions = {label: content_confusions(scored[chosen_row(label)]) for label in checkpoints}
    real = rows["real"]
    for label in checkpoints:
        r = rows[chosen_row(label)]
        r["content_of_real"] = r["content_acc"] / max(real["content_acc"], 1e-9)
        r["style_of_real"] = r["style_acc"] / max(real["style_acc"], 1e-9)
    return {"split": split, "test_clips": len(test), "val_clips": len(val), "dropped_seen": dropped,
            "samples_per_clip": opts.k, "steps": opts.steps, "evaluator": recognizer.meta,
            "chance": {"content": 1 / len(recognizer.scored_contents), "style": 1 / len(recognizer.scored_styles)},
            "rows": rows, "validation": sweep, "chosen": {k: b[0] for k, b in best_setting.items()},
            "chosen_contrast": {k: b[1] for k, b in best_setting.items()},
            "chosen_style_contrast": {k: b[2] for k, b in best_setting.items()},
            "chosen_spans": {k: {"contrast": list(b[3]), "style_contrast": list(b[4])} for k, b in best_setting.items()},
            "vs_unconditioned": diffs, "confusions": confusions,
            # with several checkpoints (a fine-tuning's steps, its merges with the prior), the one whose chosen
            # setting scores best on validation: a choice of checkpoint made without the test clips
            "best_on_validation": max(best_val, key=best_val.get), "validation_score": best_val,
            "seconds": time.perf_counter() - t0}


def content_confusions(s: R.Scored) -> dict[str, dict[str, float]]:
    """What a row makes of each prompt: per prompt, the fraction of its samples the evaluator recognises as
    each content, most frequent first (a held-out pair generated as another content of its style shows up
    here)."""
    counts: dict[str, dict[str, int]] = {}
    for p, c in zip(s.prompt, s.content):
        n = counts.setdefault(str(p), {})
        n[str(c)] = n.get(str(c), 0) + 1
    return {p: {c: k / sum(n.values()) for c, k in sorted(n.items(), key=lambda kv: -kv[1])} for p, n in counts.items()}


def flat_metrics(results: dict) -> dict[str, float]:
    """``text_recognition/<split>/<row>/<metric>`` -> value, for the loggers."""
    out = {}
    for row, r in results["rows"].items():
        for k in ("content_acc", "style_acc", "fid", "diversity", "multimodality"):
            out[f"text_recognition/{results['split']}/{row}/{k}"] = r[k]
    return out


def chosen_setting(results: dict, label: str) -> tuple:
    """The chosen ``(w, c, s, c_span, s_span)`` of ``label`` (style contrast 0 and full spans in results
    written before they existed)."""
    spans = (results.get("chosen_spans") or {}).get(label) or {}
    return (results["chosen"][label], results["chosen_contrast"][label],
            float((results.get("chosen_style_contrast") or {}).get(label, 0.0)),
            tuple(spans.get("contrast", FULL_SPAN)), tuple(spans.get("style_contrast", FULL_SPAN)))


def markdown(results: dict) -> str:
    """The rows, the chosen scales and the differences against w = 0, as markdown."""
    rows = dict(results["rows"])
    for label in results["chosen"]:
        key = row_name(label, *chosen_setting(results, label))
        rows = {(f"{k} (chosen)" if k == key else k): v for k, v in rows.items()}
    ch = results["chance"]
    lines = [f"Split `{results['split']}`: {results['test_clips']} test clips x {results['samples_per_clip']} samples, "
             f"{results['steps']} sampling steps.", "", R.markdown(rows, (ch["content"], ch["style"]))]
    def chosen(label: str) -> tuple[tuple, dict]:
        setting = chosen_setting(results, label)
        return setting, results["rows"][row_name(label, *setting)]

    for label, d in results["vs_unconditioned"].items():
        setting, r = chosen(label)
        lines.append(f"{label}: {row_name('', *setting).strip()} chosen on validation; content {r['content_of_real']:.0%} and style "
                     f"{r['style_of_real']:.0%} of the real clips' accuracy; minus w=0: content "
                     f"{d['content']['diff']:+.1%} [{d['content']['ci'][0]:+.1%}, {d['content']['ci'][1]:+.1%}], "
                     f"style {d['style']['diff']:+.1%} [{d['style']['ci'][0]:+.1%}, {d['style']['ci'][1]:+.1%}].")
    best = results.get("best_on_validation")
    if best and len(results["chosen"]) > 1:
        setting, r = chosen(best)
        lines.append(f"Best on validation over the {len(results['chosen'])} checkpoints: {best}, "
                     f"{row_name('', *setting).strip()} (validation content + style "
                     f"{results['validation_score'][best]:.1%}); test content {r['content_acc']:.1%} "
                     f"({r['content_of_real']:.0%} of real), style {r['style_acc']:.1%} ({r['style_of_real']:.0%}).")
    for label, conf in (results.get("confusions") or {}).items():
        lines += ["", f"What {row_name(label, *chosen_setting(results, label))} makes of each prompt (the evaluator's contents, the three "
                      "most frequent):", "", "| prompt | recognised as |", "| --- | --- |"]
        for prompt, fr in conf.items():
            top = ", ".join(f"{k} {v:.0%}" for k, v in list(fr.items())[:3])
            lines.append(f"| {prompt} | {top} |")
    return "\n".join(lines)
