"""Inflow forecasts: expectation and standard deviation per step and inflow point.

A forecast is a table over control steps k = 0..T-1 of a fixed grid (step ``dt``, starting at
``t0`` seconds after the simulation start). ``mean[k, i]`` is the expected mean flow (m3/s) of
inflow ``names[i]`` during step k, i.e. over [t0 + k dt, t0 + (k+1) dt).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import datetime
from typing import Literal

import numpy as np

#: a lead within this many steps of a row boundary counts as on it (float round-off)
LEAD_TOL = 1e-9


class AlignmentError(ValueError):
    """Time ``t`` is not covered by the forecast.

    ``reason``: ``before`` (t precedes the first row), ``off_grid`` (t is between rows where a
    row boundary was required) or ``ended`` (t is at or past the end of the last row). Callers
    phrase their own message (an API field, a job's error) from the reason.
    """

    def __init__(self, reason: Literal["before", "off_grid", "ended"], lead: float) -> None:
        super().__init__(f"{reason} (lead {lead:g} steps)")
        self.reason = reason
        self.lead = lead


@dataclass(frozen=True)
class Alignment:
    """Where a time falls in a forecast of ``steps`` rows, and the rows of a horizon from there."""

    k: int  # the row whose step contains the time
    rows: np.ndarray  # k..k+horizon-1, clipped to the last row (persistence past the end)
    covered: int  # how many of those rows the forecast really has (the rest repeat the last)

    @property
    def persisted(self) -> bool:
        """The horizon runs past the forecast's end (its last row is repeated)."""
        return self.covered < len(self.rows)


def lead_steps(reference: datetime, t: datetime, dt: float) -> float:
    """Steps of ``dt`` seconds from a forecast's reference time (its first row) to ``t``."""
    return (t - reference).total_seconds() / dt


def align(
    lead: float,
    steps: int,
    horizon: int,
    *,
    on_grid: bool = False,
    past_end: bool = False,
) -> Alignment:
    """The one place where a time is matched to forecast rows (lead time, clip, persistence).

    ``lead`` is the time in steps after the forecast's first row (:func:`lead_steps`); the row
    containing it is ``floor(lead)`` (within :data:`LEAD_TOL`). ``on_grid``: the time must be a
    row boundary (a simulation steered by the forecast starts there). ``past_end``: a time at or
    after the end is allowed (its rows are all the last row) instead of an ``ended`` error.
    Rows past the end repeat the last row (persistence). Raises :class:`AlignmentError`.
    """
    if lead < -LEAD_TOL:
        raise AlignmentError("before", lead)
    if on_grid and abs(lead - round(lead)) > LEAD_TOL:
        raise AlignmentError("off_grid", lead)
    k = int(round(lead)) if on_grid else int(math.floor(lead + LEAD_TOL))
    if k >= steps and not past_end:
        raise AlignmentError("ended", lead)
    rows = np.clip(np.arange(k, k + horizon), 0, steps - 1)
    return Alignment(k, rows, max(0, min(horizon, steps - k)))


@dataclass(frozen=True)
class ForecastWindow:
    """What a controller sees at one step: the next N steps of expectation and deviation."""

    mean: np.ndarray  # (N, n_inflows), m3/s
    std: np.ndarray  # (N, n_inflows), m3/s

    @property
    def horizon(self) -> int:
        return int(self.mean.shape[0])


@dataclass(frozen=True)
class InflowForecast:
    names: tuple[str, ...]
    mean: np.ndarray  # (T, n)
    std: np.ndarray  # (T, n)
    dt: float = 300.0
    t0: float = 0.0  # seconds after the simulation start of row 0
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        mean = np.asarray(self.mean, dtype=float)
        std = np.asarray(self.std, dtype=float)
        if mean.ndim != 2 or mean.shape[1] != len(self.names):
            raise ValueError(f"mean must have shape (steps, {len(self.names)}), got {mean.shape}")
        if std.shape != mean.shape:
            raise ValueError(f"std shape {std.shape} differs from mean shape {mean.shape}")
        if not (np.isfinite(mean).all() and np.isfinite(std).all()):
            raise ValueError("forecast contains NaN or infinite values")
        if (std < 0).any():
            raise ValueError("standard deviations must be >= 0")
        object.__setattr__(self, "mean", mean)
        object.__setattr__(self, "std", std)

    @property
    def steps(self) -> int:
        return int(self.mean.shape[0])

    def window(self, k: int, horizon: int) -> ForecastWindow:
        """Rows k..k+horizon-1; past the end the last row is repeated (persistence)."""
        idx = align(k, self.steps, horizon, past_end=True).rows
        return ForecastWindow(self.mean[idx], self.std[idx])

    def step_at(self, t: float) -> int:
        """The row whose interval contains time ``t`` (s after simulation start)."""
        return int(np.floor((t - self.t0) / self.dt + 1e-9))


def synthetic(
    actual: InflowForecast,
    *,
    scale: float = 1.0,
    offset: float = 0.0,
    bound: float = 0.5,
    seed: int | None = None,
) -> InflowForecast:
    """The paper's forecast model built from the actual inflow (a perfect forecast).

    E = scale * actual + offset (eqs. 52, 53); sigma = bound * actual / 3, so the 3-sigma upper
    bound of the truncated normal is actual * (1 + bound) when unbiased (eq. 51).
    With ``seed`` set, the expectation is replaced by one seeded draw from the normal
    distribution truncated to [0, E + 3 sigma].
    """
    if bound < 0:
        raise ValueError("bound must be >= 0")
    if scale < 0:
        raise ValueError("scale must be >= 0")
    a = np.maximum(actual.mean, 0.0)
    mean = scale * a + offset
    mean = np.maximum(mean, 0.0)
    std = bound * a / 3.0
    if seed is not None:
        mean = draw_truncated(mean, std, np.random.default_rng(seed))
    meta = dict(actual.meta, scale=scale, offset=offset, bound=bound, seed=seed)
    return InflowForecast(actual.names, mean, std, actual.dt, actual.t0, meta)


def draw_truncated(mean: np.ndarray, std: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One draw per element from N(mean, std) truncated to [0, mean + 3 std]."""
    from scipy import stats  # here, not at import: scipy.stats takes a second to import

    out = mean.copy()
    pos = std > 0
    m, s = mean[pos], std[pos]
    lo = (0.0 - m) / s
    out[pos] = stats.truncnorm.rvs(lo, 3.0, loc=m, scale=s, random_state=rng)
    return out
