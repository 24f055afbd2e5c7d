"""What the hardware is fast at: whether bf16 matrix work beats float32 here.

Some CPUs have AMX or AVX512-BF16 units (bf16 matmuls several times faster than fp32); others have
none, and bf16 there runs about 3x slower than fp32. CUDA devices from Ampere on have bf16. The
answer decides ``trainer.precision=auto`` and in-betweening's ``bf16_sampling`` (None: auto).
"""

from __future__ import annotations

import time
from functools import lru_cache

import torch


@lru_cache(maxsize=None)
def bf16_is_fast(device_type: str) -> tuple[bool, str]:
    """(bf16 is the faster choice on ``device_type`` ("cpu" or "cuda"), the reason in words)."""
    if device_type == "cuda":
        if not torch.cuda.is_available():
            return False, "no CUDA device"
        ok = bool(torch.cuda.is_bf16_supported())
        name = torch.cuda.get_device_name()
        return ok, f"CUDA device {name} {'has' if ok else 'lacks'} bf16"
    amx = getattr(torch.cpu, "_is_amx_tile_supported", None)
    avx = getattr(torch.cpu, "_is_avx512_bf16_supported", None)
    if amx is not None and avx is not None:  # private torch functions: probe where they are missing
        a, b = bool(amx()), bool(avx())
        if a or b:
            return True, f"CPU with {'AMX' if a else 'AVX512-BF16'} bf16 units"
        return False, "CPU without AMX or AVX512-BF16 (bf16 would be emulated, slower than fp32)"
    t32, t16 = _matmul_seconds(torch.float32), _matmul_seconds(torch.bfloat16)
    return t16 < 0.8 * t32, f"CPU matmul probe: bf16 {t32 / t16:.2f}x the speed of fp32"


def _matmul_seconds(dtype: torch.dtype, n: int = 512, reps: int = 5) -> float:
    a = torch.randn(n, n, dtype=dtype)
    b = torch.randn(n, n, dtype=dtype)
    a @ b  # warm-up
    t0 = time.perf_counter()
    for _ in range(reps):
        a @ b
    return (time.perf_counter() - t0) / reps


def accelerator_device_type(accelerator: str) -> str:
    """The device type a Lightning ``accelerator`` setting trains on here."""
    if accelerator in ("gpu", "cuda"):
        return "cuda"
    if accelerator == "auto" and torch.cuda.is_available():
        return "cuda"
    return "cpu"
