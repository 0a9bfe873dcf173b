"""Closed-loop runs and the jobs behind them: create (validated, with the forecast check the
worker will make), look up, cancel, and compare finished runs."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy.orm import Session

from backend.services.errors import Conflict, Invalid, NotFound
from backend.services.forecasts import event_forecast
from solver.controllers import CONTROLLERS
from solver.evaluation import KPIs, Report, Scenario, build_report, controller_label
from solver.network import Network
from solver.plant import ParamError, RunParams
from storage import repository as repo
from storage.models import RUNNER_KINDS, ForecastKind, JobKind, Run, RunStatus


def param_error(exc: ParamError) -> Invalid:
    """A :meth:`RunParams.validate` failure as a problem with its field."""
    return Invalid(exc.field, str(exc))


def validate_run(
    session: Session, network: Network, params: RunParams, forecast_id: int | None
) -> None:
    """Raise :class:`Invalid` unless ``params`` (and the forecast, if any) can run."""
    try:
        params.validate(network)
    except ParamError as exc:
        raise param_error(exc) from exc
    if forecast_id is None:
        return
    fc = repo.get_forecast(session, forecast_id)
    if fc is None:
        raise Invalid("forecast_id", f"forecast {forecast_id} does not exist")
    if fc.kind != ForecastKind.INFLOW:
        raise Invalid("forecast_id", f"forecast {fc.id} is a {fc.kind} forecast")
    if not CONTROLLERS[params.controller].uses_forecast:
        raise Invalid("forecast_id", f"{params.controller} does not use a forecast")
    event_forecast(network, fc, params.event_on(network))  # the worker's check, now


def create_run(
    session: Session, network: Network, params: RunParams, forecast_id: int | None = None
) -> Run:
    """Queue one closed-loop simulation on ``network`` (the caller commits and wakes the
    runner); the event left at the default becomes the network's default event."""
    params = params.for_network(network)
    validate_run(session, network, params, forecast_id)
    return repo.create_run(
        session,
        kind=JobKind.RUN,
        controller=params.controller,
        params=params.to_dict(),
        event=params.event,
        forecast_id=forecast_id,
        network=network.name,
    )


def get_run(session: Session, run_id: int) -> Run:
    run = repo.get_run(session, run_id)
    if run is None or run.kind != JobKind.RUN:
        raise NotFound(f"run {run_id} does not exist")
    return run


def get_job(session: Session, job_id: int) -> Run:
    """A run or run-off job (the runner's kinds)."""
    run = repo.get_run(session, job_id)
    if run is None or run.kind not in RUNNER_KINDS:
        raise NotFound(f"job {job_id} does not exist")
    return run


def cancel_job(session: Session, run: Run) -> Run:
    """Cancel a queued job now, or ask the runner to stop a running one (the caller commits
    and wakes the runner). Raises :class:`Conflict` for a finished job."""
    if not repo.request_cancel(session, run):
        raise Conflict(f"job {run.id} is {run.status}")
    return run


def scenario(run: Run | None, label: str) -> Scenario:
    """One column of a paper-style table: a finished run's KPIs, else why there are none."""
    if run is None:
        return Scenario(label, "?", None, error="member missing")
    kpis = KPIs.from_dict(run.kpis) if run.status == RunStatus.DONE and run.kpis else None
    error = None if kpis is not None else (run.error or run.status)
    return Scenario(label, run.controller, kpis, params=dict(run.params), error=error)


def compare(session: Session, run_ids: Sequence[int]) -> Report:
    """The paper-style tables across runs; the first is the reference. Raises NotFound."""
    cols = []
    seen: set[str] = set()
    for rid in run_ids:
        run = get_run(session, rid)
        # "#4 MPC": the dashboard's run label (the paper's controller names)
        label = run.label or f"#{run.id} {controller_label(run.controller)}"
        if label in seen:
            label = f"{label} (#{run.id})"
        seen.add(label)
        cols.append(scenario(run, label))
    return build_report(cols, title="Comparison")
