"""The networks served, each network's description and its shipped events."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from fastapi import Path as PathParam

from backend.api.deps import NetworkDep, NetworkQuery, NetworksDep, Reader
from backend.api.schemas import ErrorOut
from backend.api.serializers import events_out, network_out

router = APIRouter()


@router.get("/network", tags=["network"])
def network_description(network: NetworkDep, _: Reader) -> dict[str, Any]:
    """The default network: tanks (maximum volumes, orifices), inflow points, rain gauges, CSO
    structures, receiving waters, events, the topology (what drains to what), and the trace
    catalogue (`traces`): every family of trace names a run on this network can have, with its
    pattern, names, the name of each object, unit, description and the controllers whose runs
    alone have it."""
    return network_out(network)


@router.get("/networks", tags=["network"])
def list_networks(networks: NetworksDep, _: Reader) -> list[dict[str, Any]]:
    """Every network this service serves (the `networks` setting), the default first, each
    described as `GET /network` describes the default one."""
    default = networks.default.name
    return [network_out(n, default=n.name == default) for n in networks]


@router.get(
    "/networks/{name}",
    tags=["network"],
    responses={404: {"model": ErrorOut, "description": "the service serves no such network"}},
)
def read_network(
    networks: NetworksDep, _: Reader, name: str = PathParam(max_length=255)
) -> dict[str, Any]:
    net = networks.find(name)
    return network_out(net, default=net.name == networks.default.name)


@router.get("/events", tags=["network"])
def list_events(
    networks: NetworksDep, _: Reader, network: NetworkQuery = None
) -> list[dict[str, Any]]:
    """The events of a network (default: the default network)."""
    return events_out(networks.get(network))
