"""Operational plans: one MPC or CC-MPC solve from the present state and a stored forecast,
stored as a ``runs`` row of kind ``plan`` with the plan as its result."""

from __future__ import annotations

import re
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any

from pydantic import TypeAdapter
from sqlalchemy.orm import Session

from backend.services.errors import Invalid, NotFound
from solver.controllers import PLAN_CONTROLLERS, make_plan, plan_rows, volumes_from_depths
from solver.forecast import AlignmentError, ForecastWindow, align, lead_steps
from solver.network import Network
from storage import repository as repo
from storage.models import Forecast, ForecastKind, JobKind, Run


@dataclass(frozen=True)
class PlanInput:
    """What a plan is asked for (the API's ``PlanRequest``, or an ingest source's trigger)."""

    controller: str
    gamma: float
    horizon: int
    forecast_id: int | None = None  # default: the newest inflow forecast
    volumes: dict[str, float] | None = None  # the present state: volumes (m3) ...
    depths: dict[str, float] | None = None  # ... or depths (m)
    time: datetime | None = None  # default: the forecast's start
    previous_settings: dict[str, float] | None = None

    def stored_params(self, forecast_id: int) -> dict[str, Any]:
        """The plan row's ``params``: the request as JSON (the API's field order), with the
        forecast the plan used."""
        keys = (
            "forecast_id",
            "volumes",
            "depths",
            "time",
            "previous_settings",
            "controller",
            "gamma",
            "horizon",
        )
        as_json = _JSON.dump_python(self, mode="json")
        return {k: as_json[k] for k in keys} | {"forecast_id": forecast_id}


_JSON = TypeAdapter(PlanInput)


def _aware(t: datetime) -> datetime:
    return t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)


def plan_forecast(session: Session, forecast_id: int | None, network: str) -> Forecast:
    """The inflow forecast of ``network`` a plan uses: the one named (a rain forecast's derived
    inflow), or the newest by issue time (:func:`storage.repository.newest_issued`). A
    forecast of another network is refused (Invalid ``forecast_id``)."""
    if forecast_id is None:
        fc = repo.newest_issued(session, ForecastKind.INFLOW, network)
        if fc is None:
            raise Invalid(
                "forecast_id",
                f"no inflow forecast of network {network!r} is stored yet; upload one",
            )
        return fc
    found = repo.get_forecast(session, forecast_id)
    if found is None:
        raise NotFound(f"forecast {forecast_id} does not exist")
    if found.network != network:
        raise Invalid(
            "forecast_id",
            f"forecast {found.id} is a forecast of network {found.network!r}, not of {network!r}",
        )
    if found.kind == ForecastKind.INFLOW:
        return found
    derived = repo.derived_forecast(session, found.id)
    if derived is None:
        raise Invalid(
            "forecast_id",
            f"forecast {found.id} is a rain forecast whose inflow is not computed yet",
        )
    return derived


def plan_from_forecast(
    session: Session,
    network: Network,
    spec: PlanInput,
    *,
    stale_after_s: float,
    now: datetime | None = None,
) -> Run:
    """Solve and store one plan (the caller commits). Raises NotFound and Invalid. ``now``:
    the service clock's time, kept as the plan's ``made_at`` (its age is judged from it)."""
    fc = plan_forecast(session, spec.forecast_id, network.name)
    if (spec.volumes is None) == (spec.depths is None):
        raise Invalid("volumes", "give the present state as either volumes or depths")
    volumes = (
        spec.volumes
        if spec.volumes is not None
        else volumes_from_depths(network, _known_depths(network, spec.depths or {}))
    )
    ref = _aware(fc.reference_time) if fc.reference_time is not None else None
    t = _aware(spec.time) if spec.time is not None else ref
    if ref is None or t is None:
        raise Invalid("forecast_id", f"forecast {fc.id} has no reference time")
    try:
        # the rows of the horizon and the coarse tail (fewer real ones: a plan without the tail)
        known = spec.controller in PLAN_CONTROLLERS  # else make_plan refuses it below
        rows = plan_rows(spec.horizon, spec.controller) if known else spec.horizon
        aligned = align(lead_steps(ref, t, fc.dt), fc.steps, rows)
    except AlignmentError as exc:
        if exc.reason == "before":
            msg = f"{t.isoformat()} is before the forecast starts ({ref})"
        else:
            end = ref + timedelta(seconds=fc.steps * fc.dt)
            msg = f"the forecast ends at {end.isoformat()}; upload a newer one"
        raise Invalid("time", msg) from exc
    mean, std = repo.forecast_arrays(fc)
    try:
        plan = make_plan(
            network,
            volumes,
            ForecastWindow(mean[aligned.rows], std[aligned.rows]),
            controller=spec.controller,
            gamma=spec.gamma,
            horizon=spec.horizon,
            previous_settings=spec.previous_settings,
            covered=fc.steps - aligned.k,  # the forecast's rows from the plan's time
        )
    except ValueError as exc:
        msg = str(exc)
        head = msg.split(":")[0]
        raise Invalid(head if re.fullmatch(r"[a-z_]+(\.\w+)?", head) else "body", msg) from exc
    out = plan.to_dict()
    idx = aligned.rows[: (plan.planned_with or {}).get("rows", spec.horizon)]  # the rows read
    if aligned.covered < spec.horizon:
        out["warnings"].append(
            f"the forecast covers {aligned.covered} of the {spec.horizon} horizon steps; "
            "its last step is repeated"
        )
    old = _forecast_age(t, ref, stale_after_s)
    if old:  # also judged whenever the plan is read (plan_statuses), with the settings then
        out["warnings"].append(old)
    out["forecast_mean"] = {n: mean[idx, i].tolist() for i, n in enumerate(fc.inflows)}
    out["forecast_std"] = {n: std[idx, i].tolist() for i, n in enumerate(fc.inflows)}
    out["time"] = t.isoformat()
    if now is not None:
        out["made_at"] = _aware(now).isoformat()
    return repo.add_plan(
        session,
        controller=spec.controller,
        params=spec.stored_params(fc.id),
        forecast_id=fc.id,
        result=out,
        timings={"solve_s": plan.solve_time},
        network=network.name,
    )


# --- staleness: when a plan's settings should not be acted on -------------------------------------

FORECAST_AGE = "the forecast was issued "  # how the forecast-age warning starts


def _forecast_age(t: datetime, issued: datetime, stale_after_s: float) -> str | None:
    age = (t - issued).total_seconds()
    if age <= stale_after_s:
        return None
    return f"{FORECAST_AGE}{age / 3600:.1f} h before this plan"


@dataclass(frozen=True)
class PlanStatus:
    """What a plan's answer says about its freshness: ``warnings`` (the solve's, then every
    reason the plan is stale) and ``stale`` (there is such a reason)."""

    warnings: list[str]
    stale_reasons: list[str]

    @property
    def stale(self) -> bool:
        return bool(self.stale_reasons)


def plan_statuses(
    session: Session,
    runs: list[Run],
    stale_after_s: float,
    now: datetime | None = None,
    observation_max_age_s: float | None = None,
) -> list[PlanStatus]:
    """Each plan's :class:`PlanStatus` (two queries for any number of plans). A plan is stale
    when a newer forecast exists by issue time (the same time and stored later: a re-issue; a
    late arrival with an older time is not newer, whatever its id), when its inputs were older
    than the configured ages at the plan's time (its forecast issued more than
    ``stale_after_s`` before; a tank's state an estimate or observed more than
    ``observation_max_age_s`` before), or when it was made more than ``stale_after_s`` before
    ``now`` (the service clock; default: the wall clock); each reason is one of its warnings,
    so the flag and the warnings always agree."""
    now = _aware(now or datetime.now(UTC))
    # the newest forecast of each plan's network (one query per network on the page)
    newest_of = {
        n: repo.newest_issued(session, ForecastKind.INFLOW, n)
        for n in sorted({r.network for r in runs})
    }
    issued = repo.issue_times(session, [r.forecast_id for r in runs if r.forecast_id])
    out = []
    for run in runs:
        res = run.result or {}
        # the forecast's age is judged now, with today's stale_after_s (not the stored text)
        warnings = [w for w in res.get("warnings", []) if not w.startswith(FORECAST_AGE)]
        reasons = []
        ref = issued.get(run.forecast_id or 0)
        newest = newest_of[run.network]
        if ref is not None and res.get("time"):
            old = _forecast_age(
                _aware(datetime.fromisoformat(res["time"])), _aware(ref), stale_after_s
            )
            if old:
                reasons.append(old)
        if (
            newest is not None
            and newest.reference_time is not None
            and (
                ref is None
                or (_aware(newest.reference_time), newest.id) > (_aware(ref), run.forecast_id or 0)
            )
        ):
            reasons.append(
                f"a newer forecast exists (forecast {newest.id}, issued "
                f"{_aware(newest.reference_time).isoformat()}); make a new plan"
            )
        if observation_max_age_s is not None:
            reasons += _old_state(res.get("state") or {}, observation_max_age_s)
        made_at = res.get("made_at")
        made_time = _aware(datetime.fromisoformat(made_at)) if made_at else _aware(run.created_at)
        made = (now - made_time).total_seconds()
        if made > stale_after_s:
            reasons.append(f"this plan was made {made / 3600:.1f} h ago")
        out.append(PlanStatus(warnings + reasons, reasons))
    return out


def _old_state(state: dict[str, Any], max_age_s: float) -> list[str]:
    """A reason per tank whose state (a plan of the operations loop) was not a young enough
    observation at the plan's time."""
    out = []
    for tank, st in state.items():
        age = st.get("age_s")
        if st.get("source") == "estimated":
            out.append(f"the state of {tank} was an estimate, not an observation")
        elif isinstance(age, int | float) and age > max_age_s:
            out.append(f"the observation of {tank} was {age / 60:.0f} min old")
    return out


def plan_status(
    session: Session,
    run: Run,
    stale_after_s: float,
    now: datetime | None = None,
    observation_max_age_s: float | None = None,
) -> PlanStatus:
    return plan_statuses(session, [run], stale_after_s, now, observation_max_age_s)[0]


def _known_depths(network: Network, depths: dict[str, float]) -> dict[str, float]:
    known = {t.name for t in network.tanks}
    for name in depths:
        if name not in known:
            raise Invalid(f"depths.{name}", f"unknown tank {name!r}; known: {sorted(known)}")
    return depths


def latest_plan(session: Session, network: str | None = None) -> Run:
    """The plan made last (of ``network``; None: of any network)."""
    run = repo.newest_plan(session, network)
    if run is None:
        of = "" if network is None else f" for network {network!r}"
        raise NotFound(f"no plan has been made yet{of}")
    return run


def get_plan(session: Session, plan_id: int) -> Run:
    run = repo.get_run(session, plan_id)
    if run is None or run.kind != JobKind.PLAN:
        raise NotFound(f"plan {plan_id} does not exist")
    return run


def state_from_latest(session: Session, network: Network, latest: bool) -> dict[str, float]:
    """The state a scheduled plan starts from: the previous plan's starting volumes
    (``latest``), else empty tanks."""
    if latest:
        last = repo.newest_plan(session, network.name)
        if last is not None and last.params.get("volumes"):
            return {k: float(v) for k, v in last.params["volumes"].items()}
    return {t.name: 0.0 for t in network.tanks}
