"""Linear resampling of joint tracks along time, shared by the text protocols (TEMOS, recognition)."""

from __future__ import annotations

import numpy as np


def upsample(x: np.ndarray, fps_in: float, fps_out: float) -> np.ndarray:
    """Linear resampling along time of (L, J, 3); frames run while inside the input's span."""
    L = x.shape[0]
    M = int(np.floor((L - 1) / fps_in * fps_out + 1e-9)) + 1
    t = np.arange(M) * fps_in / fps_out
    i0 = np.clip(np.floor(t).astype(int), 0, L - 1)
    i1 = np.clip(i0 + 1, 0, L - 1)
    a = (t - i0)[:, None, None]
    return x[i0] * (1 - a) + x[i1] * a


def resample_frames(x: np.ndarray, M: int) -> np.ndarray:
    """Linear resampling of (L, J, 3) to M frames spanning the same duration."""
    L = x.shape[0]
    t = np.linspace(0, L - 1, M)
    i0 = np.floor(t).astype(int)
    i1 = np.minimum(i0 + 1, L - 1)
    a = (t - i0)[:, None, None]
    return x[i0] * (1 - a) + x[i1] * a
