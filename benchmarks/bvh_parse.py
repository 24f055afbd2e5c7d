"""Race our BVH reader against bvhio on every shared BVH file.

Prints frames per second for both sides and the ratio:
1. parsing: ``read_bvh`` against ``bvhio.readAsBvh`` (target >= 5x);
2. file to world joint positions for every frame: ``read_bvh`` + batched FK
   against ``bvhio.readAsHierarchy`` + ``loadPose`` per frame (target >= 20x).

Usage: python benchmarks/bvh_parse.py [--data ../shared/data] [--limit N]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[2] / "shared" / "data"))
    ap.add_argument("--limit", type=int, default=0, help="files for the slow bvhio FK side (0 = all)")
    args = ap.parse_args()
    import bvhio

    from mofusion.formats.bvh import read_bvh
    from mofusion.formats.bvh_motion import motion_from_bvh

    torch.set_num_threads(2)
    files = sorted(Path(args.data).glob("bandai-namco/*/data/*.bvh")) + sorted(Path(args.data).glob("cmu-xia/**/*.bvh"))
    if not files:
        raise SystemExit(f"no BVH files under {args.data}")
    t = time.perf_counter()
    frames = sum(read_bvh(f).num_frames for f in files)
    ours = time.perf_counter() - t
    t = time.perf_counter()
    theirs_frames = sum(bvhio.readAsBvh(str(f)).FrameCount for f in files)
    theirs = time.perf_counter() - t
    assert theirs_frames == frames
    print(f"parse   files={len(files)} frames={frames}")
    print(f"  mofusion {frames / ours:12.0f} frames/s ({ours:.2f} s)")
    print(f"  bvhio    {frames / theirs:12.0f} frames/s ({theirs:.2f} s)")
    print(f"  ratio    {theirs / ours:.1f}x (target >= 5x)")

    fk_files = files if not args.limit else files[:: max(1, len(files) // args.limit)][: args.limit]
    t = time.perf_counter()
    n_ours = 0
    for f in fk_files:
        P = motion_from_bvh(read_bvh(f), collapse_root=False, dtype=torch.float32).positions()
        n_ours += P.shape[0]
    ours = time.perf_counter() - t
    t = time.perf_counter()
    n_theirs = 0
    for f in fk_files:
        root = bvhio.readAsHierarchy(str(f))
        layout = root.layout()
        for k in range(len(root.Keyframes)):
            root.loadPose(k)
            _ = [j.PositionWorld for j, _, _ in layout]
            n_theirs += 1
    theirs = time.perf_counter() - t
    print(f"file->world positions   files={len(fk_files)} frames={n_ours}")
    print(f"  mofusion {n_ours / ours:12.0f} frames/s ({ours:.2f} s)")
    print(f"  bvhio    {n_theirs / theirs:12.0f} frames/s ({theirs:.2f} s)")
    print(f"  ratio    {(n_ours / ours) / (n_theirs / theirs):.1f}x (target >= 20x)")


if __name__ == "__main__":
    main()
