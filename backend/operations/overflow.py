"""Time to overflow: when a plan's trajectory reaches a tank's top (one definition, used by the
alarm rule ``time_to_overflow`` and by ``GET /operations/current``)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from datetime import datetime, timedelta
from typing import Any

#: a planned volume this close to the tank's top (relative) counts as full (the QP's tolerance)
FULL_TOL = 1e-4


def reach(values: Sequence[Any], top: float) -> int | None:
    """The first index of ``values`` at the tank's top (None: never within the horizon)."""
    for i, v in enumerate(values):
        if v is not None and math.isfinite(v) and v >= top * (1.0 - FULL_TOL):
            return i
    return None


def time_to_overflow(
    plan: Mapping[str, Any], start: datetime, ref: datetime
) -> dict[str, dict[str, float | None]]:
    """Per tank of ``plan["max_volume"]``: seconds from ``ref`` until the expected volume
    (``expected``) and its gamma-quantile (``upper``) reach the top, the plan's step k being at
    ``start + k * dt``; None where it does not within the horizon."""
    dt = float(plan["dt"])
    out: dict[str, dict[str, float | None]] = {}
    for tank, top in plan.get("max_volume", {}).items():
        found: dict[str, float | None] = {}
        for name, key in (("expected", "volumes"), ("upper", "volume_upper")):
            k = reach(list(plan.get(key, {}).get(tank, [])), float(top))
            found[name] = (
                None if k is None else (start + timedelta(seconds=k * dt) - ref).total_seconds()
            )
        out[tank] = found
    return out
