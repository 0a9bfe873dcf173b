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

    The first and the last value are always kept.
    """
    n = int(values.shape[0])
    if max_points < 4:
        raise ValueError("max_points must be at least 4")
    if n <= max_points:
        return np.arange(n)
    buckets = max(1, (max_points - 2) // 2)
    edges = np.linspace(1, n - 1, buckets + 1).astype(int)
    keep = [0, n - 1]
    finite = np.where(np.isfinite(values), values, np.nan)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        if b <= a:
            continue
        seg = finite[a:b]
        if np.isnan(seg).all():
            keep.append(a)
            continue
        keep.append(a + int(np.nanargmin(seg)))
        keep.append(a + int(np.nanargmax(seg)))
    return np.unique(np.asarray(keep))
