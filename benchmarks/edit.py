"""Zero-shot body-part editing on the shared Bandai-Namco test take, on its native skeleton.

**Reconstruction.** On each test clip a part (the left arm; the legs) is hidden over frames 30-90 (30 fps)
and re-synthesised by a pretraining checkpoint (`mofusion edit`'s path: retargeting, per-feature
in-painting, inverse retargeting). The model's input is the clip with the hidden part already replaced by
the baseline, so nothing of the hidden truth reaches it. The baseline slerps the part's local rotations
across the hidden frames. Metrics: the part's joint-position error against the truth over the hidden
frames (cm; every joint the part moves), and the velocity jump at the two edges of the range (the change
of joint velocity across the edge frame, m/s) against the truth's own jump there.

**With text** (``--text-case``): clips of the take (every style of a content) get one arm edited over the
whole clip but its first and last 8 frames, with a prompt that asks for another content of that arm
(``TEXT_CASES``: a raised hand made to wave, a wave made a raised hand, a wave on a walk, and the other
hand added or taken away; ``--cases`` for others); the shared
recognition classifier (`mofusion.evaluation.recognition`, the text benchmark's evaluator) scores how
often it recognises the prompt's content in the edited clips against the unedited ones. Guidance 0 is
the same edit without the prompt: what re-synthesis alone does to the content; with it in ``--guidance``,
a second table pairs each scale's edits with those at w = 0 (the prompt's own effect). A third gives the
measure's ceiling: the real part of the prompt's content (the same style's clip of the take) transplanted.
``--ckpt`` may also be a text-to-motion fine-tuning on the canonical skeleton (stronger text conditioning).

Usage: python benchmarks/edit.py --ckpt PRETRAIN_CKPT [--limit 10] [--per-content 1] [--steps 50]
       [--blend-s 0,0.5] [--parts "left arm,legs"] [--text-case --guidance 0,8 [--cases "A:part:B;..."]]
       [--take 006|005] [--out outputs/edit.md]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch


def slerp_part(m, joints: list[int], a: int, b: int):
    """``m`` with ``joints``' local rotations slerped from frame a-1 to frame b+1 over frames a..b."""
    from mofusion.geometry import matrix_to_quat, quat_slerp, quat_to_matrix

    R = m.rotations.clone()
    q0, q1 = matrix_to_quat(R[a - 1, joints]), matrix_to_quat(R[b + 1, joints])
    q1 = torch.where(((q0 * q1).sum(-1, keepdim=True) < 0), -q1, q1)
    for f in range(a, b + 1):
        w = torch.full(q0.shape[:-1], (f - a + 1) / (b - a + 2), dtype=q0.dtype)
        R[f, joints] = quat_to_matrix(quat_slerp(q0, q1, w))
    return type(m)(m.skeleton, R, m.translations.clone(), fps=m.fps, name=m.name)


#: the text cases: (the clips' content, the part edited, the content the prompt asks for).
#: * a raised hand made to wave and a wave made a raised hand (the arm's motion tells them apart), and the
#:   issue's example, a wave on a walk, where the legs the edit keeps still walk: the rest of the body keeps
#:   the clip's content, so re-synthesis alone already moves the classifier (stop 28);
#: * the other hand added or taken away (one hand raised or waving made both, and back): the contents
#:   differ in the edited arm alone, so the prompt, not the re-synthesis, has to make the difference.
TEXT_CASES = [("raise-up-left-hand", "left_arm", "wave-left-hand"),
              ("raise-up-right-hand", "right_arm", "wave-right-hand"),
              ("wave-left-hand", "left_arm", "raise-up-left-hand"),
              ("wave-right-hand", "right_arm", "raise-up-right-hand"),
              ("walk", "left_arm", "wave-left-hand"),
              ("raise-up-left-hand", "right_arm", "raise-up-both-hands"),
              ("raise-up-right-hand", "left_arm", "raise-up-both-hands"),
              ("wave-left-hand", "right_arm", "wave-both-hands"),
              ("wave-right-hand", "left_arm", "wave-both-hands"),
              ("raise-up-both-hands", "right_arm", "raise-up-left-hand"),
              ("raise-up-both-hands", "left_arm", "raise-up-right-hand"),
              ("wave-both-hands", "right_arm", "wave-left-hand"),
              ("wave-both-hands", "left_arm", "wave-right-hand")]
#: named groups of cases, each pooled in its own row, both chosen on the validation take 005
#: (benchmarks/README.md, editing):
#: * "wave -> raise" (stop 28): the only cases of the first kind whose edits the classifier told apart;
#: * "the other hand added" (stop 29): the cases where the prompt's own effect (against w = 0) was largest
#:   and the transplant ceiling 43-100%: the issue's bar is scored on these.
NAMED = {"wave -> raise": [("wave-left-hand", "left_arm", "raise-up-left-hand"),
                           ("wave-right-hand", "right_arm", "raise-up-right-hand")],
         "the other hand added": [("raise-up-left-hand", "right_arm", "raise-up-both-hands"),
                                  ("raise-up-right-hand", "left_arm", "raise-up-both-hands"),
                                  ("wave-left-hand", "right_arm", "wave-both-hands"),
                                  ("wave-right-hand", "left_arm", "wave-both-hands")]}


def parse_cases(spec: str) -> list[tuple[str, str, str]]:
    """``--cases``: 'content:part:prompt content' items, ';'-separated (contents of dataset-2, a part
    :func:`~mofusion.tasks.edit.select_joints` knows)."""
    out = []
    for item in (v.strip() for v in spec.split(";")):
        if not item:
            continue
        bits = item.split(":")
        if len(bits) != 3 or not all(bits):
            raise SystemExit(f"--cases: {item!r} is not 'content:part:prompt content'")
        out.append(tuple(bits))
    return out


#: kept frames at each end of a text case's clip (30 fps)
MARGIN = 8


def _paired_ci(a: np.ndarray, b: np.ndarray, rng, boots: int) -> tuple[float, float]:
    """95% bootstrap interval of mean(a) - mean(b), resampling the pairs (clips)."""
    d = rng.integers(0, len(a), (boots, len(a)))
    lo, hi = np.percentile(a[d].mean(1) - b[d].mean(1), [2.5, 97.5])
    return float(lo), float(hi)


def edge_jump(P: np.ndarray, edges: list[int], fps: float) -> float:
    """Mean over ``edges`` and joints of |v(e) - v(e - 1)| with v(f) = (P[f] - P[f - 1]) fps (m/s)."""
    out = []
    for e in edges:
        v1, v0 = (P[e] - P[e - 1]) * fps, (P[e - 1] - P[e - 2]) * fps
        out.append(np.linalg.norm(v1 - v0, axis=-1).mean())
    return float(np.mean(out))


def near_jump(P: np.ndarray, edges: list[int], fps: float, k: int = 8) -> float:
    """The largest :func:`edge_jump` over the frames within ``k`` of each edge (m/s): where meeting the
    borders' velocity (:func:`mofusion.run.edit.meet_borders`) spreads the change of speed."""
    return float(np.mean([max(edge_jump(P, [f], fps) for f in range(max(e - k, 2), min(e + k + 1, len(P))))
                          for e in edges]))


def part_speed(P: np.ndarray, a: int, b: int, fps: float) -> float:
    """Mean over frames a..b and joints of |P[f] - P[f - 1]| fps (m/s): how much a part moves (an edit that
    averages over what the part could do moves less than the truth)."""
    return float((np.linalg.norm(np.diff(P[a - 1: b + 1], axis=0), axis=-1) * fps).mean())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", required=True,
                    help="a pretraining checkpoint, or a text-to-motion fine-tuning on the canonical skeleton")
    ap.add_argument("--limit", type=int, default=10, help="contents (one clip each, times --per-content)")
    ap.add_argument("--per-content", type=int, default=1, help="styles per content (1-7)")
    ap.add_argument("--frames", default="30-90", help="the hidden range (30 fps frames, inclusive)")
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--post", default="delta", choices=["vanilla", "repaint", "delta"])
    ap.add_argument("--blend-s", default=None,
                    help="meet_borders' velocity blends to compare, seconds (0: position only; default BLEND_S)")
    ap.add_argument("--parts", default="left arm,legs", help="the reconstruction's parts (left arm, legs)")
    ap.add_argument("--text-case", action="store_true", help="also the text-guided case (needs the evaluator)")
    ap.add_argument("--cases", default=None,
                    help="text cases instead of TEXT_CASES: 'content:part:prompt content', ';'-separated")
    ap.add_argument("--guidance", default=None,
                    help="text cases' guidance scales, comma-separated (0: the edit without the prompt; default EDIT_GUIDANCE)")
    ap.add_argument("--take", default="006", help="the take scored (005: validation, to choose --guidance and --blend-s)")
    ap.add_argument("--boots", type=int, default=1000)
    ap.add_argument("--root", default=None)
    ap.add_argument("--out", default="outputs/edit.md")
    args = ap.parse_args(argv)
    from mofusion.data.source import default_data_root
    from mofusion.formats.bvh_motion import load_bvh
    from mofusion.run.edit import edit_motion, load_edit_module
    from mofusion.tasks.edit import select_joints
    from mofusion.utils.io import write_table_and_json

    root = Path(args.root) if args.root else default_data_root() / "bandai-namco"
    # one clip per content, the style turning with it (the take's 70 files sorted are content-major: 7 styles
    # each), so every kind of motion is in the set; clips too short for the range are skipped and counted
    every = sorted((root / "dataset-2" / "data").glob(f"*_{args.take}.bvh"))
    # --per-content K takes K styles of each content (turning with it), for tighter intervals
    files = [every[k * 7 + (k + i) % 7] for i in range(args.per_content) for k in range(len(every) // 7)]
    files = sorted(files[: args.limit * args.per_content])
    module = load_edit_module(args.ckpt)
    a, b = (int(v) for v in args.frames.split("-"))
    t0 = time.perf_counter()
    from mofusion.run.edit import BLEND_S, EDIT_GUIDANCE

    blends = [float(v) for v in str(BLEND_S if args.blend_s is None else args.blend_s).split(",") if v.strip()]
    # rows: each part with each velocity blend of meet_borders (0: position only; BLEND_S the default)

    def row_name(part: str, s_: float) -> str:  # the shipped blend's rows carry the part's name alone
        return part if s_ == BLEND_S else (f"{part}, position only" if s_ == 0 else f"{part}, velocity blend {s_:g} s")

    parts = {row_name(p, s_): (names, s_) for s_ in blends
             for p, names in (("left arm", ["left_arm"]), ("legs", ["left_leg", "right_leg"]))
             if p in args.parts.split(",")}
    skipped: list[str] = []
    res: dict = {p: {"edit_cm": [], "interp_cm": [], "edit_jump": [], "truth_jump": [], "interp_jump": [],
                     "edit_near": [], "truth_near": [], "edit_speed": [], "truth_speed": []} for p in parts}
    for f in files:
        truth = load_bvh(f)
        if truth.num_frames < b + 3:
            skipped.append(f.stem)
            continue
        sk = truth.skeleton
        P_t = truth.positions().numpy() * sk.unit
        for pname, (names, blend) in parts.items():
            sel, _ = select_joints(sk, names)
            moved = sorted({k for j in sel for k in sk.subtree(j)})
            hidden = slerp_part(truth, sel, a, b)
            edited = edit_motion(module, hidden, sel, False, range(a, b + 1), steps=args.steps,
                                 postprocessor=args.post, reference=hidden, blend_s=blend)
            R = hidden.rotations.clone()
            R[a:b + 1, sel] = edited.rotations[a:b + 1, sel].to(R.dtype)
            out = type(truth)(sk, R, hidden.translations, fps=truth.fps)
            P_e = out.positions().numpy() * sk.unit
            P_i = hidden.positions().numpy() * sk.unit
            r = res[pname]
            r["edit_cm"].append(100 * float(np.linalg.norm(P_e[a:b + 1, moved] - P_t[a:b + 1, moved], axis=-1).mean()))
            r["interp_cm"].append(100 * float(np.linalg.norm(P_i[a:b + 1, moved] - P_t[a:b + 1, moved], axis=-1).mean()))
            edges = [a, b + 1]
            r["edit_jump"].append(edge_jump(P_e[:, moved], edges, truth.fps))
            r["interp_jump"].append(edge_jump(P_i[:, moved], edges, truth.fps))
            r["truth_jump"].append(edge_jump(P_t[:, moved], edges, truth.fps))
            r["edit_near"].append(near_jump(P_e[:, moved], edges, truth.fps))
            r["truth_near"].append(near_jump(P_t[:, moved], edges, truth.fps))
            # how much the re-synthesised part moves: its joints' mean speed over the hidden frames (m/s)
            r["edit_speed"].append(part_speed(P_e[:, moved], a, b, truth.fps))
            r["truth_speed"].append(part_speed(P_t[:, moved], a, b, truth.fps))
        print(f"{f.stem}: done ({time.perf_counter() - t0:.0f} s)")
    rng = np.random.default_rng(0)
    lines = [f"Bandai-Namco dataset-2 take {args.take}, {len(files) - len(skipped)} clips ({args.per_content} per content; {len(skipped)} "
             f"shorter than the range skipped), native skeleton; parts hidden over frames {a}-{b} "
             f"at 30 fps; {args.ckpt}, {args.post}, {args.steps} steps.", "",
             "| part | edit error (cm) | interp error (cm) | reduction [95% CI] | edge jump edit / truth | interp / truth "
             "| largest jump within 8 frames of the edges, edit / truth | speed edit / truth |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    summary: dict = {"clips": [f.stem for f in files if f.stem not in skipped], "skipped": skipped, "per_clip": res}
    for pname, r in res.items():
        e, i = np.array(r["edit_cm"]), np.array(r["interp_cm"])
        n = len(e)
        if n == 0:  # --limit 0: the text cases alone
            continue
        d = rng.integers(0, n, (args.boots, n))
        red = 1 - e[d].mean(1) / i[d].mean(1)
        lo, hi = np.percentile(red, [2.5, 97.5])
        jr = np.mean(r["edit_jump"]) / np.mean(r["truth_jump"])
        ji = np.mean(r["interp_jump"]) / np.mean(r["truth_jump"])
        jn = np.mean(r["edit_near"]) / np.mean(r["truth_near"])
        sp = np.mean(r["edit_speed"]) / np.mean(r["truth_speed"])
        summary[pname] = {"edit_cm": float(e.mean()), "interp_cm": float(i.mean()),
                          "reduction": float(1 - e.mean() / i.mean()), "reduction_ci": [float(lo), float(hi)],
                          "jump_ratio": float(jr), "interp_jump_ratio": float(ji), "near_jump_ratio": float(jn), "speed_ratio": float(sp)}
        lines.append(f"| {pname} | {e.mean():.2f} | {i.mean():.2f} | {1 - e.mean() / i.mean():+.0%} [{lo:+.0%}, {hi:+.0%}] "
                     f"| {jr:.2f} | {ji:.2f} | {jn:.2f} | {sp:.2f} |")
    if args.text_case:
        from mofusion.data.sources.bandai import sentence
        from mofusion.evaluation import recognition as R
        from mofusion.evaluation.text2motion import bandai_labelled_clips
        from mofusion.motion.features import resample
        from mofusion.skeleton.retarget import RetargetPlan, retarget

        ev, canon = bandai_labelled_clips("bandai_evaluator")
        rec = R.train_classifier(ev["train"], canon, R.ClassifierConfig())
        lines += ["", f"With text (the part over every frame but the first and last {MARGIN}, take {args.take}, {args.steps} "
                  f"steps): how often the shared classifier (content, whole clip) says the prompt's content, edited "
                  "against unedited; the prompt is "
                  "the training sentence of the new content in the clip's own style.",
                  "", "| guidance | clips | part | prompt's content | edited | unedited | difference [95% CI] |",
                  "| --- | --- | --- | --- | --- | --- | --- |"]
        summary["text"] = {}

        def says(mot) -> str:  # the classifier's content for a clip on its own skeleton (canonical, 30 fps)
            plan = RetargetPlan.fit(mot.skeleton, [mot])
            return rec([resample(retarget(mot, plan), 30.0).positions().numpy()])[1][0]

        # each case's clips, read and classified unedited once for every guidance scale
        cases = []
        for base, part, want in (TEXT_CASES if args.cases is None else parse_cases(args.cases)):
            files_ = sorted((root / "dataset-2" / "data").glob(f"dataset-2_{base}_*_{args.take}.bvh"))
            if not files_:
                raise SystemExit(f"text case {base!r}: no dataset-2 clip of take {args.take} under {root}")
            clips = [(f, load_bvh(f)) for f in files_]
            cases.append((base, part, want, [f for f, _ in clips], [m for _, m in clips],
                          [float(says(m) == want) for _, m in clips]))
        # the measure's ceiling: each clip with the part's local rotations of the real clip of the prompt's content
        # (same style, same take) pasted over the same frames, both cropped to the shorter; what a perfect
        # edit of the part alone could reach, the rest of the body left as it was
        lines_t = ["", "The ceiling: the part's real motion of the prompt's content (same style and take) transplanted "
                   "onto each clip over the same frames, cropped to the shorter clip.", "",
                   "| case | clips | prompt's content, transplanted | unedited |", "| --- | --- | --- | --- |"]
        summary["text_transplant"] = {}
        for base, part, want, clips, motions, hits_u in cases:
            hits_t = []
            for f, mot in zip(clips, motions):
                donor = root / "dataset-2" / "data" / f"dataset-2_{want}_{f.stem.split('_')[2]}_{args.take}.bvh"
                if not donor.is_file():
                    continue
                d = load_bvh(donor)
                n = min(mot.num_frames, d.num_frames)
                sel, _ = select_joints(mot.skeleton, [part])
                Rm = mot.rotations[:n].clone()
                Rm[MARGIN: n - MARGIN, sel] = d.rotations[MARGIN: n - MARGIN, sel].to(Rm.dtype)
                hits_t.append(float(says(type(mot)(mot.skeleton, Rm, mot.translations[:n].clone(), fps=mot.fps)) == want))
            if hits_t:
                summary["text_transplant"][f"{base} -> {want}"] = {"transplanted": float(np.mean(hits_t)), "hits": hits_t}
                lines_t.append(f"| {base} -> {want} | {len(hits_t)} | {np.mean(hits_t):.0%} | {np.mean(hits_u):.0%} |")
        by_w: dict[float, dict[str, np.ndarray]] = {}  # per scale, the pooled and named hits of the edited clips
        for w in [float(v) for v in str(EDIT_GUIDANCE if args.guidance is None else args.guidance).split(",") if v.strip()]:
            # the pooled hits per row label: every case, then each named group
            pools: dict[str, tuple[list, list]] = {"all": ([], [])} | {f"named: {k}": ([], []) for k in NAMED}
            for base, part, want, clips, motions, hits_u in cases:
                hits_e = []
                for f, m in zip(clips, motions):
                    prompt = sentence(want, f.stem.split("_")[2])  # the clip's own style
                    sel, _ = select_joints(m.skeleton, [part])
                    # the arm over the whole clip but its first and last MARGIN frames (these contents' clips
                    # are 1.3-9 s; the kept ends anchor the edit), the classifier over the whole clip
                    span = range(MARGIN, m.num_frames - MARGIN)
                    # w = 0: the same edit without the prompt (what re-synthesis alone does to the content)
                    ed = edit_motion(module, m, sel, False, span, text=prompt if w > 0 else None,
                                     guidance=w if w > 0 else 1.0, steps=args.steps, postprocessor=args.post)
                    hits_e.append(float(says(ed) == want))
                he, hu = np.array(hits_e), np.array(hits_u)
                for label, (e_, u_) in pools.items():
                    if label == "all" or (base, part, want) in NAMED[label.removeprefix("named: ")]:
                        e_ += hits_e
                        u_ += hits_u
                lo, hi = _paired_ci(he, hu, rng, args.boots)
                key = f"w={w:g}: {base} -> {want}"
                summary["text"][key] = {"part": part, "clips": [f.stem for f in clips], "edited": float(he.mean()),
                                        "unedited": float(hu.mean()), "diff_ci": [lo, hi], "hits_edited": hits_e,
                                        "hits_unedited": hits_u}
                lines.append(f"| {w:g} | {base} ({len(clips)}) | {part} | {want} | {he.mean():.0%} | {hu.mean():.0%} "
                             f"| {he.mean() - hu.mean():+.0%} [{lo:+.0%}, {hi:+.0%}] |")
                print(f"text {key}: {he.mean():.0%} edited, {hu.mean():.0%} unedited ({time.perf_counter() - t0:.0f} s)")
            by_w[w] = {label: np.array(e_) for label, (e_, _) in pools.items()}
            for label, (e_, u_) in pools.items():
                he, hu = np.array(e_), np.array(u_)
                if not len(he):
                    continue
                lo, hi = _paired_ci(he, hu, rng, args.boots)
                summary["text"][f"w={w:g}: {label}"] = {"edited": float(he.mean()), "unedited": float(hu.mean()),
                                                        "diff_ci": [lo, hi]}
                lines.append(f"| {w:g} | {label} ({len(he)}) | | | {he.mean():.0%} | {hu.mean():.0%} | "
                             f"{he.mean() - hu.mean():+.0%} [{lo:+.0%}, {hi:+.0%}] |")
        lines += lines_t
        # the prompt's own effect: each scale's edits against the same edits without the prompt (w = 0), paired
        # by clip, so what re-synthesis alone does to the content cancels
        if 0.0 in by_w and len(by_w) > 1:
            lines += ["", "The prompt's own effect: how often the classifier says the prompt's content in the edits with "
                      "the prompt, against the same edits at w = 0 (the prompt ignored), paired by clip.", "",
                      "| guidance | clips | with the prompt | w = 0 | difference [95% CI] |", "| --- | --- | --- | --- | --- |"]
            for w, hits in by_w.items():
                if w == 0.0:
                    continue
                for label, he in hits.items():
                    h0 = by_w[0.0][label]
                    if not len(he):
                        continue
                    lo, hi = _paired_ci(he, h0, rng, args.boots)
                    summary["text"][f"w={w:g} minus w=0: {label}"] = {"with_prompt": float(he.mean()),
                                                                      "w0": float(h0.mean()), "diff_ci": [lo, hi]}
                    lines.append(f"| {w:g} | {label} ({len(he)}) | {he.mean():.0%} | {h0.mean():.0%} | "
                                 f"{he.mean() - h0.mean():+.0%} [{lo:+.0%}, {hi:+.0%}] |")
    summary["seconds"] = time.perf_counter() - t0
    table = "\n".join(lines)
    print(table)
    out = write_table_and_json(args.out, table, summary)
    print(f"table: {out} ({summary['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
