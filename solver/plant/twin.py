"""The digital twin's plant: SWMM advanced one control step at a time by someone else's loop.

:func:`solver.plant.simulation.closed_loop` owns its loop: it asks a controller for settings at
every step. A digital twin turns this around: SWMM plays the real network, and the settings come
from
outside (the service's operations loop, read over REST). :class:`Plant` is that network:

- ``with Plant(network, event, workdir) as plant:`` writes the event's copy of the .inp (as
  :func:`solver.plant.simulation.run` does) and opens SWMM with the network's control step;
- :meth:`Plant.observe` reads the tanks (volume, depth), the controlled outlets' flows and the
  rain gauges' intensities at the present time :attr:`Plant.now` (an aware UTC datetime: the
  .inp's START_DATE/START_TIME, read as UTC, plus :attr:`Plant.time_s`);
- :meth:`Plant.apply` sets the controlled outlets (as the closed loop does: clipped to [0, 1],
  the previous setting where none is given, at first fully open);
- :meth:`Plant.advance` moves SWMM one control step; it answers whether another step is due;
- :meth:`Plant.finish` runs SWMM to its end and returns the same
  :class:`~solver.plant.simulation.SimulationResult` (KPIs, traces, timings, warnings) as the
  closed loop, so a twin run writes the same JSON as ``ccmpc simulate --json``.

Driven with the same controller and forecast as :func:`~solver.plant.simulation.run`, a Plant gives
the same KPIs to the last digit (tests/solver/test_twin.py).
"""

from __future__ import annotations

import contextlib
import math
import os
import time
import uuid
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from solver import swmm
from solver.controllers import Action
from solver.evaluation import TraceNames, compute_kpis
from solver.forecast import ForecastWindow
from solver.network import Network
from solver.plant.record import PlantIndex, Record, applier, continuity_of, series_of
from solver.plant.simulation import SimulationResult
from solver.swmm import read_report, write_event_copy

#: The name the applier gives in its errors (a NaN setting) and the result's ``controller``.
TWIN = "twin"


@dataclass(frozen=True)
class Reading:
    """What the plant's sensors show at one time."""

    time_s: float  # seconds after the event's start
    time: datetime  # aware UTC
    volume: dict[str, float]  # tank -> m3
    depth: dict[str, float]  # tank -> m (SWMM's node depth)
    flow: dict[str, float]  # controlled outlet -> m3/s
    rain: dict[str, float]  # rain gauge -> mm/h


def safe_settings(network: Network) -> dict[str, float]:
    """The network's safe rule's settings (:attr:`Network.safe_rule`, the settings the MPC
    controllers fall back to)."""
    return dict(network.safe_rule.settings)


class Plant:
    """SWMM as the real network, one control step at a time (a context manager; one per
    process, pyswmm's rule). Files go to ``workdir``: the event's .inp copy and its .rpt,
    removed on leaving unless ``keep_files``."""

    def __init__(
        self, network: Network, event: str, workdir: Path, *, keep_files: bool = False
    ) -> None:
        self.network = network
        self.event = event
        self.dt = float(network.dt)
        self.keep_files = keep_files
        tag = f"{TWIN}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        self.inp = Path(workdir) / f"{event}-{tag}.inp"
        self._workdir = Path(workdir)
        self._stack = contextlib.ExitStack()
        self._sim: swmm.Swmm | None = None
        self.step = 0  # control steps done; the present time is step * dt
        self.steps = 0  # control steps of the event (set on entering)
        self.start = datetime(1970, 1, 1, tzinfo=UTC)  # set on entering
        self.duration = 0.0
        self._running = True
        self._result: SimulationResult | None = None
        self._swmm_s = 0.0

    # -- the context -----------------------------------------------------------------------

    def __enter__(self) -> Plant:
        self._wall0 = time.perf_counter()
        self._workdir.mkdir(parents=True, exist_ok=True)
        write_event_copy(self.network.inp_path, self.inp, self.network.event(self.event))
        try:
            sim = self._stack.enter_context(swmm.open_swmm(self.inp))
            self._open(sim)
        except BaseException:
            self._stack.close()
            self._remove_files()
            raise
        return self

    def _open(self, sim: swmm.Swmm) -> None:
        net = self.network
        self._sim = sim
        sim.set_step(self.dt)
        self.duration = sim.duration
        self.steps = max(1, int(math.ceil(self.duration / self.dt - 1e-9)))
        start = sim.sim.start_time  # the .inp's START_DATE/START_TIME (naive: the model's clock)
        self.start = start.replace(tzinfo=UTC) if start.tzinfo is None else start.astimezone(UTC)
        self._plant = PlantIndex.of(sim, net)
        p = self._plant
        self._read = sim.reader(p.tanks, p.orifices, p.ctrl_tanks, p.structures)
        self._depths = sim.depth_reader(p.tanks)
        self._rain = sim.rain_reader(net.gauges)
        self._apply = applier(sim, p, net, TWIN)
        self._rec = Record.empty(net, self.steps, False)
        self._obs = np.full((self.steps + 1, p.columns), np.nan)
        self._obs[0] = self._read()
        self._applied: list[float] | None = None

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        try:
            self._stack.__exit__(exc_type, exc, tb)
        finally:
            self._sim = None
            self._remove_files()

    def _remove_files(self) -> None:
        if not self.keep_files:
            self.inp.unlink(missing_ok=True)
            self.inp.with_suffix(".rpt").unlink(missing_ok=True)

    def _open_sim(self) -> swmm.Swmm:
        if self._sim is None:
            raise RuntimeError("the plant is not open (use it as a context manager)")
        return self._sim

    # -- one step --------------------------------------------------------------------------

    @property
    def time_s(self) -> float:
        """Seconds after the event's start (``step * dt``)."""
        return self.step * self.dt

    @property
    def now(self) -> datetime:
        """The present model time, aware UTC."""
        return self.start + timedelta(seconds=self.time_s)

    def time_of(self, k: int) -> datetime:
        """The model time of control step ``k``, aware UTC."""
        return self.start + timedelta(seconds=k * self.dt)

    def volumes(self) -> np.ndarray:
        """The tank volumes now (m3, ``network.tanks`` order): what a controller is given."""
        self._open_sim()
        return self._obs[self.step, : len(self.network.tanks)].copy()

    def observe(self) -> Reading:
        """Every sensor now."""
        net = self.network
        row = self._obs[self.step]
        n_t, n_c = len(net.tanks), len(net.controlled)
        tanks = [t.name for t in net.tanks]
        return Reading(
            time_s=self.time_s,
            time=self.now,
            volume={n: float(v) for n, v in zip(tanks, row[:n_t], strict=True)},
            depth=dict(zip(tanks, self._depths(), strict=True)),
            flow={
                t.orifice.name: float(q)
                for t, q in zip(net.controlled, row[n_t : n_t + n_c], strict=True)
            },
            rain=dict(zip(net.gauges, self._rain(), strict=True)),
        )

    def apply(self, settings: Mapping[str, float]) -> dict[str, float]:
        """Set the controlled outlets for the step ahead; the settings in force (clipped to
        [0, 1]; an outlet not named keeps its setting). Applying again before :meth:`advance`
        replaces them."""
        self._open_sim()
        if self.step >= self.steps:
            raise RuntimeError(f"the event has {self.steps} control steps; all are done")
        applied = self._apply(dict(settings), self.time_s)
        self._applied = list(applied)
        names = [t.orifice.name for t in self.network.controlled]
        return dict(zip(names, self._applied, strict=True))

    def advance(self) -> bool:
        """Advance SWMM one control step; True while another control step is due."""
        sim = self._open_sim()
        if self.step >= self.steps or not self._running:
            return False
        if self._applied is None:  # nothing applied this step: the settings in force stay
            self.apply({})
        applied = self._applied
        assert applied is not None
        self._rec.add(self.step, self.time_s, _NO_ACTION, _NO_WINDOW, applied)
        s0 = time.perf_counter()
        self._running = swmm.advance(sim)
        self._swmm_s += time.perf_counter() - s0
        self.step += 1
        self._obs[self.step] = self._read()
        self._applied = None
        return self._running and self.step < self.steps

    # -- the end ---------------------------------------------------------------------------

    def finish(self, params: Mapping[str, Any] | None = None) -> SimulationResult:
        """Run SWMM to the model's end (steps not driven keep the settings in force), close it
        and return the KPIs, traces, timings and SWMM's warnings of the run. ``params`` become
        the result's parameters (default: network, controller "twin", inp)."""
        if self._result is not None:
            return self._result
        sim = self._open_sim()
        while self.advance():
            pass
        drained = 0
        while self._running:  # SWMM's end lies beyond the control steps (as closed_loop)
            self._running = swmm.advance(sim)
            drained += 1
        net = self.network
        nodes = [node for node, _, _ in net.structures()]
        flooding = sim.flooding(nodes)
        outfalls = sim.outfalls(nodes)
        wwtp = sim.total_inflow(self._plant.wwtp)
        self._stack.close()  # SWMM writes the report's summary on closing
        self._sim = None
        report = read_report(self.inp.with_suffix(".rpt"))
        if report.errors:
            errors = "; ".join(report.errors)
            raise swmm.SimulationError(f"SWMM reported errors for {self.inp}: {errors}")
        m = self.step
        series = series_of(net, self._plant, self._obs[: m + 1], self._rec, m, self.duration, None)
        traces = TraceNames(net).assemble(series, False)
        kpis = compute_kpis(net, flooding, wwtp, continuity_of(report), outfalls)
        kpis = kpis.with_spills(traces, self.dt)
        timings = {
            "wall_s": time.perf_counter() - self._wall0,
            "solver_s": 0.0,
            "swmm_s": self._swmm_s,
            "steps": float(m),
            "solves": 0.0,
        }
        warnings = list(report.warnings)
        if drained:
            warnings.append(
                f"simulation ran {drained} steps past the control horizon of {self.steps} steps"
            )
        given = dict(params) if params is not None else {}
        base = {"network": net.name, "controller": TWIN, "inp": str(self.inp)}
        self._result = SimulationResult(given or base, kpis, traces, timings, warnings)
        return self._result


#: What the record of a step is given for the controller's side: the twin has none.
_NO_ACTION = Action(settings={})
_NO_WINDOW = ForecastWindow(np.zeros((1, 0)), np.zeros((1, 0)))
