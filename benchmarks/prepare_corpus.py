"""Read, retarget and encode the whole shared Bandai-Namco corpus; print wall time and fps.

Target: under 30 s on 2 cores for 98,589 frames, with a progress bar.
The retargeting plan is fitted once on a sample of clips (one skeleton per
dataset), then every clip is retargeted and encoded in 2 worker processes.

Usage: python benchmarks/prepare_corpus.py [--data ../shared/data] [--workers 2]
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import torch
from tqdm import tqdm

_PLAN = None


def _init(plan):
    global _PLAN
    torch.set_num_threads(1)
    _PLAN = plan


def _work(path: str):
    from mofusion.motion import encode
    from mofusion.formats.bvh_motion import load_bvh
    from mofusion.skeleton.retarget import retarget

    m = load_bvh(path)
    x = encode(retarget(m, _PLAN))
    return x.shape[0]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[2] / "shared" / "data"))
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    from mofusion.formats.bvh_motion import load_bvh
    from mofusion.skeleton.retarget import RetargetPlan

    files = sorted(str(p) for p in Path(args.data).glob("bandai-namco/*/data/*.bvh"))
    if not files:
        raise SystemExit(f"no Bandai-Namco BVH files under {args.data}")
    t0 = time.perf_counter()
    sample = [load_bvh(f) for f in files[::40]]
    plan = RetargetPlan.fit(sample[0].skeleton, sample)
    t_fit = time.perf_counter() - t0
    frames = 0
    with ProcessPoolExecutor(args.workers, initializer=_init, initargs=(plan,)) as ex:
        for n in tqdm(ex.map(_work, files, chunksize=8), total=len(files), desc="prepare bandai", unit="clip"):
            frames += n
    wall = time.perf_counter() - t0
    print(plan.summary()[:200])
    print(f"clips={len(files)} frames={frames} wall={wall:.1f} s (plan fit {t_fit:.1f} s) "
          f"-> {frames / wall:.0f} frames/s (target: < 30 s)")


if __name__ == "__main__":
    main()
