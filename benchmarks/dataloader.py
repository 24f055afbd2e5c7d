"""Windows per second from the prepared shared Bandai-Namco corpus, against a training step's demand.

Prints windows/s with 0 and 2 DataLoader workers (batches of 32 windows of
8-512 frames at 12.5 fps, drawn as in training), and the demand of training
steps of the tiny preset on the same batches (the pretraining x0 loss: forward,
backward, fused AdamW; fp32). Target: the loader delivers at least 10x what the
step uses.

Usage: python benchmarks/dataloader.py [--batches 200] [--steps 20] [--cache DIR]
"""

from __future__ import annotations

import argparse
import time

import torch


def _rate(loader, batches: int) -> float:
    it = iter(loader)
    next(it)  # workers started, caches warm
    t0 = time.perf_counter()
    n = 0
    for _ in range(batches):
        b = next(it)
        n += b.batch_size
    return n / (time.perf_counter() - t0)


def _step_rate(dm, steps: int) -> tuple[float, float]:
    from mofusion.diffusion import CosineSchedule
    from mofusion.nn import Denoiser, preset
    from mofusion.stages.common import diffusion_inputs, masked_mse, step_generator

    D = dm.corpora["bandai"].spec.dim
    model = Denoiser(preset("tiny"), D)
    sched = CosineSchedule(200)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4, fused=True)
    ds = dm.train_dataset()
    batches = [ds[k] for k in range(steps + 2)]

    def one(k, b):
        t, _, x_t = diffusion_inputs(sched, b.features, step_generator(0, k, 0))
        loss = masked_mse(model(x_t, t, b.mask), b.features, b.mask).mean()
        loss.backward()
        opt.step()
        opt.zero_grad()

    for k, b in enumerate(batches[:2]):
        one(k, b)
    t0 = time.perf_counter()
    windows = 0
    for k, b in enumerate(batches[2:]):
        one(k, b)
        windows += b.batch_size
    return windows / (time.perf_counter() - t0), model.num_parameters()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batches", type=int, default=200)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--cache", default=None, help="cache dir (default: $MOFUSION_CACHE or ~/.cache/mofusion/prepared)")
    args = ap.parse_args()
    from mofusion.data.config import compose_data
    from mofusion.data.datamodule import MotionDataModule

    over = ["batch_size=32"] + ([f"cache_dir={args.cache}"] if args.cache else [])
    t0 = time.perf_counter()
    dm = MotionDataModule(compose_data("bandai", over))
    dm.setup("fit")
    print(f"prepared/opened the Bandai-Namco cache in {time.perf_counter() - t0:.1f} s")
    print(dm.describe())
    rates = {}
    for workers in (0, 2):
        dm.cfg.num_workers = workers
        rates[workers] = _rate(dm.train_dataloader(), args.batches)
        print(f"loader, {workers} workers: {rates[workers]:,.0f} windows/s")
    demand, params = _step_rate(dm, args.steps)
    print(f"training step (tiny preset, {params / 1e6:.1f}M params, fp32, "
          f"{torch.get_num_threads()} threads): {demand:,.1f} windows/s")
    for workers, r in rates.items():
        print(f"ratio with {workers} workers: {r / demand:,.0f}x the step's demand (target: >= 10x)")


if __name__ == "__main__":
    main()
