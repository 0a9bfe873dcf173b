"""Quantiles of the truncated normal distribution used to tighten chance constraints.

The paper (eq. 1) turns ``Pr(X <= x) >= gamma`` into ``x >= E{X} + sigma{X} Q(gamma)``. It
assumes the uncertainty is normal **truncated** to ``[0, E + 3 sigma]``, so ``Q`` is the quantile
of the standard normal truncated to ``[lower, 3]`` in standard units: ``Q(1.0) = 3`` is finite.

``lower`` is ``-E/sigma`` of the inflow; for the paper's forecasts (sigma = p * actual / 3) it is
``-3/p`` (-4 for the largest bound p = 0.75), where the normal's mass is below 3.2e-5, so the
controllers use ``lower = -inf`` by default. The argument is kept for forecasts with larger
relative uncertainty.
"""

from __future__ import annotations

import math

from scipy.special import ndtr, ndtri

UPPER_Z = 3.0


def check_gamma(gamma: float) -> float:
    if not (isinstance(gamma, int | float) and math.isfinite(gamma) and 0.0 < gamma <= 1.0):
        raise ValueError(f"gamma must be in (0, 1], got {gamma!r}")
    return float(gamma)


def truncated_quantile(gamma: float, lower: float = -math.inf, upper: float = UPPER_Z) -> float:
    """Quantile at ``gamma`` of N(0, 1) truncated to ``[lower, upper]`` (standard units)."""
    check_gamma(gamma)
    if not lower < upper:
        raise ValueError(f"lower ({lower}) must be below upper ({upper})")
    lo, hi = float(ndtr(lower)), float(ndtr(upper))
    return float(min(upper, max(lower, ndtri(lo + gamma * (hi - lo)))))
