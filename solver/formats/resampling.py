"""Time steps and units of an upload: resampling onto the network's step, unit conversion.

A series is either of **period means** (row k is the mean over ``[t0 + k src, t0 + (k+1) src)``:
the rows of the service's forecasts, CSV/JSON uploads, PI-XML ``mean``/``accumulative``) or of
**instantaneous** values (point values at ``t0 + k src``: PI-XML ``instantaneous``).

- period means, finer step (``dt`` a multiple of ``src``): the mean of each block of
  ``dt / src`` rows (``block-mean``; a last, incomplete block is dropped); totals are kept;
- period means, coarser step (``src`` a multiple of ``dt``): every row repeated ``src / dt``
  times (``repeat``); totals are kept;
- instantaneous values (either way): linear interpolation between the points, then the mean of
  the interpolated line over each network step (``linear-mean``); a series of n points spans
  ``(n - 1) src`` seconds;
- a step that neither divides nor is divided by the network's step is refused.
"""

from __future__ import annotations

import math

import numpy as np

from solver.swmm import RAIN_AMOUNTS, accepted

MEAN = "mean"
INSTANTANEOUS = "instantaneous"

# unit (casefolded) -> factor to the SI-like unit of the service, and whether it is a total per
# step (divided by the step in hours: "mm" is mm per time step); the factors are those of the
# one table of solver.swmm.units
_RAIN = ("mm/h", "mm/hr", "mm/min", "mm/d", "in/h", "in/hr")
_INFLOW = ("m3/s", "m^3/s", "l/s", "m3/h", "cfs", "gpm", "MGD")
RAIN_UNITS: dict[str, tuple[float, bool]] = {
    **{u.casefold(): (accepted("rain")[u], False) for u in _RAIN},
    **{u: (RAIN_AMOUNTS[u], True) for u in ("mm", "in")},  # per time step of the series
}
INFLOW_UNITS: dict[str, tuple[float, bool]] = {
    u.casefold(): (accepted("flow")[u], False) for u in _INFLOW
}


class StepError(ValueError):
    """A step that cannot be brought onto the network's step."""


def check_step(src: float, dt: float) -> int:
    """The ratio between the steps (>= 1); StepError if neither divides the other."""
    if not math.isfinite(src) or src <= 0:
        raise StepError(f"the time step must be a number of seconds > 0, got {src:g}")
    big, small = max(src, dt), min(src, dt)
    ratio = big / small
    if abs(ratio - round(ratio)) > 1e-9:
        raise StepError(
            f"the time step of {src:g} s does not divide the network's step of {dt:g} s and is "
            f"not a multiple of it; send steps such as {dt:g} s, its divisors or its multiples"
        )
    return int(round(ratio))


def resample(values: np.ndarray, src: float, dt: float, kind: str) -> tuple[np.ndarray, str]:
    """``values`` (time on axis -2) on the network's step ``dt``, and the method used."""
    ratio = check_step(src, dt)
    if kind == INSTANTANEOUS:
        if src == dt:
            return _linear_mean(values, 1, 1), "linear-mean"
        up = src > dt
        return _linear_mean(values, ratio if up else 1, 1 if up else ratio), "linear-mean"
    if src == dt:
        return values, "none"
    if src > dt:
        return np.repeat(values, ratio, axis=-2), "repeat"
    n = values.shape[-2] // ratio
    head = values[..., : n * ratio, :]
    shape = (*values.shape[:-2], n, ratio, values.shape[-1])
    return head.reshape(shape).mean(axis=-2), "block-mean"


def _linear_mean(values: np.ndarray, up: int, down: int) -> np.ndarray:
    """Points ``values`` interpolated onto ``up`` times finer knots, then averaged (trapezoids)
    over groups of ``down`` knot intervals."""
    n = values.shape[-2]
    if n < 2:
        return values[..., :0, :]
    fine = np.arange((n - 1) * up + 1) / up
    moved = np.moveaxis(values, -2, -1)  # (..., n, time)
    interp = np.apply_along_axis(lambda v: np.interp(fine, np.arange(n), v), -1, moved)
    mids = 0.5 * (interp[..., 1:] + interp[..., :-1])  # mean over each fine interval
    steps = mids.shape[-1] // down
    mids = mids[..., : steps * down].reshape(*mids.shape[:-1], steps, down).mean(axis=-1)
    return np.moveaxis(mids, -1, -2)


def convert(
    values: np.ndarray, unit: str, table: dict[str, tuple[float, bool]], step_s: float
) -> np.ndarray | None:
    """``values`` in the service's unit (None: the unit is not in ``table``)."""
    entry = table.get(unit.strip().casefold())
    if entry is None:
        return None
    factor, per_step = entry
    out = values * factor
    return out / (step_s / 3600.0) if per_step else out


def per_step(unit: str, table: dict[str, tuple[float, bool]]) -> bool:
    entry = table.get(unit.strip().casefold())
    return bool(entry and entry[1])
