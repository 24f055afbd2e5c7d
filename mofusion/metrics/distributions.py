"""Distances between sets of feature vectors, shared by the recognition protocol and the dance metrics."""

from __future__ import annotations

import numpy as np


def frechet_distance(a: np.ndarray, b: np.ndarray) -> float:
    """FID between two sets of feature vectors (n, d): ``|mu_a - mu_b|^2 + tr(S_a + S_b - 2 (S_a S_b)^1/2)``.

    The trace of the root is the sum of the square roots of the eigenvalues of ``S_a S_b`` (real and
    non-negative for two covariances), which stays finite where a matrix root of a singular product
    (fewer samples than dimensions, a constant feature) does not."""
    mu_a, mu_b = a.mean(0), b.mean(0)
    sa, sb = np.atleast_2d(np.cov(a, rowvar=False)), np.atleast_2d(np.cov(b, rowvar=False))
    ev = np.linalg.eigvals(sa @ sb)
    tr_root = float(np.sqrt(np.clip(ev.real, 0.0, None)).sum())
    return float(((mu_a - mu_b) ** 2).sum() + np.trace(sa) + np.trace(sb) - 2 * tr_root)


def mean_pairwise_distance(f: np.ndarray) -> float:
    """Mean Euclidean distance over all unordered pairs of rows of ``f`` (n, d), n >= 2 (nan below)."""
    if f.shape[0] < 2:
        return float("nan")
    d = np.sqrt(np.maximum(((f[:, None] - f[None]) ** 2).sum(-1), 0.0))
    n = f.shape[0]
    return float(d.sum() / (n * (n - 1)))
