"""The network description and the shipped events."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from backend.deps import NetworkDep, Reader
from backend.serializers import events_out, network_out

router = APIRouter()


@router.get("/network", tags=["network"])
def network_description(network: NetworkDep, _: Reader) -> dict[str, Any]:
    """Tanks (maximum volumes, orifices), inflow points, rain gauges, CSO structures, and the
    trace catalogue (`traces`): every family of trace names a run on this network can have,
    with its pattern, names, the name of each object, unit, description and the controllers
    whose runs alone have it."""
    return network_out(network)


@router.get("/events", tags=["network"])
def list_events(network: NetworkDep, _: Reader) -> list[dict[str, Any]]:
    return events_out(network)
