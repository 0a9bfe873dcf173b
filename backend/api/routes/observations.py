"""Observations: a batch of measured tank levels (depths or volumes), flows and rain
intensities posted by a SCADA gateway (``observe`` scope); the list and the newest per sensor."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from starlette.concurrency import run_in_threadpool

from backend.api.deps import (
    IdPath,
    Limit,
    NetworkQuery,
    NetworksDep,
    Observer,
    OffsetQuery,
    Reader,
    SessionDep,
    SettingsDep,
    read_upload,
)
from backend.api.schemas import ErrorOut, Page
from backend.api.schemas_observations import (
    LatestObservation,
    LatestOut,
    ObservationOut,
    ObservationRevisionOut,
    ObservationRevisionsOut,
    ObservationsStored,
    QuantityName,
)
from backend.operations.clock import ServiceNow
from backend.services import observations as service
from storage.repository import observations as obs_repo
from storage.repository.common import page

router = APIRouter(prefix="/observations", tags=["observations"])

_BODY_DOC: dict[str, Any] = {
    "requestBody": {
        "description": (
            'The batch as the body (`application/json`: `{"source"?, "observations": '
            "[{time, sensor, quantity, value, unit}]}`, or `text/csv` with the header "
            "`time,sensor,quantity,value,unit`), or `multipart/form-data` with a `file` field. "
            'Format, units and checks: solver/formats/FORMATS.md, "Observations".'
        ),
        "content": {
            "application/json": {"schema": {"type": "object"}},
            "text/csv": {"schema": {"type": "string"}},
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "properties": {"file": {"type": "string", "format": "binary"}},
                    "required": ["file"],
                }
            },
        },
    }
}


@router.post(
    "",
    response_model=ObservationsStored,
    openapi_extra=_BODY_DOC,
    responses={
        # backend.api.security.document_errors derives these for read and write routes only
        401: {"model": ErrorOut, "description": "no token, or an unknown or revoked one"},
        403: {"model": ErrorOut, "description": "the token's scope has no observe"},
        429: {"model": ErrorOut, "description": "too many failed sign-ins from this address"},
        413: {"description": "the batch is larger than the configured upload limit"},
        422: {"description": "every problem, each naming its row and field; nothing stored"},
    },
)
async def post_observations(
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    networks: NetworksDep,
    caller: Observer,
    service_now: ServiceNow,
    network: NetworkQuery = None,
) -> ObservationsStored:
    """Store a batch of observations of `network` (default: the default network). Idempotent
    by (sensor, quantity, time): a value sent again is `unchanged`, a different value for a
    stored time is a new revision (`revised`; the earlier ones are kept). Times may come in
    any order, but none more than `[operations] max_future_s` ahead of the service clock (the
    replay clock's time where one is set, else the wall clock), before 1970 or, with
    `max_past_s`, older than that. A batch with any bad row is rejected whole (422 listing
    every problem)."""
    net = networks.get(network)
    data, media_type, filename = await read_upload(request, settings.max_upload_bytes)
    bounds = settings.operations.time_bounds(service_now or datetime.now(UTC))

    def store() -> service.BatchResult:
        return service.store_batch(
            session,
            net,
            data=data,
            media_type=media_type,
            filename=filename,
            source=caller.name,
            mapping=settings.mapping.to_map(),
            bounds=bounds,
        )

    result = await run_in_threadpool(store)  # services.errors.Invalid: 422 with the problems
    loop = getattr(request.app.state, "operations", None)
    if loop is not None:
        loop.wake()  # a step waiting for these plans now, not at the loop's next look
    return ObservationsStored(
        **result.as_dict(), network=net.name, source=result.source, sent_by=result.sent_by
    )


@router.get("", response_model=Page[ObservationOut])
def list_observations(
    session: SessionDep,
    networks: NetworksDep,
    _: Reader,
    network: NetworkQuery = None,
    sensor: Annotated[str | None, Query(max_length=255)] = None,
    quantity: QuantityName | None = None,
    since: Annotated[datetime | None, Query(description="measured at or after")] = None,
    until: Annotated[datetime | None, Query(description="measured at or before")] = None,
    limit: Limit = 100,
    offset: OffsetQuery = 0,
) -> Page[ObservationOut]:
    """Observations, newest measurement first (of every network unless `network` is given)."""
    if network is not None:
        networks.get(network)
    stmt = obs_repo.observations_query(
        network=network, sensor=sensor, quantity=quantity, since=_utc(since), until=_utc(until)
    )
    rows, total = page(session, stmt, limit, offset)
    items = [ObservationOut.model_validate(r) for r in rows]
    return Page[ObservationOut](items=items, total=total, limit=limit, offset=offset)


@router.get("/latest", response_model=LatestOut)
def latest_observations(
    session: SessionDep,
    networks: NetworksDep,
    service_now: ServiceNow,
    _: Reader,
    network: NetworkQuery = None,
    quantity: QuantityName | None = None,
    now: Annotated[
        datetime | None,
        Query(
            description="the time the ages are measured at (default: the service clock's now, "
            "the replay clock's time where one is set, else the wall clock)"
        ),
    ] = None,
) -> LatestOut:
    """The newest observation of each sensor and quantity of `network` measured at or before
    `now`, with its age in seconds."""
    net = networks.get(network)
    at = _utc(now) or service_now or datetime.now(UTC)
    quantities = (quantity,) if quantity is not None else service.ALL_QUANTITIES
    found = service.latest(session, net, at, quantities)
    items = [
        LatestObservation.model_validate(
            ObservationOut.model_validate(x.row).model_dump() | {"age_s": x.age_s}
        )
        for x in found
    ]
    return LatestOut(network=net.name, now=at, items=items)


@router.get("/{observation_id}/revisions", response_model=ObservationRevisionsOut)
def observation_revisions(
    observation_id: IdPath, session: SessionDep, _: Reader
) -> ObservationRevisionsOut:
    """Every value the observation was sent with (value, units, arrival time, sender), the
    first first; the last is the one in force."""
    obs = service.get_observation(session, observation_id)
    revisions = obs_repo.revisions(session, observation_id)
    return ObservationRevisionsOut(
        observation=ObservationOut.model_validate(obs),
        revisions=[ObservationRevisionOut.model_validate(r) for r in revisions],
    )


def _utc(t: datetime | None) -> datetime | None:
    if t is None:
        return None
    return t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)
