"""What a worker process does with one job: it gets only the job's id, reloads what it needs from
the database, runs it, writes progress while it runs and the result in one transaction at the
end (or the failure with its reason). Each job runs in a fresh process, so one SWMM simulation
per process and a cancel or a crash cannot leave SWMM state behind.

Job kinds (the ``kind`` column of ``runs``):

- ``run``: a closed-loop simulation (:func:`solver.plant.simulation.run`), optionally steered by an
  uploaded inflow forecast instead of the synthetic one;
- ``runoff``: a rain forecast turned into an inflow forecast through the SWMM model's run-off;
  the new inflow forecast is stored with ``parent_id`` pointing at the rain forecast.
"""

from __future__ import annotations

import json
import logging
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from backend.services.errors import Invalid
from backend.services.forecasts import event_forecast
from solver.forecast import InflowForecast
from solver.network import Network
from solver.plant import RunParams, SimulationResult, json_safe, shared_network
from solver.plant import run as simulate
from storage import repository as repo
from storage.db import make_engine, session_factory
from storage.models import Forecast, ForecastKind, JobKind, Run

Sessions = sessionmaker[Session]

log = logging.getLogger("ccmpc.worker")
PROGRESS_EVERY_S = 0.5


class JobError(RuntimeError):
    """A job that cannot run as given; the message is stored as the job's error."""


def forecast_for_event(
    network: Network, fc: Forecast, event: str
) -> tuple[InflowForecast, list[str]]:
    """:func:`backend.services.forecasts.event_forecast`, failing as a job (JobError)."""
    try:
        return event_forecast(network, fc, event)
    except Invalid as exc:
        raise JobError(exc.message) from exc


class _Progress:
    """Writes progress to the run's row at most every PROGRESS_EVERY_S seconds."""

    def __init__(self, sessions: Sessions, run_id: int, attempt: int | None) -> None:
        self.sessions, self.run_id, self.attempt, self.last = sessions, run_id, attempt, 0.0

    def __call__(self, done: float, total: float) -> None:
        now = time.monotonic()
        if now - self.last < PROGRESS_EVERY_S and done < total:
            return
        self.last = now
        with self.sessions.begin() as s:
            row = repo.current_attempt(s, self.run_id, self.attempt)
            if row is not None:
                repo.set_progress(s, row, 100.0 * done / total if total > 0 else 0.0, done)


def _run_closed_loop(session_maker: Sessions, run: Run, workdir: Path, attempt: int | None) -> None:
    params = RunParams.from_dict(run.params)
    forecast, warnings = run_forecast(session_maker, run)
    result: SimulationResult = simulate(
        params, workdir, _Progress(session_maker, run.id, attempt), forecast=forecast
    )
    store_result(session_maker, run.id, attempt, result, warnings)


def run_forecast(session_maker: Sessions, run: Run) -> tuple[InflowForecast | None, list[str]]:
    """The uploaded forecast a run is steered by (None: the synthetic one)."""
    if run.forecast_id is None:
        return None, []
    params = RunParams.from_dict(run.params)
    with session_maker() as s:
        fc = repo.get_forecast(s, run.forecast_id)
        if fc is None:
            raise JobError(f"forecast {run.forecast_id} does not exist")
        network = shared_network(params.network)
        return forecast_for_event(network, fc, params.event_on(network))


def store_result(
    session_maker: Sessions,
    run_id: int,
    attempt: int | None,
    result: SimulationResult,
    warnings: list[str],
) -> bool:
    """KPIs, timings and traces in one transaction, if the job is still this attempt's."""
    traces = {k: np.asarray(v, dtype=float) for k, v in result.traces.items()}
    summary = result.to_dict()  # KPIs and timings JSON-safe (NaN -> None)
    kpis, timings = summary["kpis"], summary["timings"]
    with session_maker.begin() as s:
        row = repo.current_attempt(s, run_id, attempt)
        if row is None:
            return False  # cancelled or re-run meanwhile: keep nothing
        repo.save_result(s, row, kpis=kpis, timings=timings, traces=traces)
        row.result = {"warnings": list(result.warnings) + warnings}
    return True


def remote_run(params: dict[str, Any], forecast: InflowForecast | None) -> SimulationResult:
    """A closed loop on a dask worker: no database there, the service stores the result.

    SWMM files go to the worker's temporary directory (the perfect-forecast cache too)."""
    import tempfile

    workdir = Path(tempfile.gettempdir()) / "ccmpc-dask"
    return simulate(RunParams.from_dict(params), workdir, forecast=forecast)


def _run_runoff(session_maker: Sessions, run: Run, workdir: Path, attempt: int | None) -> None:
    from backend.runoff import chain as runoff_chain
    from backend.runoff.state import initial_state
    from solver.plant import RainForecast, rain_to_inflow

    network = shared_network(run.params.get("network", "astlingen"))
    with session_maker() as s:
        rain = repo.get_forecast(s, run.forecast_id) if run.forecast_id is not None else None
        if rain is None or rain.kind != ForecastKind.RAIN:
            raise JobError(f"rain forecast {run.forecast_id} does not exist")
        mean, std = repo.forecast_arrays(rain)
        members = repo.forecast_members(rain)
        if members is None:
            members = mean[None]
        has_std = bool(rain.meta.get("has_std"))
        ref = rain.reference_time
        forecast_hash, name = rain.content_hash, rain.name
        # the network's state at the issue time (backend/runoff/state.py)
        initial, state_meta = initial_state(
            s, rain.network, tuple(rain.inflows), ref, float(rain.dt), run.params
        )
        save = runoff_chain.save_target(  # the state for the next conversion
            run.params, rain.network, ref, rain.steps * float(rain.dt), float(rain.dt), rain.id
        )
    start = ref.replace(tzinfo=None) if ref is not None else None
    inflow = rain_to_inflow(
        network,
        RainForecast(
            gauges=tuple(rain.inflows),
            intensity=members,
            std=std if has_std else None,
            dt=float(rain.dt),
            start=start,
        ),
        workdir,
        initial,
        (save.offset_s, save.tmp) if save is not None else None,
    )
    raw = json.dumps(
        {
            "derived_from": forecast_hash,
            "method": "swmm-runoff",
            "version": 1,
            "initial_state": initial.label,
        }
    ).encode()
    with session_maker.begin() as s:
        row = repo.current_attempt(s, run.id, attempt)
        if row is None:
            runoff_chain.discard(save)
            return
        state_meta |= runoff_chain.keep(save)
        fc, _ = repo.add_forecast(
            s,
            raw=raw,
            source="rain",
            kind=ForecastKind.INFLOW,
            inflows=inflow.names,
            mean=inflow.mean,
            std=inflow.std,
            dt=inflow.dt,
            name=f"inflow from {name}" if name else f"inflow from rain forecast {rain.id}",
            media_type="application/json",
            reference_time=ref,
            meta=json_safe(dict(inflow.meta, **state_meta, rain_forecast_id=run.forecast_id)),
            parent_id=run.forecast_id,
            network=run.network,
        )
        repo.save_result(s, row, kpis={}, timings={}, traces={})
        row.result = {"forecast_id": fc.id}


KINDS: dict[str, Callable[[Sessions, Run, Path, int | None], None]] = {
    JobKind.RUN: _run_closed_loop,
    JobKind.RUNOFF: _run_runoff,
}


def execute(database_url: str, run_id: int, workdir: str, attempt: int | None = None) -> None:
    """Entry point of a worker process: run job ``run_id`` to done or failed."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s worker %(message)s")
    engine = make_engine(database_url)
    sessions = session_factory(engine)
    with sessions() as s:
        run = repo.get_run(s, run_id)
        if run is None:
            return
        s.expunge(run)
    try:
        handler = KINDS.get(run.kind)
        if handler is None:
            raise JobError(f"unknown job kind {run.kind!r}")
        wd = Path(workdir)
        wd.mkdir(parents=True, exist_ok=True)
        handler(sessions, run, wd, attempt)
    except BaseException as exc:  # the reason is stored, whatever it was
        reason = f"{type(exc).__name__}: {exc}"
        log.info("job %s failed: %s\n%s", run_id, reason, traceback.format_exc())
        with sessions.begin() as s:
            repo.fail_attempt(s, run_id, attempt, reason)
    finally:
        engine.dispose()
