"""Exponential moving average of a module's weights."""

from __future__ import annotations

import copy

import torch
from torch import nn


class EMA(nn.Module):
    """Exponential moving average of a module's parameters (buffers are copied).

    The decay warms up as ``min(decay, (1 + n) / (10 + n))`` after n updates, so a short
    run's average is not dominated by its first, untrained weights.
    """

    def __init__(self, module: nn.Module, decay: float):
        super().__init__()
        self.decay = float(decay)
        self.module = copy.deepcopy(module)
        self.module.requires_grad_(False)
        self.module.eval()
        self.register_buffer("updates", torch.zeros((), dtype=torch.long))

    @torch.no_grad()
    def update(self, module: nn.Module) -> None:
        n = int(self.updates)
        decay = min(self.decay, (1 + n) / (10 + n))
        self.updates += 1
        for e, p in zip(self.module.parameters(), module.parameters()):
            e.lerp_(p.detach().to(e.dtype), 1.0 - decay)
        for e, b in zip(self.module.buffers(), module.buffers()):
            e.copy_(b)

    def train(self, mode: bool = True):
        super().train(mode)
        self.module.eval()  # always in eval mode
        return self
