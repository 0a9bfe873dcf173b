"""One controller interface for every strategy, usable from any pyswmm loop.

``act(volumes, t, forecast)`` takes the measured tank volumes (m3, in the network's tank order),
the time (s since the simulation start) and the forecast window for the controller's horizon,
and returns orifice settings for the controlled tanks (and, for MPC, the planned flows).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

if TYPE_CHECKING:
    from solver.forecast import ForecastWindow


@dataclass(frozen=True)
class Prediction:
    """What an optimizing controller expects of this step, per tank (network order)."""

    overflow: np.ndarray  # (nt,) planned overflow, m3/s
    expected_volume: np.ndarray | None = None  # (nt,) expected volume after the step, m3
    # (nt,) its gamma-quantile, the one-step-ahead value the chance constraints were set on
    # (the expectation for the deterministic MPC), m3
    upper_volume: np.ndarray | None = None


@dataclass(frozen=True)
class SolverInfo:
    """How this step's optimization went."""

    status: str  # the solver's status (with the retry's, if there was one)
    retried: bool  # the retry solver finished what the first one could not
    objective: float | None = None  # only for a usable plan
    iterations: int | None = None  # only for a usable plan


@dataclass
class Action:
    settings: dict[str, float]  # orifice name -> setting in [0, 1]
    planned_flow: dict[str, float] | None = None  # orifice name -> planned outflow, m3/s
    solve_time: float = 0.0  # s spent in the optimizer
    solved: bool = False  # an optimization was run this step
    status: str = "ok"
    prediction: Prediction | None = None
    solver: SolverInfo | None = None

    @property
    def info(self) -> dict[str, Any]:
        """``prediction`` and ``solver`` as one dict with the keys the closed loop records
        (expected_V, upper_V, overflow, solver_status, retried, objective, iterations); only
        the values that are set."""
        out: dict[str, Any] = {}
        if self.solver is not None:
            s = self.solver
            if s.objective is not None:
                out["objective"] = s.objective
            if s.iterations is not None:
                out["iterations"] = s.iterations
            out["retried"] = s.retried
            out["solver_status"] = s.status
        if self.prediction is not None:
            p = self.prediction
            if p.expected_volume is not None:
                out["expected_V"] = p.expected_volume
            if p.upper_volume is not None:
                out["upper_V"] = p.upper_volume
            out["overflow"] = p.overflow
        return out


class Controller(Protocol):
    name: str
    horizon: int  # forecast steps needed; 1 for rule-based controllers

    def reset(self) -> None: ...

    def act(self, volumes: np.ndarray, t: float, forecast: ForecastWindow) -> Action: ...
