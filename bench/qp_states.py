"""The MPC / CC-MPC solver inputs of a closed loop, recorded, sampled and stored.

``record`` runs a closed loop of an event with the default controller whose ``problem.solve``
is wrapped to record what the controller passes it at every solve (x0 with the controller's
delay cells, var_x0, u_prev, the step); the forecast window of any horizon N at a recorded step
is the rows k..k+N-1 of the same forecast table. ``wet_states`` and ``sample`` pick a seeded,
wet-weighted subset; ``dump`` writes states as JSON (tests/solver/data/qp_states.json comes from
``python bench/lp_weight.py --dump``). Used by bench/solvers.py and bench/lp_weight.py.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from _common import EventData

from solver.controllers import CONTROLLERS, Action, MPCController
from solver.forecast import ForecastWindow
from solver.plant import closed_loop
from solver.qp import MPCSettings, Plan
from solver.swmm import write_event_copy

WET_INFLOW_FACTOR = 1.5  # inflow above 1.5x the dry-weather daily peak
WET_TANK_FILL = 0.10  # tank more than 10 % of its volume above its dry-weather fill
GAMMA = 0.9  # RunParams default
#: MPCSettings fields shared by the recording controller, every configuration, the reference and
#: the CVXPY formulation (set from the command line; empty = the project's defaults)
OPTIONS: dict[str, Any] = {}


def settings(controller: str, **fields: Any) -> MPCSettings:
    """The benchmark's settings for ``controller`` (mpc or ccmpc) with ``fields`` changed."""
    chance = CONTROLLERS[controller].chance_constrained
    return MPCSettings(chance=chance, **{**OPTIONS, **fields})


# ------------------------------------------------------------------------------ recording
@dataclass
class Record:
    k: int  # control step
    x0: np.ndarray
    var_x0: np.ndarray
    u_prev: np.ndarray
    w_mean: np.ndarray  # the window the controller passed (its own horizon)
    w_std: np.ndarray


@dataclass
class Recording:
    controller: str
    steps: int
    records: list[Record]
    fills: np.ndarray  # (steps, nt) tank fill (volume / max volume) at every step
    wall_s: float
    skip: str  # how the controller's skip rule was set


class RecordingController(MPCController):
    """The project's MPCController; its problem's ``solve`` records its inputs first."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.records: list[Record] = []
        self._k = 0
        inner = self.problem.solve

        def recording_solve(
            x0: np.ndarray,
            w_mean: np.ndarray,
            w_std: np.ndarray | None = None,
            var_x0: np.ndarray | None = None,
            u_prev: np.ndarray | None = None,
            fixed: Mapping[int, float] | None = None,
            fixed_at_most: bool = False,
        ) -> Plan:
            nx, nu = self.model.nx, self.model.nu
            self.records.append(
                Record(
                    self._k,
                    np.array(x0, dtype=float),
                    np.zeros(nx) if var_x0 is None else np.array(var_x0, dtype=float),
                    np.zeros(nu) if u_prev is None else np.array(u_prev, dtype=float),
                    np.array(w_mean, dtype=float),
                    np.zeros_like(w_mean) if w_std is None else np.array(w_std, dtype=float),
                )
            )
            return inner(x0, w_mean, w_std, var_x0, u_prev, fixed, fixed_at_most)

        self.problem.solve = recording_solve  # type: ignore[method-assign]

    def act(
        self,
        volumes: np.ndarray,
        t: float,
        forecast: ForecastWindow,
        fixed: Mapping[str, float] | None = None,
    ) -> Action:
        self._k = int(round(t / self.model.dt))
        return super().act(volumes, t, forecast, fixed)


def record(data: EventData, controller: str, workdir: Path, every_step: bool) -> Recording:
    net = data.network
    if every_step:
        s = settings(controller, skip_fill=0.0)
        skip = "skip rule off (skip_fill=0): every step solved"
    else:
        s = settings(controller)
        skip = "controller default (skip rule on)"
    ctl = RecordingController(net, s)
    inp = write_event_copy(
        net.inp_path, workdir / f"{data.event}-record-{controller}.inp", net.event(data.event)
    )
    try:
        res = closed_loop(net, ctl, inp, data.forecasts[controller], actual=data.actual)
    finally:
        inp.unlink(missing_ok=True)
        inp.with_suffix(".rpt").unlink(missing_ok=True)
    vmax = np.array([t.max_volume for t in net.tanks])
    fills = np.column_stack([res.traces[f"V_{t.name}"] for t in net.tanks]) / vmax
    fc = data.forecasts[controller]
    for r in ctl.records:  # the windows a horizon-N controller gets are rows k..k+N-1
        w = fc.window(r.k, r.w_mean.shape[0])
        if not (np.array_equal(w.mean, r.w_mean) and np.array_equal(w.std, r.w_std)):
            raise RuntimeError(f"recorded window at step {r.k} differs from forecast.window")
    return Recording(controller, fills.shape[0], ctl.records, fills, res.timings["wall_s"], skip)


# ------------------------------------------------------------------------------ sampling
def daily_min(x: np.ndarray, steps_per_day: int, skip_first_day: bool) -> np.ndarray:
    """Per time of day (row k mod steps_per_day), the lowest value over the event's days."""
    out = np.full((steps_per_day, x.shape[1]), np.inf)
    first = steps_per_day if skip_first_day and x.shape[0] >= 2 * steps_per_day else 0
    for k in range(first, x.shape[0]):
        out[k % steps_per_day] = np.minimum(out[k % steps_per_day], x[k])
    return np.where(np.isfinite(out), out, 0.0)


def wet_states(data: EventData, rec: Recording, window: int) -> np.ndarray:
    """Per record: True when the state is "wet".

    Wet: any forecast inflow in the next ``window`` steps above 1.5 times its dry-weather daily
    peak, or any tank more than 10 % of its volume above its dry-weather fill at that time of day.
    Dry weather per time of day is the lowest value over the event's days (for the tanks without
    the first day, when they start empty).
    """
    per_day = int(round(86400 / data.network.dt))
    dwf_peak = daily_min(data.actual.mean, per_day, False).max(axis=0)
    dry_fill = daily_min(rec.fills, per_day, True)
    fc = data.forecasts[rec.controller]
    wet = np.zeros(len(rec.records), dtype=bool)
    for i, r in enumerate(rec.records):
        rain = (fc.window(r.k, window).mean > WET_INFLOW_FACTOR * dwf_peak).any()
        full = (rec.fills[r.k] > dry_fill[r.k % per_day] + WET_TANK_FILL).any()
        wet[i] = rain or full
    return wet


def sample(wet: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Indices (sorted, i.e. in time order) of ``n`` states: all wet ones if they fit, the rest
    dry; with more wet states than that, a random 80 % wet and 20 % dry (as many as there are)."""
    wet_i, dry_i = np.flatnonzero(wet), np.flatnonzero(~wet)
    n_dry = max(n - wet_i.size, min(dry_i.size, n // 5))
    n_dry = min(n_dry, dry_i.size)
    n_wet = min(n - n_dry, wet_i.size)
    picks = [rng.choice(wet_i, n_wet, replace=False), rng.choice(dry_i, n_dry, replace=False)]
    return np.sort(np.concatenate(picks))


# ------------------------------------------------------------------------------ storing
def dump(path: Path, states: dict[str, list[dict[str, Any]]]) -> None:
    """Write ``{controller: [state, ...]}`` (each with x0, w_mean, w_std, var_x0, u_prev lists)."""
    path.write_text(json.dumps(states, indent=None, separators=(",", ":")) + "\n", "utf-8")


def state_of(r: Record, mean: np.ndarray, std: np.ndarray, **extra: Any) -> dict[str, Any]:
    """One record with its forecast window as plain lists (rounded to 12 significant digits)."""

    def lst(a: np.ndarray) -> Any:
        return (
            [float(f"{v:.12g}") for v in a.reshape(-1)] if a.ndim == 1 else [lst(row) for row in a]
        )

    return {
        "k": r.k,
        "x0": lst(r.x0),
        "var_x0": lst(r.var_x0),
        "u_prev": lst(r.u_prev),
        "w_mean": lst(mean),
        "w_std": lst(std),
        **extra,
    }
