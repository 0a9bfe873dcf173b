"""The forecast error model learned online: per inflow and lead time, a multiplicative and an
additive bias and a spread.

Every step, each inflow's realized flow ``y`` of the step just ended meets the forecasts issued
for it at every lead time ``l`` (the row ``l`` of the window issued ``l`` steps earlier). Per
inflow and lead, the model fits the paper's forecast form (eqs. 52, 53)::

    f = a y + b + e,          sigma{y} = r y

by weighted least squares on running sums (the weights of a forgetting factor, or of a window:
:class:`LearningSettings`). The slope is taken about the mean flow, with a prior of ``a = 1``
worth ``prior_pairs`` pairs that vary by ``flow_scale``::

    a = (C_fy + k) / (C_yy + k),   b = mean(f) - a mean(y),   k = prior_pairs flow_scale^2

so in dry weather, where the realized flow hardly varies (``C_yy`` near 0), ``a`` stays at 1 and
the offset takes the whole bias; no flow is ever divided by. The corrected mean forecast is
``(f - b) / a`` (``a`` held in ``[a_min, a_max]``), at least 0.

The spread is prequential: the error ``y - y_hat`` of the correction the controller actually
steered by, relative to the realized flow, as a ratio of sums over the wet pairs (realized flow
above ``flow_floor``)::

    r^2 = sum_wet w (y - y_hat)^2 / sum_wet w y^2

so a dry-weather error (a few litres per second against a flow of a few litres) never inflates
it. ``r`` plays the part of the paper's ``p / 3`` (``sigma = p actual / 3``, eq. 51): the chance
constraints take ``sigma = r y_hat``.

Lead times share what they learn: each lead's sums are completed by the sums pooled over all
leads, scaled to ``pool_pairs`` pairs, so a lead with few pairs of its own borrows the others'
and one with many pairs is its own. Nothing is used before the pooled evidence (the weight of
the pairs of an inflow, over all leads) reaches ``min_pairs``: until then the window is the
paper's (:meth:`ErrorModel.correct` returns it unchanged), and the spread waits for as much
weight of wet pairs (the paper's deviation is kept until then).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np

Memory = Literal["forgetting", "window"]
MEMORIES: tuple[str, ...] = ("forgetting", "window")

# the running sums kept per inflow and lead: weight, f, y, f^2 (not used by the fit), y^2, f y,
# over the wet pairs the steering error squared and y^2, the wet pairs under the gamma-quantile
# the controller steered by and the wet pairs that had one (for the coverage), and the weight of
# the wet pairs
_W, _F, _Y, _FF, _YY, _FY, _EE, _DD, _COV, _CW, _WET = range(11)
_NSUMS = 11


@dataclass(frozen=True)
class LearningSettings:
    """How the error model learns (the named settings of ``--uncertainty learned``).

    ``memory``: ``"forgetting"`` (every step multiplies the sums by ``forgetting``: a memory of
    about ``1 / (1 - forgetting)`` steps) or ``"window"`` (the pairs of the last ``window``
    steps, equally weighted). ``min_pairs``: the pooled weight of pairs of an inflow before its
    correction is used. ``flow_scale`` (m3/s) and ``prior_pairs``: the prior ``a = 1``, worth
    ``prior_pairs`` pairs whose realized flows vary by ``flow_scale``. ``flow_floor`` (m3/s):
    a pair whose realized flow is above it is wet; the spread and the coverage are learned from
    the wet pairs alone. ``pool_pairs``: the weight of the pooled sums in each lead's.
    ``a_min``, ``a_max``: the multiplicative bias is held in between; ``spread_max``: the
    relative spread at most (1: sigma at most the corrected mean; the paper's largest bound,
    p = 0.75, is 0.25).
    """

    memory: Memory = "forgetting"
    forgetting: float = 0.998
    window: int = 576
    min_pairs: float = 6.0
    flow_scale: float = 0.1
    prior_pairs: float = 4.0
    flow_floor: float = 0.05
    pool_pairs: float = 24.0
    a_min: float = 0.25
    a_max: float = 4.0
    spread_max: float = 1.0

    def __post_init__(self) -> None:
        if self.memory not in MEMORIES:
            raise ValueError(f"memory must be one of {', '.join(MEMORIES)}, got {self.memory!r}")
        checks: tuple[tuple[str, bool, str], ...] = (
            ("forgetting", 0.0 < self.forgetting <= 1.0, "in (0, 1]"),
            ("min_pairs", self.min_pairs >= 0.0, ">= 0"),
            ("flow_scale", self.flow_scale > 0.0, "> 0"),
            ("prior_pairs", self.prior_pairs > 0.0, "> 0"),
            ("flow_floor", self.flow_floor > 0.0, "> 0"),
            ("pool_pairs", self.pool_pairs >= 0.0, ">= 0"),
            ("a_min", 0.0 < self.a_min <= 1.0, "in (0, 1]"),
            ("a_max", self.a_max >= 1.0, ">= 1"),
            ("spread_max", self.spread_max > 0.0, "> 0"),
        )
        for name, ok, text in checks:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and ok):
                raise ValueError(f"learning.{name} must be {text}, got {value!r}")
        if isinstance(self.window, bool) or not isinstance(self.window, int) or self.window < 1:
            raise ValueError(f"learning.window must be an integer >= 1, got {self.window!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Learned:
    """What the error model holds now, per lead time (rows) and inflow (columns)."""

    names: tuple[str, ...]
    scale: np.ndarray  # (H, n) multiplicative bias a: forecast = a realized + b
    offset: np.ndarray  # (H, n) additive bias b, m3/s
    spread: np.ndarray  # (H, n) relative spread r: sigma = r realized
    pairs: np.ndarray  # (H, n) the weight of the lead's own pairs
    pooled: np.ndarray  # (n,) the weight of all the inflow's pairs (all leads)
    wet: np.ndarray  # (H, n) the weight of the lead's pairs with a flow above flow_floor
    coverage: np.ndarray  # (H, n) share of those under the gamma-quantile steered by (NaN: none)
    used: np.ndarray  # (n,) bool: enough evidence, the bias correction is applied
    spread_used: np.ndarray  # (n,) bool: enough wet pairs, the learned spread is applied


class ErrorModel:
    """The sums of :mod:`solver.uncertainty.error_model` for ``len(names)`` inflows and
    ``horizon`` lead times, updated one step at a time (:meth:`update`)."""

    def __init__(
        self, names: tuple[str, ...] | list[str], horizon: int, settings: LearningSettings
    ) -> None:
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        self.names = tuple(names)
        self.horizon = int(horizon)
        self.settings = settings
        self.reset()

    def reset(self) -> None:
        n = len(self.names)
        self._sums = np.zeros((_NSUMS, self.horizon, n))
        # the window's pairs by step, to take out what leaves it (window memory only)
        self._ring: np.ndarray | None = None
        if self.settings.memory == "window":
            self._ring = np.zeros((self.settings.window, _NSUMS, self.horizon, n))
        self._steps = 0
        self._cache: Learned | None = None

    def update(
        self,
        forecast: np.ndarray,
        realized: np.ndarray,
        steered: np.ndarray | None = None,
        upper: np.ndarray | None = None,
    ) -> None:
        """One step's pairs. ``forecast`` (H, n): the forecasts issued for the step just ended,
        by lead (NaN where none was issued); ``realized`` (n,): its realized flows, m3/s.
        A realized flow below 0 (a reconstruction's error) counts as 0.
        ``steered`` (H, n): the corrected means the controller steered by (default: the
        forecasts), for the spread; ``upper`` (H, n): the gamma-quantiles it steered by, for the
        coverage (default: none counted)."""
        s = self.settings
        h, n = self.horizon, len(self.names)
        f = np.asarray(forecast, dtype=float)
        y = np.asarray(realized, dtype=float)
        if f.shape != (h, n) or y.shape != (n,):
            raise ValueError(
                f"update: forecast must be ({h}, {n}) and realized ({n},), got {f.shape}, {y.shape}"
            )
        y = np.maximum(y, 0.0)  # a reconstructed flow below 0 is its error: none came
        g = f if steered is None else np.asarray(steered, dtype=float)
        ok = np.isfinite(f) & np.isfinite(g) & np.isfinite(y)[None, :]
        f0, g0 = np.where(ok, f, 0.0), np.where(ok, g, 0.0)
        yy = np.where(ok, np.broadcast_to(y, (h, n)), 0.0)
        w = ok.astype(float)
        wet = w * (yy > s.flow_floor)
        pair = np.empty((_NSUMS, h, n))
        pair[_W] = w
        pair[_F] = f0
        pair[_Y] = yy
        pair[_FF] = f0 * f0
        pair[_YY] = yy * yy
        pair[_FY] = f0 * yy
        pair[_EE] = wet * (yy - g0) ** 2
        pair[_DD] = wet * yy * yy
        pair[_WET] = wet
        if upper is None:
            pair[_COV] = pair[_CW] = 0.0
        else:
            u = np.asarray(upper, dtype=float)
            has_u = np.isfinite(u)
            pair[_CW] = wet * has_u
            pair[_COV] = pair[_CW] * (yy <= np.where(has_u, u, 0.0) + 1e-9)
        if s.memory == "forgetting":
            self._sums *= s.forgetting
            self._sums += pair
        else:
            assert self._ring is not None
            slot = self._steps % s.window
            self._sums += pair - self._ring[slot]
            self._ring[slot] = pair
        self._steps += 1
        self._cache = None

    def learned(self) -> Learned:
        """The biases and spreads the sums give now (cached until the next update)."""
        if self._cache is not None:
            return self._cache
        s = self.settings
        sums = self._sums
        pooled = sums.sum(axis=1)  # (NSUMS, n)
        weight = pooled[_W]
        scale_pool = np.where(weight > 0, s.pool_pairs / np.maximum(weight, 1e-300), 0.0)
        tot = sums + pooled[:, None, :] * scale_pool[None, None, :]
        w = tot[_W]
        safe = np.maximum(w, 1e-300)
        mf, my = tot[_F] / safe, tot[_Y] / safe
        cyy = np.maximum(tot[_YY] - w * my * my, 0.0)
        cfy = tot[_FY] - w * mf * my
        k = s.prior_pairs * s.flow_scale**2
        a = np.clip((cfy + k) / (cyy + k), s.a_min, s.a_max)
        b = mf - a * my
        wet_scale = np.where(pooled[_WET] > 0, s.pool_pairs / np.maximum(pooled[_WET], 1e-300), 0.0)
        ee = sums[_EE] + pooled[_EE][None, :] * wet_scale[None, :]
        dd = sums[_DD] + pooled[_DD][None, :] * wet_scale[None, :]
        spread = np.sqrt(np.where(dd > 0, ee / np.maximum(dd, 1e-300), 0.0))
        spread = np.minimum(spread, s.spread_max)
        has = w > 0
        a = np.where(has, a, 1.0)
        b = np.where(has, b, 0.0)
        cw = sums[_CW]
        coverage = np.where(cw > 0, sums[_COV] / np.maximum(cw, 1e-300), np.nan)
        self._cache = Learned(
            names=self.names,
            scale=a,
            offset=b,
            spread=spread,
            pairs=sums[_W].copy(),
            pooled=weight.copy(),
            wet=sums[_WET].copy(),
            coverage=coverage,
            used=weight >= max(s.min_pairs, 1e-12),
            spread_used=pooled[_WET] >= max(s.min_pairs, 1e-12),
        )
        return self._cache

    def correct(self, mean: np.ndarray, std: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A window (rows by lead time, columns by inflow) steered by what was learned: the
        mean corrected for the bias, the deviation the learned spread of the corrected mean.
        Inflows without enough evidence keep the given (the paper's) mean and deviation (the
        deviation also until enough wet pairs);
        rows past the model's horizon take its last lead's values."""
        mean = np.asarray(mean, dtype=float)
        std = np.asarray(std, dtype=float)
        lr = self.learned()
        rows = np.minimum(np.arange(mean.shape[0]), self.horizon - 1)
        a, b, r = lr.scale[rows], lr.offset[rows], lr.spread[rows]
        fixed = np.maximum((mean - b) / a, 0.0)
        out_mean = np.where(lr.used[None, :], fixed, mean)
        out_std = np.where((lr.used & lr.spread_used)[None, :], r * fixed, std)
        return out_mean, out_std
