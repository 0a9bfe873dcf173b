"""The floor of an event's total CSO, for every results table's distance to it."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query

from backend.api.deps import NetworkQuery, NetworksDep, Reader
from backend.api.schemas import ErrorOut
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
    """The floor of the event's total CSO (m3), a lower bound for any control of the outlets:
    the all-open run's spills upstream of control plus the least spill of the tanks relaxed into
    one bucket emptied at the plant's capacity (solver/studies/limit.py), with its parts, the
    capacity and the assumptions. Beside it the earlier estimate (not a floor: controllers beat it),
    `below_capacity`: what the all-open run spills while the plant takes less than its
    capacity, per structure. A run's distance to the floor is its total CSO minus `floor`.
    Computed once per network and event (a few seconds)."""
    return floor(networks, network, event)
