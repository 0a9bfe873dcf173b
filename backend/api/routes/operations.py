"""Live operations: the settings in force, their history, overrides and applied settings
(:mod:`backend.operations.service`)."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Request
from fastapi.responses import StreamingResponse

from backend.alarms.applied import record_applied
from backend.api.deps import (
    IdPath,
    Limit,
    NetworkQuery,
    NetworksDep,
    OffsetQuery,
    Operator,
    Reader,
    SessionDep,
    SessionMakerDep,
    SettingsDep,
)
from backend.api.schemas import ErrorOut
from backend.operations import events as step_events
from backend.operations import service
from backend.operations.clock import ServiceNow
from backend.operations.schemas import AppliedRequest, OverrideRequest
from solver.network import Network
from storage.repository import operations as ops_repo

router = APIRouter(prefix="/operations", tags=["operations"])


async def ops_network(
    networks: NetworksDep, settings: SettingsDep, network: NetworkQuery = None
) -> Network:
    """``?network=``, else the operations network, else the default one."""
    return networks.get(network if network is not None else settings.operations.network)


OpsNetwork = Annotated[Network, Depends(ops_network)]


@router.get("/current")
def current(
    session: SessionDep,
    net: OpsNetwork,
    now: ServiceNow,
    settings: SettingsDep,
    _: Reader,
) -> dict[str, Any]:
    """The settings in force now: the newest control step's until its `valid_until`; past it,
    or before the first step, the network's safe rule (`source` "fallback", `expired` true).
    `safe_rule` names that rule (`rule`, `label`, `title` with its settings, and per flow limit
    the flow it passes with every tank full). Overrides in force hold their outlets.
    `fill_limit_pct` is the `[alarms] fill_pct` above which a tank's fill raises `fill_high`
    (the Now page marks a tank "high" there). `gateways`: each gateway of `[alarms] gateways`
    with its last contact (wall time), its age and whether it is past `gateway_silent_s`."""
    watched = service.gateways(
        session,
        net,
        settings.alarms.gateways,
        settings.alarms.gateway_silent_s,
        datetime.now(UTC),
    )
    return service.current(session, net, now) | {
        "fill_limit_pct": settings.alarms.fill_pct,
        "gateways": watched,
    }


@router.get(
    "/events",
    response_class=StreamingResponse,
    responses={
        200: {
            "content": {"text/event-stream": {"schema": {"type": "string"}}},
            "description": "server-sent events: `step` events, each one line of JSON",
        }
    },
)
def events(
    request: Request,
    net: OpsNetwork,
    sessions: SessionMakerDep,
    settings: SettingsDep,
    _: Reader,
) -> StreamingResponse:
    """Each new control step of the network as it is made (server-sent events,
    `text/event-stream`; the same read permission as `/operations/current`: a token or a
    person's session). First `retry: 3000`, then the newest step (if any) and every new one as
    `event: step` with `id:` the step's id and `data:` one line of JSON (`network`, `step_id`,
    `time`, `valid_until`, `source`, `settings`, `plan_id`, `fallback_reason`); a comment
    line every 15 s while nothing happens. The stream ends after `[operations] events_max_s`
    (300 s) or when the service stops: connect again (an EventSource does so by itself after
    `retry` ms). A step is only pushed by the instance whose loop made it: a client keeps
    polling `/operations/current` as well, less often (docs/dashboard.md)."""
    hub: step_events.StepEvents = request.app.state.step_events
    stopping = getattr(request.app.state, "stopping", None) or (lambda: False)

    def newest() -> dict[str, Any] | None:
        with sessions() as session:
            step = ops_repo.last_step(session, net.name)
            return step_events.row_event(step) if step is not None else None

    return StreamingResponse(
        step_events.stream(
            hub, net.name, newest, stopping=stopping, max_s=settings.operations.events_max_s
        ),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"},
    )


@router.get("/history")
def history(
    session: SessionDep,
    net: OpsNetwork,
    now: ServiceNow,
    _: Reader,
    limit: Limit = 50,
    offset: OffsetQuery = 0,
) -> dict[str, Any]:
    """Control steps (newest first, each with `missed_before`: the steps with no row before
    it), the gaps, applied settings and overrides; each list paged by `limit` and `offset`."""
    return service.history(session, net, now, limit, offset)


@router.get("/overrides")
def list_overrides(
    session: SessionDep,
    net: OpsNetwork,
    now: ServiceNow,
    _: Reader,
    limit: Limit = 50,
    offset: OffsetQuery = 0,
) -> dict[str, Any]:
    page = service.history(session, net, now, limit, offset)["overrides"]
    return {"items": page["items"], "total": page["total"], "limit": limit, "offset": offset}


@router.post(
    "/overrides",
    status_code=201,
    responses={409: {"model": ErrorOut, "description": "the replay clock is not set"}},
)
def add_override(
    body: OverrideRequest,
    session: SessionDep,
    net: OpsNetwork,
    now: ServiceNow,
    who: Operator,
) -> dict[str, Any]:
    """Hold `outlet` at `setting` from now for `duration_s` (service clock): the next plans
    keep it fixed in the optimization and the settings in force show it."""
    row = service.add_override(
        session,
        net,
        now,
        outlet=body.outlet,
        setting=body.setting,
        duration_s=body.duration_s,
        reason=body.reason,
        by=who.by,
    )
    session.commit()
    return service.override_out(row, now)


@router.delete(
    "/overrides/{override_id}",
    responses={404: {"model": ErrorOut}, 409: {"model": ErrorOut}},
)
def cancel_override(
    override_id: IdPath, session: SessionDep, now: ServiceNow, who: Operator
) -> dict[str, Any]:
    """End an override now (it stays in the history, cancelled)."""
    row = service.cancel_override(session, override_id, now, who.by)
    session.commit()
    return service.override_out(row, now)


@router.post("/applied", status_code=201)
def add_applied(
    body: AppliedRequest,
    session: SessionDep,
    settings: SettingsDep,
    net: OpsNetwork,
    who: Operator,
    now: ServiceNow,
) -> dict[str, Any]:
    """What was actually applied at `time` (logged with who sent it: token:NAME or user:NAME);
    a `time` more than `[operations] max_future_s` ahead of the service clock, before 1970 or,
    with `max_past_s`, older than that is refused (422 on `time`). An outlet further than
    `[alarms] applied_tolerance` from the setting in force at `time` raises `applied_off` for
    it (a later record within the tolerance clears it). Each of `problems` (what the sender saw
    go wrong at an actuator: `write_failed`, `feedback_off`, `no_feedback`) is stored with the
    record and raises `actuator_fault` for its outlet (a later record naming the outlet
    without a problem clears it); a record may then have no `settings`."""
    row = record_applied(
        session,
        settings,
        net,
        now,
        time=body.time,
        applied=body.settings,
        note=body.note,
        by=who.by,
        bounds=settings.operations.time_bounds(now or datetime.now(UTC)),
        problems=[p.model_dump() for p in body.problems],
    )
    session.commit()
    return service.applied_out(row)
