"""Sampling wall time, and the sampler's overhead over the bare denoiser forwards.

A batch of 16 clips of 120 frames with the tiny preset (random weights: the cost does
not depend on them), over T = 200 (ancestral), 50 and 20 (respaced) steps. The
overhead is the loop's time beyond the same number of bare forward calls at the
same shapes. Target: at most 5 %.

Usage: python benchmarks/sampling.py [--preset tiny] [--batch 16] [--frames 120]
"""

from __future__ import annotations

import argparse
import time

import torch


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="tiny")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    from mofusion.diffusion import CosineSchedule
    from mofusion.diffusion.samplers import AncestralSampler, RespacedSampler
    from mofusion.motion.features import FeatureSpec
    from mofusion.nn import Denoiser, preset

    D = FeatureSpec(22).dim
    torch.manual_seed(0)
    net = Denoiser(preset(args.preset), D).eval()
    sched = CosineSchedule(200)
    B, N = args.batch, args.frames
    mask = torch.ones(B, N, dtype=torch.bool)

    def model(x, t, c):
        return net(x, t, mask, c)

    x = torch.randn(B, N, D)
    tt = torch.full((B, N), 100)
    print(f"{args.preset}: {net.num_parameters() / 1e6:.1f}M params, batch {B} x {N} frames, "
          f"{torch.get_num_threads()} threads")
    with torch.no_grad():
        model(x, tt, None)
        for steps in (200, 50, 20):
            sampler = AncestralSampler(sched) if steps == 200 else RespacedSampler(sched, steps)
            best_loop = best_bare = float("inf")
            for _ in range(args.repeats):
                g = torch.Generator().manual_seed(0)
                t0 = time.perf_counter()
                sampler.sample(model, (B, N, D), generator=g)
                best_loop = min(best_loop, time.perf_counter() - t0)
                t0 = time.perf_counter()
                for _ in range(steps):
                    model(x, tt, None)
                best_bare = min(best_bare, time.perf_counter() - t0)
            print(f"{steps:3d} steps: {best_loop:6.2f} s sampling, {best_bare:6.2f} s bare forwards, "
                  f"overhead {best_loop / best_bare - 1:+.1%} (target <= 5%)")


if __name__ == "__main__":
    main()
