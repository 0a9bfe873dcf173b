"""Downsampling that keeps peaks: min-max decimation.

The series is cut into buckets of equal length; from each bucket the minimum and the maximum
are kept, in time order. Every local extreme that matters at the plotted resolution survives
(the highest tank volume, the largest overflow), unlike taking every n-th value. NaN values
(steps without a value, e.g. a planned flow when no solve ran) are skipped within a bucket.
"""

from __future__ import annotations

import numpy as np


def minmax_indices(values: np.ndarray, max_points: int) -> np.ndarray:
    """Indices into ``values`` (sorted, at most ``max_points``) that keep each bucket's extremes.

    The first and the last value are always kept. Vectorized: the inner values are cut into
    equal buckets (the last one padded), and the arg-min and arg-max of each row are taken.
    """
    n = int(values.shape[0])
    if max_points < 4:
        raise ValueError("max_points must be at least 4")
    if n <= max_points:
        return np.arange(n)
    inner = np.asarray(values[1 : n - 1], dtype=float)
    buckets = max(1, (max_points - 2) // 2)
    size = -(-inner.shape[0] // buckets)  # ceil
    rows = -(-inner.shape[0] // size)
    pad = rows * size - inner.shape[0]
    grid = np.concatenate([inner, np.full(pad, np.nan)]).reshape(rows, size)
    finite = np.isfinite(grid)
    lo = np.where(finite, grid, np.inf).argmin(axis=1)
    hi = np.where(finite, grid, -np.inf).argmax(axis=1)
    base = 1 + np.arange(rows) * size
    keep = np.concatenate([[0, n - 1], base + lo, base + hi])
    return np.unique(keep)
