"""Retarget every shared Bandai-Namco and CMU clip as ``mofusion bvh retarget`` does, and measure the
*written files*, read back with bvhio (not our reader), joints matched by name.

Targets (issue 12):

* the file's mean bone-direction error equals the in-memory measurement within 0.1 degree, every clip;
* CMU clips under 3 degrees;
* CMU floor: the retargeted feet's lowest point within 1 cm of the source's floor scaled to the target,
  and the median foot height on contact frames within 1.5 cm of the source's, scaled.

Usage: ``python benchmarks/retarget_files.py [--limit N] [--plan clip|rig]``. ``--plan rig`` fits one
plan per rig over all its clips, as the data pipeline does; ``clip`` (default) one per clip, as the
command does.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.bvh_oracle import bone_errors, foot_floor, plan_bones, world_by_name  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(REPO.parent / "shared" / "data"))
    ap.add_argument("--limit", type=int, default=0, help="clips per dataset (0 = all)")
    ap.add_argument("--plan", choices=("clip", "rig"), default="clip")
    args = ap.parse_args()

    import torch

    from mofusion.run.retarget import retarget_file
    from mofusion.formats.bvh_motion import load_bvh
    from mofusion.skeleton.retarget import RetargetPlan, measure_retarget, retarget

    torch.set_num_threads(2)
    root = Path(args.data)
    sets = {
        "bandai": sorted(root.glob("bandai-namco/dataset-*/data/*.bvh")),
        "cmu": sorted(p for p in root.glob("cmu-xia/**/*.bvh") if "rest_tpose" not in p.name),
    }
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        for name, files in sets.items():
            files = files[: args.limit] if args.limit else files
            if not files:
                print(f"{name}: no files under {root}")
                ok = False
                continue
            t0 = time.perf_counter()
            motions = [load_bvh(f) for f in files]
            rig_plans: dict[str, RetargetPlan] = {}
            if args.plan == "rig":
                by_sig: dict[str, list] = {}
                for m in motions:
                    by_sig.setdefault(m.skeleton.signature(), []).append(m)
                rig_plans = {k: RetargetPlan.fit(v[0].skeleton, v) for k, v in by_sig.items()}
            diffs, file_means, floors, contacts = [], [], [], []
            for f, m in zip(files, motions):
                plan = rig_plans.get(m.skeleton.signature())
                out = Path(tmp) / f"{name}_{f.stem}.bvh"
                res = retarget_file(f, out, source=m, plan=plan)
                plan = res.plan
                mem = measure_retarget(m, plan, retarget(m, plan)).mean_angle
                src_w, out_w = world_by_name(f), world_by_name(out)
                fm = float(np.mean(list(bone_errors(src_w, out_w, plan_bones(plan)).values())))
                file_means.append(fm)
                diffs.append(abs(fm - mem))
                if name == "cmu":
                    feet = [(plan.source.joint_names[plan.mapping[t]], plan.target.joint_names[t])
                            for t in plan.target_feet() if t in plan.mapping]
                    fl = foot_floor(src_w, out_w, feet, m.fps, plan.scale)
                    floors.append(abs(fl["low_target"] - fl["low_source"]))
                    if fl["contact_frames"]:
                        contacts.append(abs(fl["contact_target"] - fl["contact_source"]))
                    print(f"  {f.stem:24s} file {fm:5.2f} deg (memory {mem:5.2f}); lowest foot "
                          f"{fl['low_target'] * 100:6.2f} cm vs source {fl['low_source'] * 100:6.2f} cm; on "
                          f"{fl['contact_frames']} contact frames median {fl['contact_target'] * 100:5.2f} vs "
                          f"{fl['contact_source'] * 100:5.2f} cm")
            dt = time.perf_counter() - t0
            d = float(np.max(diffs))
            print(f"{name}: {len(files)} clips ({args.plan} plans) in {dt:.1f} s; file mean bone-direction error "
                  f"{np.mean(file_means):.3f} deg (worst clip {np.max(file_means):.3f}); |file - memory| max {d:.5f} deg "
                  f"[target <= 0.1: {'PASS' if d <= 0.1 else 'FAIL'}]")
            ok &= d <= 0.1
            if name == "cmu":
                worst = float(np.max(file_means))
                print(f"cmu: worst clip {worst:.3f} deg [target < 3: {'PASS' if worst < 3 else 'FAIL'}]; floor: lowest "
                      f"foot off by at most {np.max(floors) * 100:.2f} cm [<= 1: {'PASS' if np.max(floors) <= 0.01 else 'FAIL'}]"
                      f", contact median off by at most {np.max(contacts) * 100:.2f} cm "
                      f"[<= 1.5: {'PASS' if np.max(contacts) <= 0.015 else 'FAIL'}]")
                ok &= worst < 3 and np.max(floors) <= 0.01 and np.max(contacts) <= 0.015
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
