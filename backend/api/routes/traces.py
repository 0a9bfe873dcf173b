"""A run's traces in a time window, downsampled keeping peaks (:mod:`backend.services.traces`)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from backend.api.deps import IdPath, NetworksDep, Reader, SessionDep
from backend.api.schemas import TracesOut
from backend.api.serializers import traces_out
from backend.services.runs import get_run
from backend.services.traces import trace_window

router = APIRouter(tags=["runs"])


@router.get("/runs/{run_id}/traces", response_model=TracesOut)
def read_traces(
    run_id: IdPath,
    session: SessionDep,
    networks: NetworksDep,
    _: Reader,
    names: Annotated[
        str | None, Query(description="comma-separated trace names; default: all")
    ] = None,
    start: Annotated[float | None, Query(ge=0, description="seconds after the start")] = None,
    end: Annotated[float | None, Query(ge=0, description="seconds after the start")] = None,
    max_points: Annotated[
        int, Query(ge=4, le=100_000, description="per series; min-max downsampling above")
    ] = 2000,
) -> TracesOut:
    """Traces of a finished run in a time window, downsampled keeping peaks."""
    run = get_run(session, run_id)
    wanted = [n.strip() for n in names.split(",") if n.strip()] if names else None
    network = networks.of_row(run.network)
    return traces_out(trace_window(session, network, run, wanted, start, end, max_points))
