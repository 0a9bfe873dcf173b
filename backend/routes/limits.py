"""The floor of an event's total CSO, for every results table's distance to it."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query

from backend.deps import NetworkQuery, NetworksDep, Reader
from backend.schemas import ErrorOut
from backend.services.limits import floor

router = APIRouter()


@router.get(
    "/limits",
    tags=["runs"],
    responses={422: {"model": ErrorOut, "description": "unknown network or event"}},
)
def event_limits(
    networks: NetworksDep,
    _: Reader,
    event: Annotated[str, Query(max_length=255, description="a rain event of the network")],
    network: NetworkQuery = None,
) -> dict[str, Any]:
    """The floor of the event's total CSO (m3): the all-open run's total CSO less what it spills
    while the treatment plant takes less than its capacity, with the capacity, the tolerance,
    the avoidable volume per structure and the assumptions. A run's distance to the floor is
    its total CSO minus `floor`. Computed once per network and event (a few seconds)."""
    return floor(networks, network, event)
