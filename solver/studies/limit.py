"""What control can reach on an event: the floor of its total CSO, and the whole-event optimum.

**The floor** (:func:`event_floor`) is a lower bound on the total CSO any control of the outlets
can reach, from the all-open run (every controlled outlet fully open, the ``static``
controller) and a relaxation of the network into one bucket:

- the overflow structures that are not tanks (pipe CSOs upstream of the tanks, Astlingen's
  P7-P10) spill what they spill all-open: control does not reach them;
- the tanks become one bucket holding their summed volume, fed by what entered them all-open
  (the plant's inflow + the tanks' spills + the change of their stored volume, step by step)
  and emptied into the plant at most at its capacity; the bucket's least spill is what the
  greedy policy spills (send all it can, as early as it can: keeping water back never lowers a
  later spill). Any controller's tank spills are at least that: it has the same inflows, no
  more storage and no larger outlet, and in addition must route water tank by tank.

The floor is that bound: the pipe CSOs + the bucket's spill. Its assumptions are stated with
every floor (:data:`ASSUMPTIONS`); where one fails (a pipe CSO fed back by a full tank, water
held in the pipes between tanks) the bound may be beaten by that much.

Beside it, ``below_capacity`` keeps the earlier estimate: what the all-open run spills while
the plant runs below ``(1 - tolerance) * capacity``. Controllers beat that estimate (they store
water while the plant is full and send it on later), so it is not a floor.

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
from solver.controllers import Action, MPCController, make_controller
from solver.forecast import ForecastWindow
from solver.network import Network
from solver.plant import SimulationResult, closed_loop, perfect_forecast
from solver.swmm import write_event_copy

#: Steps whose plant flow is within this fraction of the capacity count as "at capacity".
DEFAULT_TOLERANCE = 0.01


@dataclass(frozen=True)
class AllOpen:
    """The all-open run, step by step: mean flow to the plant and each structure's overflow
    rate (m3/s) over each step of ``dt`` s."""

    dt: float
    wwtp: np.ndarray
    cso: dict[str, np.ndarray]  # report label -> rate per step
    tanks: frozenset[str] = frozenset()  # the labels in ``cso`` that are tanks
    storage: np.ndarray | None = None  # the tanks' summed volume (m3) at each step boundary
    max_storage: float = 0.0  # their summed full volume, m3

    @property
    def total(self) -> float:
        return float(sum(v.sum() for v in self.cso.values()) * self.dt)

    def tank_inflow(self) -> np.ndarray:
        """The rate (m3/s) entering the tanks in each step: to the plant + spilled + stored."""
        if self.storage is None:
            raise ValueError("the all-open run has no storage series")
        spilled = sum((self.cso[k] for k in self.tanks), np.zeros(len(self.wwtp)))
        return np.asarray(self.wwtp + spilled + np.diff(self.storage) / self.dt)


def bucket_spill(
    inflow: np.ndarray, capacity: float, max_storage: float, stored: float, dt: float
) -> float:
    """The least volume (m3) a bucket of ``max_storage`` m3 holding ``stored`` spills when fed
    ``inflow`` (m3/s per step of ``dt`` s) and emptied at most at ``capacity`` m3/s."""
    s, spill = float(stored), 0.0
    for q in inflow:
        s = max(0.0, s + float(q) * dt - capacity * dt)
        if s > max_storage:
            spill += s - max_storage
            s = max_storage
    return spill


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
            volumes = sim.reader(volumes=[sim.index("NODE", t.name) for t in network.tanks])
            set_setting = sim.setter()
            stored = [float(sum(volumes()))]
            cum_w = [0.0]
            cum_f = [np.zeros(len(nodes))]
            for _ in range(n):
                for link in links:
                    set_setting(link, 1.0)
                running = swmm.advance(sim)
                cum_w.append(sim.total_inflow(plant))
                stored.append(float(sum(volumes())))
                f = sim.flooding(nodes)
                cum_f.append(np.array([f[node] for node in nodes]))
                if not running:
                    break
    finally:
        inp.unlink(missing_ok=True)
        inp.with_suffix(".rpt").unlink(missing_ok=True)
    w = np.diff(np.asarray(cum_w)) / dt
    f_rate = np.diff(np.vstack(cum_f), axis=0) / dt
    return AllOpen(
        dt,
        w,
        {label: f_rate[:, i] for i, (_, label, _) in enumerate(structures)},
        tanks=frozenset(t.name for t in network.tanks),
        storage=np.asarray(stored),
        max_storage=float(sum(t.max_volume for t in network.tanks)),
    )


@dataclass(frozen=True)
class Floor:
    """The floor of an event's total CSO (m3) with the figures it comes from."""

    network: str
    event: str
    all_open: float  # total CSO of the all-open run
    floor: float  # the bound: the pipe CSOs + the bucket's least spill
    capacity: float  # m3/s
    capacity_source: str
    storage: float  # the tanks' summed volume, m3
    upstream: float  # what the structures that are not tanks spill all-open
    tanks_all_open: float  # what the tanks spill all-open
    bucket: float  # the bucket's least spill
    below_capacity: float  # the earlier estimate: spilled while the plant is below capacity
    tolerance: float
    steps_below: int  # steps below capacity with a spill
    steps: int
    by_structure: dict[str, float] = field(default_factory=dict)  # label -> below capacity m3

    @property
    def avoidable(self) -> float:
        """What control can avoid at most: the all-open total less the floor."""
        return self.all_open - self.floor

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
            "storage_m3": self.storage,
            "upstream_of_control": self.upstream,
            "tanks_all_open": self.tanks_all_open,
            "tanks_bucket": self.bucket,
            "below_capacity": self.below_capacity,
            "below_capacity_by_structure": dict(self.by_structure),
            "tolerance": self.tolerance,
            "steps_below_capacity_spilling": self.steps_below,
            "steps": self.steps,
            "assumptions": ASSUMPTIONS,
        }


ASSUMPTIONS = [
    "capacity: the largest step-mean flow the plant received with every outlet open, unless "
    "given (Astlingen: T1's orifice at full depth)",
    "the overflow structures that are not tanks spill as they do all-open (no backwater from "
    "the tanks reaches them)",
    "the tanks' inflows are those of the all-open run (no backwater upstream); water held in "
    "the pipes between the tanks is not storage",
    "the tanks relaxed into one bucket of their summed volume, emptied into the plant at most "
    "at its capacity: any control of the outlets spills at least the bucket's least spill",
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
    if run.storage is None:
        raise ValueError("the all-open run has no storage series")
    cap = float(run.wwtp.max()) if capacity is None else float(capacity)
    source = "given" if capacity is not None else "peak of the all-open run"
    below = run.wwtp < (1.0 - tolerance) * cap
    by = {k: float(v[below].sum() * run.dt) for k, v in run.cso.items()}
    spilling = np.zeros(len(run.wwtp), dtype=bool)
    for v in run.cso.values():
        spilling |= v > 0.0
    upstream = float(sum(v.sum() for k, v in run.cso.items() if k not in run.tanks) * run.dt)
    bucket = bucket_spill(run.tank_inflow(), cap, run.max_storage, float(run.storage[0]), run.dt)
    return Floor(
        network=network,
        event=event,
        all_open=run.total,
        floor=upstream + bucket,
        capacity=cap,
        capacity_source=source,
        storage=run.max_storage,
        upstream=upstream,
        tanks_all_open=run.total - upstream,
        bucket=bucket,
        below_capacity=float(sum(by.values())),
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
        self.inner: MPCController = make_controller(  # type: ignore[assignment]
            "mpc", network, horizon=steps, solver=solver, skip_fill=0.0, formulation="paper"
        )  # no skip rule: the plan is followed between solves (its rollout would be N x N);
        # the paper's cost and model over the whole event (a tail would reach past its end)
        self.name = "mpc"
        self.reset()

    def reset(self) -> None:
        self.inner.reset()
        self.solves = 0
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
