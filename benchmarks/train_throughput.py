"""Training throughput and model FLOP utilisation (MFU) of the denoiser presets.

A step is forward + backward + fused AdamW on a batch of 32 windows of 256 frames
(D from the canonical feature spec), unconditioned as in pretraining batches without
text. Its FLOPs are fixed as ``6 x parameters x tokens + 12 x layers x width x N x tokens``
(N = 256, tokens = 32 x 256), counting only the parameters a step runs: the
cross-attention and condition projection (about 25 % of ``small``) are skipped
without conditions, so they are left out rather than credited.
MFU divides the achieved rate by the best of five 4096 x 4096 matmuls in the same
dtype, measured in the same run. fp32, and bf16 autocast (AMX on this CPU).

Targets: ``small`` on CPU at least 50 % MFU in fp32 and 25 % in bf16; on a GPU, ``paper`` in bf16 at least 40 %.

Usage: python benchmarks/train_throughput.py [--presets tiny,small] [--steps 3] [--device cpu]
"""

from __future__ import annotations

import argparse
import time

import torch


def matmul_peak(dtype, device, n: int = 4096, reps: int = 5) -> float:
    a = torch.randn(n, n, device=device, dtype=dtype)
    b = torch.randn(n, n, device=device, dtype=dtype)
    (a @ b).sum().item()
    best = float("inf")
    for _ in range(reps):
        if device.type == "cuda":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        c = a @ b
        if device.type == "cuda":
            torch.cuda.synchronize()
        else:
            c.sum().item()
        best = min(best, time.perf_counter() - t0)
    return 2 * n**3 / best


def step_rate(preset_name: str, precision: str, device, steps: int, B: int = 32, N: int = 256):
    from mofusion.motion.features import FeatureSpec
    from mofusion.nn import Denoiser, preset

    D = FeatureSpec(22).dim
    cfg = preset(preset_name)
    torch.manual_seed(0)
    model = Denoiser(cfg, D).to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4, fused=True)
    x = torch.randn(B, N, D, device=device)
    t = torch.randint(1, cfg.num_steps + 1, (B,), device=device)
    mask = torch.ones(B, N, dtype=torch.bool, device=device)

    def one():
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=precision == "bf16"):
            loss = (model(x, t, mask).float() - x).pow(2).mean()
        loss.backward()
        opt.step()
        opt.zero_grad(set_to_none=True)
        if device.type == "cuda":
            torch.cuda.synchronize()

    one()
    one()
    t0 = time.perf_counter()
    for _ in range(steps):
        one()
    dt = (time.perf_counter() - t0) / steps
    P = sum(p.numel() for n, p in model.named_parameters() if not any(k in n for k in (".cross.", ".norm2.", "cond_proj")))
    tokens = B * N
    flops = 6 * P * tokens + 12 * cfg.layers * cfg.width * N * tokens
    return P, tokens / dt, flops / dt, dt


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--presets", default=None, help="comma list (default: tiny,small on CPU; small,paper on GPU)")
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    args = ap.parse_args()
    device = torch.device(args.device)
    presets = (args.presets or ("small,paper" if device.type == "cuda" else "tiny,small")).split(",")
    print(f"device: {device} ({torch.get_num_threads()} threads)" if device.type == "cpu"
          else f"device: {torch.cuda.get_device_name(device)}")
    peaks = {p: matmul_peak(torch.float32 if p == "fp32" else torch.bfloat16, device) for p in ("fp32", "bf16")}
    for p, v in peaks.items():
        print(f"peak {p} (best of 5 4096^3 matmuls): {v / 1e12:.3f} TFLOP/s")
    print("params: those a step runs (cross-attention excluded)")
    print(f"{'preset':8s} {'params':>8s} {'prec':5s} {'s/step':>8s} {'tokens/s':>10s} {'TFLOP/s':>8s} {'MFU':>6s}")
    for name in presets:
        for prec in ("fp32", "bf16"):
            P, tps, fps, dt = step_rate(name, prec, device, args.steps)
            print(f"{name:8s} {P / 1e6:7.1f}M {prec:5s} {dt:8.3f} {tps:10.0f} {fps / 1e12:8.3f} {fps / peaks[prec]:6.1%}")


if __name__ == "__main__":
    main()
