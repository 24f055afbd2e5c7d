"""Does pretraining learn real motion? Tiny preset, shared Bandai-Namco training split, a wall-clock budget.

Trains ``mofusion pretrain data=bandai model=tiny`` (canonical skeleton, 12.5 fps) for
``--minutes`` on this machine, then scores the EMA model on a fixed validation set
of (window, t, noise) triples, t spread evenly over 1..T, against two references:

* the posterior-mean reference ``sqrt(ab_t) x_t``: what a model that learned only the
  feature statistics returns (its loss is about ``1 - ab_t``);
* the per-feature mean (0 in normalised units).

Target: the model's loss at most 0.8x the posterior-mean reference's. Prints the
overall figures and the loss against t (10 bins), and writes ``loss_vs_t.png``.

Usage: python benchmarks/learning.py [--minutes 20] [--out runs/learning_bandai] [--ckpt CKPT]
(``--ckpt`` scores an existing checkpoint without training.)
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch


def score(module, dm, batches: int = 16, seed: int = 1234):
    from mofusion.data.datamodule import WindowBatches
    from mofusion.stages.common import masked_mse, step_generator

    cfg = dm.cfg
    ds = WindowBatches(dm.pools["val"], cfg, dm.normalizer, dm.skeleton_id, "val", 0, length=batches)
    sched, net = module.schedule, module.eval_denoiser().eval()
    T = sched.T
    rows = []
    with torch.no_grad():
        for k in range(batches):
            b = ds[k]
            x0 = b.features
            B = x0.shape[0]
            t = 1 + (torch.arange(B) * T // B + 13 * k) % T
            g = step_generator(seed, k, 0)
            noise = torch.randn(x0.shape, generator=g)
            x_t = sched.q_sample(x0, t, noise)
            pred = net(x_t, t, b.mask, None)
            ref = sched.alpha_bar[t].float().sqrt()[:, None, None] * x_t
            for name, p in (("model", pred), ("posterior_mean", ref), ("feature_mean", torch.zeros_like(x0))):
                for i, v in enumerate(masked_mse(p, x0, b.mask).tolist()):
                    rows.append((name, int(t[i]), v))
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=20.0)
    ap.add_argument("--out", default="runs/learning_bandai")
    ap.add_argument("--ckpt", default=None)
    ap.add_argument("--step-seconds", type=float, default=0.3, help="expected s/step, sets the LR anneal length")
    args = ap.parse_args()
    from mofusion.data.datamodule import MotionDataModule
    from mofusion.run.config import compose
    from mofusion.run.pretrain import run_pretrain
    from mofusion.stages.checkpoint import load_stage

    out = Path(args.out)
    m = int(args.minutes)
    s = int(round((args.minutes - m) * 60))
    steps = int(args.minutes * 60 / args.step_seconds)
    cfg = compose(["data=bandai", "model=tiny", f"trainer.max_time=00:00:{m:02d}:{s:02d}", "trainer.max_steps=10000000",
                   f"optim.total_steps={steps}", "trainer.val_check_interval=500", "logger=csv",
                   f"run.out_dir={out.parent}", f"run.name={out.name}", "run.num_samples=2",
                   *(["run.resume=last"] if (out / "checkpoints" / "last.ckpt").exists() and not args.ckpt else [])])
    t0 = time.perf_counter()
    if args.ckpt:
        ckpt = args.ckpt
    else:
        run_pretrain(cfg)
        ckpt = str(out / "checkpoints" / "last.ckpt")
    wall = time.perf_counter() - t0
    module = load_stage(ckpt, expect="pretrain")
    step = int(torch.load(ckpt, map_location="cpu", weights_only=False, mmap=True)["global_step"])
    dm = MotionDataModule(cfg.data)
    dm.load_state_dict({"normalizer": module.normalizer.state_dict()})  # the checkpoint's statistics
    dm.setup("fit")
    rows = score(module, dm)
    by = {}
    for name, t, v in rows:
        by.setdefault(name, []).append((t, v))
    mean = {k: float(np.mean([v for _, v in r])) for k, r in by.items()}
    print(f"trained {step} steps in {wall / 60:.1f} min on {torch.get_num_threads()} threads ({ckpt})")
    print(f"validation x0 loss, {len(by['model'])} (window, t, noise) triples, t spread over 1..{module.schedule.T}:")
    for k in ("model", "posterior_mean", "feature_mean"):
        print(f"  {k:15s} {mean[k]:.4f}")
    ratio = mean["model"] / mean["posterior_mean"]
    print(f"model / posterior-mean reference: {ratio:.3f} (target <= 0.8)")
    edges = np.linspace(0, module.schedule.T, 11)
    print("loss against t:  t-bin      model   post-mean   feat-mean")
    curve = {k: [] for k in by}
    for lo, hi in zip(edges[:-1], edges[1:]):
        vals = {k: np.mean([v for t, v in r if lo < t <= hi]) for k, r in by.items()}
        for k in by:
            curve[k].append(vals[k])
        print(f"               {int(lo) + 1:3d}-{int(hi):3d}   {vals['model']:.4f}   {vals['posterior_mean']:.4f}"
              f"      {vals['feature_mean']:.4f}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    mids = (edges[:-1] + edges[1:]) / 2
    fig, ax = plt.subplots(figsize=(6, 4), dpi=110)
    for k, c in curve.items():
        ax.plot(mids, c, "o-", label=k)
    ax.set_xlabel("diffusion step t")
    ax.set_ylabel("x0 loss (normalised)")
    ax.set_title(f"tiny preset, Bandai-Namco val, {step} steps")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(out / "loss_vs_t.png")
    print(f"plot: {out / 'loss_vs_t.png'}")


if __name__ == "__main__":
    main()
