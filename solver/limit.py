"""What control can reach on an event: the floor of its total CSO, and the whole-event optimum.

**The floor** (:func:`event_floor`). In the all-open run (every controlled outlet fully open,
the ``static`` controller), a structure that spills while the treatment plant takes less than
its capacity spills water the plant could have taken; while the plant runs at capacity, every
litre that is not stored spills somewhere. The avoidable CSO is what the structures spill in
the steps where the flow to the plant is below ``(1 - tolerance) * capacity``; the floor is the
all-open total CSO minus it. Assumptions (stated with every floor):

- the plant's capacity is the largest step-mean flow it received in the all-open run (with all
  outlets open the plant's inlet is at its limit at the storm peaks), unless given;
- a spill in a step at capacity is unavoidable, as if the storage were full then; control can
  still move water between such steps through the storage (Astlingen: 5,900 m3 in its tanks),
  so the floor is an estimate of what control can win, not a proof: a controller may beat it
  by at most the storage it can empty into the plant's spare capacity before a capacity step;
- a spill in a step below capacity is avoidable in full, even where it spills upstream of any
  control (a pipe CSO): this makes the floor lower, i.e. optimistic for control.

**The whole-event optimum** (:func:`event_optimum`): the MPC's QP over the whole event with a
perfect forecast, solved once at the start (``every=0``) or re-solved every ``every`` steps
with the whole rest of the event ahead, its planned flows followed as orifice settings between
solves, replayed in SWMM. It is the optimum of the internal model, not of SWMM.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from solver import swmm
from solver.controllers import Action, make_controller
from solver.controllers.mpc import MPCController
from solver.forecast import ForecastWindow
from solver.inp import write_event_copy
from solver.network import Network
from solver.perfect import perfect_forecast
from solver.simulation import SimulationResult, closed_loop

#: Steps whose plant flow is within this fraction of the capacity count as "at capacity".
DEFAULT_TOLERANCE = 0.01


@dataclass(frozen=True)
class AllOpen:
    """The all-open run, step by step: mean flow to the plant and each structure's overflow
    rate (m3/s) over each step of ``dt`` s."""

    dt: float
    wwtp: np.ndarray
    cso: dict[str, np.ndarray]  # report label -> rate per step

    @property
    def total(self) -> float:
        return float(sum(v.sum() for v in self.cso.values()) * self.dt)


def all_open(network: Network, event: str, workdir: Path) -> AllOpen:
    """Run ``event`` with every controlled outlet open and record the plant's inflow and the
    structures' overflow per control step."""
    workdir.mkdir(parents=True, exist_ok=True)
    inp = write_event_copy(network.inp_path, workdir / f"{event}-allopen.inp", network.event(event))
    dt = float(network.dt)
    structures = network.structures()
    nodes = [node for node, _, _ in structures]
    try:
        with swmm.open_swmm(inp) as sim:
            sim.set_step(dt)
            n = max(1, int(math.ceil(sim.duration / dt - 1e-9)))
            plant = sim.index("NODE", network.wwtp_outfall)
            links = [sim.index("LINK", t.orifice.name) for t in network.controlled]
            set_setting = sim.setter()
            cum_w = [0.0]
            cum_f = [np.zeros(len(nodes))]
            for _ in range(n):
                for link in links:
                    set_setting(link, 1.0)
                running = swmm.advance(sim)
                cum_w.append(sim.total_inflow(plant))
                f = sim.flooding(nodes)
                cum_f.append(np.array([f[node] for node in nodes]))
                if not running:
                    break
    finally:
        inp.unlink(missing_ok=True)
        inp.with_suffix(".rpt").unlink(missing_ok=True)
    w = np.diff(np.asarray(cum_w)) / dt
    f_rate = np.diff(np.vstack(cum_f), axis=0) / dt
    return AllOpen(dt, w, {label: f_rate[:, i] for i, (_, label, _) in enumerate(structures)})


@dataclass(frozen=True)
class Floor:
    """The floor of an event's total CSO (m3) with the figures it comes from."""

    network: str
    event: str
    all_open: float  # total CSO of the all-open run
    avoidable: float  # what it spills while the plant is below capacity
    capacity: float  # m3/s
    capacity_source: str
    tolerance: float
    steps_below: int  # steps below capacity with a spill
    steps: int
    by_structure: dict[str, float] = field(default_factory=dict)  # label -> avoidable m3

    @property
    def floor(self) -> float:
        return self.all_open - self.avoidable

    @property
    def floor_pct(self) -> float:
        """The floor against all-open, % (negative = less CSO)."""
        return -100.0 * self.avoidable / self.all_open if self.all_open else 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "network": self.network,
            "event": self.event,
            "all_open": self.all_open,
            "avoidable": self.avoidable,
            "floor": self.floor,
            "floor_pct": self.floor_pct,
            "capacity_m3s": self.capacity,
            "capacity_source": self.capacity_source,
            "tolerance": self.tolerance,
            "steps_below_capacity_spilling": self.steps_below,
            "steps": self.steps,
            "avoidable_by_structure": dict(self.by_structure),
            "assumptions": ASSUMPTIONS,
        }


ASSUMPTIONS = [
    "capacity: the largest step-mean flow the plant received with every outlet open, unless given",
    "a spill while the plant runs within the tolerance of its capacity is unavoidable",
    "a spill while the plant runs below capacity is avoidable in full, upstream of any "
    "control too (optimistic for control)",
    "storage can shift water between capacity steps, so a controller may beat the floor by "
    "at most the storage it empties into spare capacity before them",
]


def floor_of(
    run: AllOpen,
    network: str,
    event: str,
    capacity: float | None = None,
    tolerance: float = DEFAULT_TOLERANCE,
) -> Floor:
    """The floor from an all-open series (:func:`all_open`) and the plant's capacity."""
    if capacity is not None and capacity <= 0.0:
        raise ValueError(f"capacity must be > 0 m3/s, got {capacity}")
    if not 0.0 <= tolerance < 1.0:
        raise ValueError(f"tolerance must be in [0, 1), got {tolerance}")
    cap = float(run.wwtp.max()) if capacity is None else float(capacity)
    source = "given" if capacity is not None else "peak of the all-open run"
    below = run.wwtp < (1.0 - tolerance) * cap
    by = {k: float(v[below].sum() * run.dt) for k, v in run.cso.items()}
    spilling = np.zeros(len(run.wwtp), dtype=bool)
    for v in run.cso.values():
        spilling |= v > 0.0
    return Floor(
        network=network,
        event=event,
        all_open=run.total,
        avoidable=float(sum(by.values())),
        capacity=cap,
        capacity_source=source,
        tolerance=tolerance,
        steps_below=int((below & spilling).sum()),
        steps=len(run.wwtp),
        by_structure=by,
    )


def event_floor(
    network: Network,
    event: str,
    workdir: Path,
    capacity: float | None = None,
    tolerance: float = DEFAULT_TOLERANCE,
) -> Floor:
    return floor_of(all_open(network, event, workdir), network.name, event, capacity, tolerance)


# --- the whole-event optimum ---------------------------------------------------------------------


class PlanFollower:
    """An MPC with the whole event ahead that solves every ``every`` steps (0: once) and follows
    its planned flows in between, as orifice settings at the present heads."""

    def __init__(self, network: Network, steps: int, every: int = 0, solver: str = "clarabel"):
        self.network = network
        self.horizon = steps
        self.every = every
        self.inner: MPCController = make_controller("mpc", network, horizon=steps, solver=solver)  # type: ignore[assignment]
        self.name = "mpc"
        self.solves = 0
        self.reset()

    def reset(self) -> None:
        self.inner.reset()
        self._plan: np.ndarray | None = None  # planned flows, steps x controlled outlets
        self._k0 = 0
        self._k = 0

    def _due(self) -> bool:
        if self._plan is None:
            return True
        j = self._k - self._k0
        return j >= len(self._plan) or (self.every > 0 and j % self.every == 0)

    def act(self, volumes: np.ndarray, t: float, forecast: ForecastWindow) -> Action:
        k, self._k = self._k, self._k + 1
        if self._due():
            action = self.inner.act(volumes, t, forecast)
            plan = self.inner.last_plan
            if plan is not None and plan.ok:
                self._plan, self._k0 = np.asarray(plan.u, dtype=float).copy(), k
                self.solves += 1
            return action
        assert self._plan is not None
        q = self._plan[k - self._k0]
        settings: dict[str, float] = {}
        applied = np.zeros(len(self.network.controlled))
        for jj, tk in enumerate(self.network.controlled):
            depth = tk.depth(float(volumes[self.network.tank_index[tk.name]]))
            full = tk.orifice.flow(1.0, depth)
            s = (
                1.0
                if q[jj] >= full * (1.0 - 1e-4)
                else tk.orifice.setting_for_flow(max(float(q[jj]), 0.0), depth)
            )
            settings[tk.orifice.name] = s
            applied[jj] = tk.orifice.flow(s, depth)
        # keep the MPC's internal state (pipe cells, last flows) moving with the plant
        self.inner._advance_cells(np.asarray(volumes, dtype=float))
        self.inner._remember(np.asarray(volumes, dtype=float), applied, forecast.mean, forecast.std)
        return Action(settings, {k2: float(v) for k2, v in zip(settings, q, strict=True)})


@dataclass(frozen=True)
class Optimum:
    result: SimulationResult
    every: int
    solves: int
    wall_s: float
    solver_s: float

    def to_dict(self) -> dict[str, Any]:
        k = self.result.kpis
        return {
            "every": self.every,
            "solves": self.solves,
            "wall_s": self.wall_s,
            "solver_s": self.solver_s,
            "total": k.total,
            "wwtp": k.wwtp,
        }


def event_optimum(
    network: Network, event: str, workdir: Path, every: int = 0, solver: str = "clarabel"
) -> Optimum:
    """The whole-event optimum of the internal model (perfect forecast) replayed in SWMM."""
    t0 = time.perf_counter()
    workdir.mkdir(parents=True, exist_ok=True)
    forecast = perfect_forecast(network, event, workdir)
    ctrl = PlanFollower(network, forecast.steps, every, solver)
    inp = write_event_copy(network.inp_path, workdir / f"{event}-optimum.inp", network.event(event))
    try:
        result = closed_loop(network, ctrl, inp, forecast, actual=forecast)
    finally:
        inp.unlink(missing_ok=True)
        inp.with_suffix(".rpt").unlink(missing_ok=True)
    result.params = {
        "network": network.name,
        "event": event,
        "controller": "optimum",
        "every": every,
        "solver": solver,
    }
    return Optimum(
        result,
        every,
        ctrl.solves,
        time.perf_counter() - t0,
        float(result.timings.get("solver_s", 0.0)),
    )


def distance(total: float, floor: Floor | float) -> Mapping[str, float]:
    """A total CSO's distance to the floor: m3 and % of the floor."""
    f = floor.floor if isinstance(floor, Floor) else float(floor)
    return {"to_floor": total - f, "to_floor_pct": 100.0 * (total - f) / f if f else 0.0}
