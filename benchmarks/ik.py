"""IK on the shared Bandai-Namco test take, on its native skeleton: the diffusion prior (in-painted
rotations, then FK-L1 refinement) against the same refinement without the prior, from the rest pose and
from random rotations.

Cases: full positions (every joint, every frame: the paper's case) and sparse targets (pelvis, ankles,
toes, wrists, head, every frame). Metrics: the local rotations' mean geodesic error against the truth
(degrees, bone twist included, over the joints that have a child: a leaf's rotation moves no joint), the target joints' position error (cm), the unconstrained joints' mean
position error (cm); intervals are bootstraps over clips; "reduction" is 1 - prior / baseline.
See mofusion/tasks/ik.py, mofusion/run/ik.py and benchmarks/README.md (IK).

Usage: python benchmarks/ik.py --ckpt PRETRAIN_CKPT [--limit 10] [--seconds 4] [--iters 300] [--steps 50]
       [--out outputs/ik.md]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", required=True, help="a pretraining checkpoint (the prior)")
    ap.add_argument("--limit", type=int, default=10, help="test clips (dataset-2 take 006, one per content)")
    ap.add_argument("--seconds", type=float, default=4.0, help="each clip's first seconds")
    ap.add_argument("--iters", type=int, default=300, help="refinement iterations")
    ap.add_argument("--steps", type=int, default=50, help="in-painting steps")
    ap.add_argument("--boots", type=int, default=1000)
    ap.add_argument("--root", default=None, help="the Bandai-Namco folder (default ../shared/data/bandai-namco)")
    ap.add_argument("--out", default="outputs/ik.md")
    args = ap.parse_args(argv)
    from mofusion.data.source import default_data_root
    from mofusion.formats.bvh_motion import load_bvh
    from mofusion.run.ik import solve
    from mofusion.skeleton.kinematics import forward_kinematics
    from mofusion.skeleton.retarget import RetargetPlan
    from mofusion.stages.checkpoint import load_stage
    from mofusion.tasks.ik import SPARSE, IKTargets, geodesic_deg
    from mofusion.utils.io import write_table_and_json

    root = Path(args.root) if args.root else default_data_root() / "bandai-namco"
    # one clip per content, the style turning with it (the sorted take is content-major, 7 styles each)
    every = sorted((root / "dataset-2" / "data").glob("*_006.bvh"))
    files = [every[k * 7 + k % 7] for k in range(len(every) // 7)][: args.limit]
    if not files:
        raise SystemExit(f"{root}: no dataset-2 take-006 clips")
    module = load_stage(args.ckpt, expect="pretrain", hint="the IK prior is a pretraining checkpoint")
    train_files = sorted((root / "dataset-2" / "data").glob("*_001.bvh"))
    t0 = time.perf_counter()
    per: dict = {}
    for f in files:
        m = load_bvh(f)
        m = m.slice(0, min(m.num_frames, int(round(args.seconds * m.fps)) + 1))
        skel = m.skeleton
        _, P = forward_kinematics(m.rotations, m.translations * skel.unit, skel.parents)
        # the rig's plan fitted on training clips of the same rig (take 001 of every dataset-2 pair: never the
        # test take), which fixes its bones' twists as `mofusion data prepare` does; the rest pose alone cannot
        train = [t_ for t_ in (load_bvh(p_) for p_ in train_files) if t_.skeleton.signature() == skel.signature()]
        plan = RetargetPlan.fit(skel, [t_.slice(0, min(t_.num_frames, 90)) for t_ in train[:8]] or None)
        # the sparse set's canonical joints, on this skeleton through the retargeting map (canonical -> native)
        sparse = sorted({plan.mapping[i] for i, n in enumerate(module.skeleton.joint_names)
                         if n in SPARSE and i in plan.mapping})
        cases = {"full": list(range(skel.num_joints)), "sparse": sparse}
        inner = [j for j in range(skel.num_joints) if skel.children[j]]
        for case, joints in cases.items():
            t = IKTargets(P[:, joints].double(), joints, float(m.fps))
            others = [j for j in range(skel.num_joints) if j not in joints]
            for method in ("prior", "rest", "random"):
                R, r = solve(module, skel, t, method, args.steps, args.iters, plan=plan)
                tr = skel.translations(R.shape[0], dtype=torch.float64)
                tr[:, 0] = r / skel.unit
                _, Q = forward_kinematics(R, tr * skel.unit, skel.parents)
                e = (Q - P).norm(dim=-1)
                row = per.setdefault(case, {}).setdefault(method, {"geodesic": [], "target_cm": [], "target_max_cm": [],
                                                                  "free_cm": []})
                # joints with a child: a leaf's rotation moves no joint, so no position target can recover it
                row["geodesic"].append(float(geodesic_deg(R, m.rotations.double())[:, inner].mean()))
                row["target_cm"].append(100 * float(e[:, joints].mean()))
                row["target_max_cm"].append(100 * float(e[:, joints].max()))
                row["free_cm"].append(100 * float(e[:, others].mean()) if others else float("nan"))
        print(f"{f.stem}: done ({time.perf_counter() - t0:.0f} s)")
    rng = np.random.default_rng(0)
    n = len(files)
    draws = rng.integers(0, n, (args.boots, n))

    def ci(v):
        v = np.asarray(v)
        return float(v.mean()), [float(np.percentile(v[draws].mean(1), q)) for q in (2.5, 97.5)]

    def reduction(a, b):
        a, b = np.asarray(a), np.asarray(b)
        red = 1 - a[draws].mean(1) / b[draws].mean(1)
        return float(1 - a.mean() / b.mean()), [float(np.percentile(red, q)) for q in (2.5, 97.5)]

    lines = [f"Bandai-Namco dataset-2 take 006, {n} clips, first {args.seconds:g} s at 30 fps, native skeleton; "
             f"prior: {args.ckpt} ({args.steps} in-painting steps), refinement {args.iters} Adam iterations.", ""]
    summary: dict = {"clips": [f.stem for f in files], "per_clip": per}
    for case, rows in per.items():
        lines += [f"**{case} targets**", "", "| method | geodesic (deg) | target error mean (cm) | target error max (cm) "
                  "| unconstrained joints (cm) |", "| --- | --- | --- | --- | --- |"]
        for method, r in rows.items():
            g, gc = ci(r["geodesic"])
            fc = ci(r["free_cm"]) if case == "sparse" else (float("nan"), [float("nan")] * 2)
            lines.append(f"| {method} | {g:.1f} [{gc[0]:.1f}, {gc[1]:.1f}] | {np.mean(r['target_cm']):.2f} | "
                         f"{np.max(r['target_max_cm']):.2f} | {fc[0]:.2f} [{fc[1][0]:.2f}, {fc[1][1]:.2f}] |")
        key = "geodesic" if case == "full" else "free_cm"
        for base in ("rest", "random"):
            red, rc = reduction(rows["prior"][key], rows[base][key])
            summary[f"{case}_{key}_reduction_vs_{base}"] = {"value": red, "ci": rc}
            lines.append(f"\n* {case}: prior's {key} {red:+.0%} lower than from {base} [{rc[0]:+.0%}, {rc[1]:+.0%}]")
        lines.append("")
    summary["seconds"] = time.perf_counter() - t0
    table = "\n".join(lines)
    print(table)
    out = write_table_and_json(args.out, table, summary)
    print(f"table: {out} ({summary['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
