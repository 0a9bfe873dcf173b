"""Min-max downsampling keeps the peaks."""

from __future__ import annotations

import numpy as np
import pytest

from backend.services.downsample import minmax_indices


@pytest.mark.parametrize("n", [5, 100, 1151, 3743, 10_007])
@pytest.mark.parametrize("max_points", [4, 50, 2000])
def test_bounded_sorted_and_keeps_extremes(n: int, max_points: int) -> None:
    rng = np.random.default_rng(n + max_points)
    v = rng.random(n)
    v[rng.integers(1, n - 1)] = 5.0  # a spike
    idx = minmax_indices(v, max_points)
    assert len(idx) <= max(max_points, 2) and (np.diff(idx) > 0).all()
    assert idx[0] == 0 and idx[-1] == n - 1
    assert v[idx].max() == v.max() == 5.0 and v[idx].min() == v.min()
    if n <= max_points:
        assert len(idx) == n


def test_every_bucket_keeps_its_own_extremes() -> None:
    v = np.sin(np.linspace(0, 40, 3743)) + np.random.default_rng(0).normal(0, 0.1, 3743)
    idx = minmax_indices(v, 202)  # 100 buckets over the inner values
    inner = v[1:-1]
    size = -(-inner.size // 100)
    for b in range(0, inner.size, size):
        seg = inner[b : b + size]
        assert seg.max() in v[idx] and seg.min() in v[idx]


def test_nan_steps_are_skipped() -> None:
    v = np.full(1000, np.nan)
    v[::7] = np.arange(143.0)
    idx = minmax_indices(v, 40)
    assert np.nanmax(v[idx]) == 142.0 and len(idx) <= 40
    with pytest.raises(ValueError):
        minmax_indices(v, 3)
