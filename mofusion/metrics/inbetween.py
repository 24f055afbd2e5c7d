"""The LaFAN1 in-betweening metrics (Harvey et al. 2020), as in the benchmark's reference code.

Inputs are global quaternions (w, x, y, z) or global positions of the scored
(transition) frames, (B, N, J, 4) or (B, N, J, 3). Quaternion tracks must be made
continuous on the local rotations before FK (the protocol does it); no hemisphere
canonicalisation is applied here.
"""

from __future__ import annotations

import torch
from torchmetrics import Metric


def _frame_mask(mask: torch.Tensor | None, B: int, N: int, device) -> torch.Tensor:
    if mask is None:
        return torch.ones(B, N, dtype=torch.bool, device=device)
    if mask.shape != (B, N):
        raise ValueError(f"mask must be (B, N) = {(B, N)}, got {tuple(mask.shape)}")
    return mask.bool()


class L2Q(Metric):
    """Mean over sequences and frames of ||q_pred - q_true||_2 over all joints x 4 components.

    ``update(pred_quats, true_quats, mask=None)``: (B, N, J, 4) global quaternions; mask (B, N) bool.
    """

    full_state_update = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.add_state("total", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")

    @staticmethod
    def errors(pred: torch.Tensor, true: torch.Tensor) -> torch.Tensor:
        """Per-frame errors (B, N) float64: what :meth:`update` sums (a sequence's mean is its score)."""
        return (pred.double() - true.double()).flatten(2).norm(dim=-1)

    def update(self, pred: torch.Tensor, true: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        B, N = pred.shape[:2]
        m = _frame_mask(mask, B, N, pred.device)
        err = self.errors(pred, true)
        self.total += err[m].sum()
        self.count += m.sum()

    def compute(self) -> torch.Tensor:
        return (self.total / self.count).float()


class L2P(Metric):
    """Mean over sequences and frames of the L2 norm of normalised global positions' difference.

    ``L2P(mean, std)``: (J*3,) statistics of the training windows (after the same centring and
    facing normalisation); ``update(pred_pos, true_pos, mask=None)``: (B, N, J, 3) positions in the
    statistics' units.
    """

    full_state_update = False

    def __init__(self, mean: torch.Tensor, std: torch.Tensor, **kwargs):
        super().__init__(**kwargs)
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float64).flatten())
        self.register_buffer("std", torch.as_tensor(std, dtype=torch.float64).flatten())
        self.add_state("total", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")

    def errors(self, pred: torch.Tensor, true: torch.Tensor) -> torch.Tensor:
        """Per-frame errors (B, N) float64: what :meth:`update` sums (a sequence's mean is its score)."""
        if pred.shape[2] * 3 != self.mean.numel():
            raise ValueError(f"positions have {pred.shape[2]} joints but the statistics {self.mean.numel()} values")
        p = (pred.double().flatten(2) - self.mean) / self.std
        t = (true.double().flatten(2) - self.mean) / self.std
        return (p - t).norm(dim=-1)

    def update(self, pred: torch.Tensor, true: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        B, N = pred.shape[:2]
        m = _frame_mask(mask, B, N, pred.device)
        err = self.errors(pred, true)
        self.total += err[m].sum()
        self.count += m.sum()

    def compute(self) -> torch.Tensor:
        return (self.total / self.count).float()


def npss_terms(pred: torch.Tensor, true: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(EMD (B, D), weights (B, D)) of NPSS for sequences (B, N, D) of flattened quaternions.

    Power spectrum = (real part of the FFT along time)^2, normalised per sequence and dimension by
    its total, accumulated over frequency; EMD = L1 distance of the two cumulative spectra; the
    weight is the true spectrum's total power.
    """
    fp = torch.fft.fft(pred.double(), dim=1).real.pow(2)
    ft = torch.fft.fft(true.double(), dim=1).real.pow(2)
    tp, tt = fp.sum(1), ft.sum(1)
    cp = torch.cumsum(fp / tp[:, None], 1)
    ct = torch.cumsum(ft / tt[:, None], 1)
    return (cp - ct).abs().sum(1), tt


class NPSS(Metric):
    """Normalised power spectrum similarity: sum(w * emd) / sum(w) over the whole test set.

    ``update(pred_quats, true_quats)``: (B, N, J, 4) global quaternions of the transition frames
    (all sequences of a batch the same length; no mask).
    """

    full_state_update = False

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.add_state("weighted", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("weight", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, pred: torch.Tensor, true: torch.Tensor) -> None:
        emd, w = npss_terms(pred.flatten(2), true.flatten(2))
        self.weighted += (emd * w).sum()
        self.weight += w.sum()

    def compute(self) -> torch.Tensor:
        return (self.weighted / self.weight).float()
