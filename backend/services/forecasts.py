"""Forecasts: an upload (or an ingested file) parsed, validated and stored; the inflow derived
from a rain forecast; an inflow forecast aligned to the event a run simulates."""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from datetime import UTC, datetime
from typing import Any, NamedTuple

import numpy as np
from sqlalchemy.orm import Session

from backend.services.errors import Invalid, NotFound
from backend.services.forecast_netcdf import parse_netcdf_upload
from solver import formats as uploads
from solver.forecast import AlignmentError, InflowForecast, align, lead_steps
from solver.network import Network
from storage import repository as repo
from storage.models import Forecast, ForecastKind, JobKind, Run, RunStatus

_MEDIA_TYPES = {
    "json": "application/json",
    "netcdf": "application/x-netcdf",
    "pi-xml": "application/xml",
}


class Stored(NamedTuple):
    forecast: Forecast
    created: bool  # False: an identical file was already stored (that forecast is returned)
    job: Run | None  # rain: the run-off job that makes its inflow forecast


def safe_name(name: str) -> str:
    """A file name without directories or control characters, at most 200 characters."""
    base = re.split(r"[\\/]", name)[-1]
    base = re.sub(r"[^\w.\- ]", "_", base).strip(" .")
    return base[:200]


def display_name(name: str) -> str:
    """A name given with an upload, kept as typed (shown as uploaded): only control
    characters go and runs of white space become one space; at most 200 characters."""
    return " ".join(re.sub(r"[\x00-\x1f\x7f]", " ", name).split())[:200]


def get_forecast(session: Session, forecast_id: int) -> Forecast:
    fc = repo.get_forecast(session, forecast_id)
    if fc is None:
        raise NotFound(f"forecast {forecast_id} does not exist")
    return fc


def derived_inflow(session: Session, fc: Forecast) -> Forecast | None:
    """The inflow forecast computed from rain forecast ``fc`` (None: not yet, or ``fc`` is an
    inflow forecast)."""
    return repo.derived_forecast(session, fc.id)


def store_upload(
    session: Session,
    network: Network,
    *,
    data: bytes,
    media_type: str,
    filename: str,
    kind: str,
    source: str,
    name: str,
    min_steps: int,
    load_as: str | None = None,
    mapping: uploads.NameMap = uploads.NO_MAP,
    runoff: dict[str, Any] | None = None,
    limits: uploads.Limits = uploads.DEFAULT_LIMITS,
    isolation: uploads.Isolation = uploads.DEFAULT_ISOLATION,
) -> Stored:
    """Parse, validate and store one forecast (the caller commits); a rain forecast gets its
    run-off job queued (again, if the last one failed or was cancelled). The forecast belongs
    to ``network``; ``load_as`` is what a job loads that network from (default: its name);
    ``runoff``: the run-off job's starting-state params (``Settings.runoff_params``);
    ``limits``: the most the file may declare; ``isolation``: the NetCDF reader's child process
    (``Settings.limits``).

    Raises :class:`Invalid` (``loc`` ``file``) with the parser's problems."""
    try:
        fmt = uploads.detect_format(data, media_type, filename)
        meta: dict[str, Any]
        if fmt == "netcdf":  # NetCDF-CF (solver/formats/netcdf.py)
            names, mean, std, reference_time, members, meta = parse_netcdf_upload(
                network, data, kind, min_steps, limits, isolation
            )
        elif kind == ForecastKind.INFLOW:
            parsed = uploads.parse_inflow(
                data,
                inflows=[w.name for w in network.inflows],
                fmt=fmt,
                min_steps=min_steps,
                dt=network.dt,
                mapping=mapping,
                limits=limits,
            )
            mean, std, names = parsed.mean, parsed.std, parsed.names
            reference_time = parsed.reference_time
            members = None
            meta = {"layout": parsed.layout, **parsed.meta}
        else:
            rain = uploads.parse_rain(
                data,
                gauges=network.gauges,
                fmt=fmt,
                min_steps=min_steps,
                dt=network.dt,
                mapping=mapping,
                limits=limits,
            )
            names = rain.gauges
            reference_time = rain.reference_time
            mean = rain.intensity.mean(axis=0)
            std = rain.std if rain.std is not None else np.zeros_like(mean)
            members = rain.intensity if rain.intensity.shape[0] > 1 else None
            meta = {
                "layout": rain.layout,
                "members": int(rain.intensity.shape[0]),
                "has_std": rain.std is not None,
                "unit": "mm/h",
                **rain.meta,
            }
    except uploads.UploadError as exc:
        raise Invalid.of([p.to_dict() for p in exc.problems], "file", str(exc)) from exc
    shown = display_name(name) if name.strip() else safe_name(filename)  # a typed name as typed
    try:
        fc, created = _add(
            session,
            network,
            data,
            kind=kind,
            source=source,
            names=names,
            mean=mean,
            std=std,
            fmt=fmt,
            name=shown,
            reference_time=reference_time,
            meta=meta,
            members=members,
        )
    except repo.OtherNetwork as exc:
        raise Invalid.of([{"msg": str(exc), "field": "network"}], "query", str(exc)) from exc
    job = None
    if kind == ForecastKind.RAIN:
        job = repo.runoff_job(session, fc.id)
        if job is None or job.status in (RunStatus.FAILED, RunStatus.CANCELLED):
            job = repo.create_run(
                session,
                kind=JobKind.RUNOFF,
                controller="static",
                params={"network": load_as or network.name, **(runoff or {})},
                forecast_id=fc.id,
                network=network.name,
            )
    return Stored(fc, created, job)


def _add(
    session: Session,
    network: Network,
    data: bytes,
    *,
    kind: str,
    source: str,
    names: Sequence[str],
    mean: np.ndarray,
    std: np.ndarray,
    fmt: str,
    name: str,
    reference_time: datetime | None,
    meta: dict[str, Any],
    members: np.ndarray | None,
) -> tuple[Forecast, bool]:
    return repo.add_forecast(
        session,
        raw=data,
        source=source,
        kind=kind,
        inflows=names,
        mean=mean,
        std=std,
        dt=float(network.dt),
        name=name,
        # what the file was read as, not what the client called it (served back by /raw)
        media_type=_MEDIA_TYPES.get(fmt, "text/csv"),
        reference_time=reference_time,
        meta=meta,
        members=members,
        network=network.name,
    )


def event_forecast(network: Network, fc: Forecast, event: str) -> tuple[InflowForecast, list[str]]:
    """An uploaded inflow forecast as the controller's forecast over ``event``'s simulation.

    Row k of the result is the step starting k dt after the event's start. The forecast must
    start at or before the event (earlier rows are dropped) on the same 300 s grid; past its
    end the last row is repeated (persistence), which is reported as a warning.
    Raises :class:`Invalid` for ``forecast_id``.
    """
    if fc.network != network.name:
        raise Invalid(
            "forecast_id",
            f"forecast {fc.id} is a forecast of network {fc.network!r}, not of {network.name!r}",
        )
    mean, std = repo.forecast_arrays(fc)
    names = [w.name for w in network.inflows]
    if list(fc.inflows) != names:
        raise Invalid(
            "forecast_id",
            f"forecast {fc.id} covers inflows {fc.inflows}, the network needs {names}",
        )
    if fc.dt != network.dt:
        raise Invalid(
            "forecast_id",
            f"forecast {fc.id} has step {fc.dt} s, the network's step is {network.dt}",
        )
    start = network.event(event).start.replace(tzinfo=UTC)
    ref = fc.reference_time  # aware UTC (storage.models.UTCDateTime)
    if ref is None:
        raise Invalid("forecast_id", f"forecast {fc.id} has no reference time")
    steps = int(math.ceil(network.event(event).duration_s / network.dt))
    try:
        aligned = align(lead_steps(ref, start, fc.dt), mean.shape[0], steps, on_grid=True)
    except AlignmentError as exc:
        if exc.reason == "ended":
            msg = f"forecast {fc.id} ends before the event {event} starts"
        else:
            msg = (
                f"forecast {fc.id} starts at {ref.isoformat()}; a run of {event} needs a "
                f"forecast starting at or before {start.isoformat()} on the {fc.dt:g} s grid"
            )
        raise Invalid("forecast_id", msg) from exc
    warnings = []
    if aligned.persisted:
        warnings.append(
            f"forecast {fc.id} covers {aligned.covered} of the event's {steps} steps; "
            "its last row is repeated after that"
        )
    meta = {"forecast_id": fc.id, "source": fc.source}
    k0 = aligned.k
    return InflowForecast(tuple(names), mean[k0:], std[k0:], fc.dt, 0.0, meta), warnings
