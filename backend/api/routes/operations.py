"""Live operations: the settings in force, their history, overrides and applied settings
(:mod:`backend.operations.service`)."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Any

from fastapi import APIRouter, Depends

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
    SettingsDep,
)
from backend.api.schemas import ErrorOut
from backend.operations import service
from backend.operations.clock import ServiceNow
from backend.operations.schemas import AppliedRequest, OverrideRequest
from solver.network import Network

router = APIRouter(prefix="/operations", tags=["operations"])


def ops_network(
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
