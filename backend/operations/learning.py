"""The operations loop's learned forecast error (``[operations] uncertainty = "learned"``).

Each step the volumes now and those at the previous step's start, with the settings in force
over it, give the realized inflows of a past row by the internal model's mass balance
(:class:`solver.uncertainty.InflowReconstruction`); they meet the forecasts the loop planned
with (:class:`solver.uncertainty.ForecastLearner`), and the window of this step is steered by
what was learned. A step that does not follow the one before (a gap, a restart) starts the
reconstruction again; what was learned is kept while the service runs (a restart forgets it).

:func:`summary` is what a step records (``inputs["learning"]``, ``GET /operations/current``'s
``learning``, the Now page): per inflow the biases, spread, evidence and coverage of the
gamma-quantile at a few lead times.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from datetime import datetime
from typing import Any

import numpy as np

from solver.forecast import ForecastWindow
from solver.model import truncated_quantile
from solver.network import Network
from solver.uncertainty import (
    ForecastLearner,
    InflowReconstruction,
    LearningSettings,
    RealizedRow,
)

#: the lead times (in steps) a step's summary shows (those within the horizon)
SHOWN_LEADS: tuple[int, ...] = (0, 1, 2, 5, 11, 23, 47, 95)


class OperationsLearning:
    """The reconstruction and the learner of one operations loop."""

    def __init__(
        self,
        network: Network,
        rows: int,
        gamma: float | None,
        settings: LearningSettings | None = None,
    ) -> None:
        self.network = network
        self.dt = float(network.dt)
        self.names = tuple(w.name for w in network.inflows)
        self.recon = InflowReconstruction(network)
        quantile = truncated_quantile(gamma) if gamma is not None else None
        self.learner = ForecastLearner(self.names, rows, settings, quantile)
        self.last_row: RealizedRow | None = None
        self._prev: tuple[int, np.ndarray, dict[str, float]] | None = None

    def step_of(self, t: datetime) -> int:
        return int(round(t.timestamp() / self.dt))

    def observe(self, t: datetime, volumes: np.ndarray) -> None:
        """The volumes at step ``t``'s start: they end the previous step, whose realized row
        (if the reconstruction has it) the learner takes."""
        k = self.step_of(t)
        if self._prev is not None and self._prev[0] == k - 1:
            k0, v0, settings = self._prev
            row = self.recon.add(k0, v0, volumes, settings)
            if row is not None:
                self.last_row = row
                self.learner.observe(row.row, row.flows)
        elif self._prev is not None:
            self.recon.reset()  # a gap: the delays' memory is lost

    def steer(self, t: datetime, window: ForecastWindow) -> ForecastWindow:
        return self.learner.steer(self.step_of(t), window)

    def applied(self, t: datetime, volumes: np.ndarray, settings: Mapping[str, float]) -> None:
        """The settings in force over step ``t`` from ``volumes``."""
        self._prev = (self.step_of(t), np.asarray(volumes, dtype=float).copy(), dict(settings))

    def summary(self, t: datetime) -> dict[str, Any]:
        """What the error model holds now (JSON, NaN as None)."""
        lr = self.learner.learned()
        leads = [lead for lead in SHOWN_LEADS if lead < self.learner.horizon]

        def pick(a: np.ndarray, i: int) -> list[float | None]:
            return [_num(a[lead, i]) for lead in leads]

        inflows: dict[str, Any] = {}
        for i, name in enumerate(self.names):
            inflows[name] = {
                "used": bool(lr.used[i]),
                "spread_used": bool(lr.spread_used[i]),
                "pooled_pairs": _num(lr.pooled[i]),
                "scale": pick(lr.scale, i),
                "offset_m3s": pick(lr.offset, i),
                "spread": pick(lr.spread, i),
                "pairs": pick(lr.pairs, i),
                "wet_pairs": pick(lr.wet, i),
                "coverage": pick(lr.coverage, i),
            }
        realized = None
        if self.last_row is not None:
            r = self.last_row
            realized = {
                "row_time": datetime.fromtimestamp(r.row * self.dt, tz=t.tzinfo).isoformat(),
                "flows_m3s": {n: _num(v) for n, v in zip(self.names, r.flows, strict=True)},
                "std_m3s": {n: _num(v) for n, v in zip(self.names, r.std, strict=True)},
            }
        s = self.learner.settings
        return {
            "uncertainty": "learned",
            "leads": leads,
            "lead_minutes": [lead * self.dt / 60.0 for lead in leads],
            "gamma_quantile": self.learner.quantile,
            "memory": s.memory,
            "forgetting": s.forgetting if s.memory == "forgetting" else None,
            "window": s.window if s.memory == "window" else None,
            "min_pairs": s.min_pairs,
            "inflows": inflows,
            "realized": realized,
        }


def _num(x: float) -> float | None:
    v = float(x)
    return v if math.isfinite(v) else None
