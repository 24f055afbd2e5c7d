"""Zero-shot body-part editing on the shared Bandai-Namco test take, on its native skeleton.

**Reconstruction.** On each test clip a part (the left arm; the legs) is hidden over frames 30-90 (30 fps)
and re-synthesised by a pretraining checkpoint (`mofusion edit`'s path: retargeting, per-feature
in-painting, inverse retargeting). The model's input is the clip with the hidden part already replaced by
the baseline, so nothing of the hidden truth reaches it. The baseline slerps the part's local rotations
across the hidden frames. Metrics: the part's joint-position error against the truth over the hidden
frames (cm; every joint the part moves), and the velocity jump at the two edges of the range (the change
of joint velocity across the edge frame, m/s) against the truth's own jump there.

**With text** (``--text-case``): the walks of the test take (one per style) get their left arm edited
over frames 30-150 with "a person waves the left hand"; the shared recognition classifier
(`mofusion.evaluation.recognition`, the text benchmark's evaluator) scores how often it recognises the
prompt's content in the edited clips against the unedited ones.

Usage: python benchmarks/edit.py --ckpt PRETRAIN_CKPT [--limit 10] [--steps 50] [--text-case] [--out outputs/edit.md]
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


def edge_jump(P: np.ndarray, edges: list[int], fps: float) -> float:
    """Mean over ``edges`` and joints of |v(e) - v(e - 1)| with v(f) = (P[f] - P[f - 1]) fps (m/s)."""
    out = []
    for e in edges:
        v1, v0 = (P[e] - P[e - 1]) * fps, (P[e - 1] - P[e - 2]) * fps
        out.append(np.linalg.norm(v1 - v0, axis=-1).mean())
    return float(np.mean(out))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", required=True, help="a pretraining checkpoint")
    ap.add_argument("--limit", type=int, default=10)
    ap.add_argument("--frames", default="30-90", help="the hidden range (30 fps frames, inclusive)")
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--post", default="delta", choices=["vanilla", "repaint", "delta"])
    ap.add_argument("--text-case", action="store_true", help="also the text-guided case (needs the evaluator)")
    ap.add_argument("--guidance", type=float, default=2.5)
    ap.add_argument("--boots", type=int, default=1000)
    ap.add_argument("--root", default=None)
    ap.add_argument("--out", default="outputs/edit.md")
    args = ap.parse_args(argv)
    from mofusion.data.source import default_data_root
    from mofusion.formats.bvh_motion import load_bvh
    from mofusion.run.edit import edit_motion
    from mofusion.stages.checkpoint import load_stage
    from mofusion.tasks.edit import select_joints
    from mofusion.utils.io import write_table_and_json

    root = Path(args.root) if args.root else default_data_root() / "bandai-namco"
    # one clip per content, the style turning with it (the take's 70 files sorted are content-major: 7 styles
    # each), so every kind of motion is in the set; clips too short for the range are skipped and counted
    every = sorted((root / "dataset-2" / "data").glob("*_006.bvh"))
    files = [every[k * 7 + k % 7] for k in range(len(every) // 7)][: args.limit]
    module = load_stage(args.ckpt, expect="pretrain", hint="zero-shot editing uses a pretraining checkpoint")
    a, b = (int(v) for v in args.frames.split("-"))
    t0 = time.perf_counter()
    parts = {"left arm": ["left_arm"], "legs": ["left_leg", "right_leg"]}
    skipped: list[str] = []
    res: dict = {p: {"edit_cm": [], "interp_cm": [], "edit_jump": [], "truth_jump": [], "interp_jump": []} for p in parts}
    for f in files:
        truth = load_bvh(f)
        if truth.num_frames < b + 3:
            skipped.append(f.stem)
            continue
        sk = truth.skeleton
        P_t = truth.positions().numpy() * sk.unit
        for pname, names in parts.items():
            sel, _ = select_joints(sk, names)
            moved = sorted({k for j in sel for k in sk.subtree(j)})
            hidden = slerp_part(truth, sel, a, b)
            edited = edit_motion(module, hidden, sel, False, range(a, b + 1), steps=args.steps,
                                 postprocessor=args.post, reference=hidden)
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
        print(f"{f.stem}: done ({time.perf_counter() - t0:.0f} s)")
    rng = np.random.default_rng(0)
    lines = [f"Bandai-Namco dataset-2 take 006, {len(files) - len(skipped)} clips (one per content; {len(skipped)} "
             f"shorter than the range skipped), native skeleton; parts hidden over frames {a}-{b} "
             f"at 30 fps; {args.ckpt}, {args.post}, {args.steps} steps.", "",
             "| part | edit error (cm) | interp error (cm) | reduction [95% CI] | edge jump edit / truth | interp / truth |",
             "| --- | --- | --- | --- | --- | --- |"]
    summary: dict = {"clips": [f.stem for f in files if f.stem not in skipped], "skipped": skipped, "per_clip": res}
    for pname, r in res.items():
        e, i = np.array(r["edit_cm"]), np.array(r["interp_cm"])
        n = len(e)
        d = rng.integers(0, n, (args.boots, n))
        red = 1 - e[d].mean(1) / i[d].mean(1)
        lo, hi = np.percentile(red, [2.5, 97.5])
        jr = np.mean(r["edit_jump"]) / np.mean(r["truth_jump"])
        ji = np.mean(r["interp_jump"]) / np.mean(r["truth_jump"])
        summary[pname] = {"edit_cm": float(e.mean()), "interp_cm": float(i.mean()),
                          "reduction": float(1 - e.mean() / i.mean()), "reduction_ci": [float(lo), float(hi)],
                          "jump_ratio": float(jr), "interp_jump_ratio": float(ji)}
        lines.append(f"| {pname} | {e.mean():.2f} | {i.mean():.2f} | {1 - e.mean() / i.mean():+.0%} [{lo:+.0%}, {hi:+.0%}] "
                     f"| {jr:.2f} | {ji:.2f} |")
    if args.text_case:
        from mofusion.evaluation import recognition as R
        from mofusion.evaluation.text2motion import bandai_labelled_clips
        from mofusion.motion.features import resample
        from mofusion.skeleton.retarget import RetargetPlan, retarget

        ev, canon = bandai_labelled_clips("bandai_evaluator")
        rec = R.train_classifier(ev["train"], canon, R.ClassifierConfig())
        walks = sorted((root / "dataset-2" / "data").glob("dataset-2_walk_*_006.bvh"))
        prompt, want = "a person waves the left hand", "wave-left-hand"
        hits_e, hits_u = [], []
        for f in walks:
            m = load_bvh(f)
            sel, _ = select_joints(m.skeleton, ["left_arm"])
            hi_ = min(150, m.num_frames - 2)
            ed = edit_motion(module, m, sel, False, range(30, hi_ + 1), text=prompt, guidance=args.guidance,
                             steps=args.steps, postprocessor=args.post)
            for mot, hits in ((ed, hits_e), (m, hits_u)):
                plan = RetargetPlan.fit(mot.skeleton, [mot])
                c = resample(retarget(mot, plan), 30.0)
                P = c.positions().numpy()[30: hi_ + 1]
                _, content, _ = rec([P])
                hits.append(float(content[0] == want))
        he, hu = np.array(hits_e), np.array(hits_u)
        d = rng.integers(0, len(he), (args.boots, len(he)))
        diff = he[d].mean(1) - hu[d].mean(1)
        lo, hi = np.percentile(diff, [2.5, 97.5])
        summary["text"] = {"prompt": prompt, "clips": [f.stem for f in walks], "edited": float(he.mean()),
                           "unedited": float(hu.mean()), "diff_ci": [float(lo), float(hi)]}
        lines += ["", f"With text ('{prompt}', left arm, frames 30-150, guidance {args.guidance:g}) on the "
                  f"{len(walks)} take-006 walks: the classifier says {want} for {he.mean():.0%} of the edited clips "
                  f"and {hu.mean():.0%} of the unedited ones; difference {he.mean() - hu.mean():+.0%} [{lo:+.0%}, {hi:+.0%}]."]
    summary["seconds"] = time.perf_counter() - t0
    table = "\n".join(lines)
    print(table)
    out = write_table_and_json(args.out, table, summary)
    print(f"table: {out} ({summary['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
