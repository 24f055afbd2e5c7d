"""precision=auto follows what the hardware is fast at, and says why."""

from __future__ import annotations

import torch

from mofusion.run.config import compose
from mofusion.run.trainer import resolve_precision
from mofusion.utils import hardware


def _fresh(monkeypatch, **cpu):
    hardware.bf16_is_fast.cache_clear()
    for name, value in cpu.items():
        if value is None:
            monkeypatch.delattr(torch.cpu, name, raising=False)
        else:
            monkeypatch.setattr(torch.cpu, name, lambda v=value: v, raising=False)


def test_auto_precision_on_cpu(monkeypatch):
    t = compose(["trainer=cpu"]).trainer
    assert t.precision == "auto"
    _fresh(monkeypatch, _is_amx_tile_supported=True, _is_avx512_bf16_supported=False)
    assert resolve_precision(t) == ("bf16-mixed", "auto: CPU with AMX bf16 units")
    _fresh(monkeypatch, _is_amx_tile_supported=False, _is_avx512_bf16_supported=True)
    assert resolve_precision(t)[0] == "bf16-mixed" and "AVX512-BF16" in resolve_precision(t)[1]
    _fresh(monkeypatch, _is_amx_tile_supported=False, _is_avx512_bf16_supported=False)
    assert resolve_precision(t) == ("32-true", "auto: CPU without AMX or AVX512-BF16 (bf16 would be emulated, slower "
                                               "than fp32)")
    # the private torch functions missing: a matmul probe decides, and says so
    _fresh(monkeypatch, _is_amx_tile_supported=None, _is_avx512_bf16_supported=None)
    monkeypatch.setattr(hardware, "_matmul_seconds", lambda dtype, **k: 1.0 if dtype == torch.float32 else 4.0)
    assert resolve_precision(t) == ("32-true", "auto: CPU matmul probe: bf16 0.25x the speed of fp32")
    hardware.bf16_is_fast.cache_clear()
    monkeypatch.setattr(hardware, "_matmul_seconds", lambda dtype, **k: 1.0 if dtype == torch.float32 else 0.25)
    assert resolve_precision(t)[0] == "bf16-mixed"
    hardware.bf16_is_fast.cache_clear()
    # anything but auto is used as given
    assert resolve_precision(compose(["trainer.precision=32-true"]).trainer) == ("32-true", "as configured (trainer.precision)")
