"""Sweeps: a paper family (or all four) or a grid of closed-loop runs, their status and their
paper-style tables (:mod:`backend.services.sweeps`)."""

from __future__ import annotations

from typing import Any, Literal

from fastapi import APIRouter, Response
from fastapi.responses import PlainTextResponse

from backend.api.deps import (
    IdPath,
    Limit,
    NetworkQuery,
    NetworksDep,
    Offset,
    Reader,
    RunnerDep,
    SessionDep,
    Writer,
)
from backend.api.schemas import Page, RunRequest, SweepOut, SweepRequest
from backend.api.serializers import sweep_out
from backend.services import sweeps as service
from backend.services.errors import Invalid
from solver.evaluation import to_csv, to_markdown
from solver.plant import RunParams
from storage import repository as repo

router = APIRouter(tags=["runs"])


@router.post("/sweeps", status_code=202, response_model=SweepOut, tags=["sweeps"])
def create_sweep(
    req: SweepRequest,
    response: Response,
    session: SessionDep,
    networks: NetworksDep,
    runner: RunnerDep,
    _: Writer,
) -> SweepOut:
    """A paper family (or all four, ``paper``) or a grid on `network` (default: the default
    network; the default event becomes that network's); one job per distinct member."""
    network = networks.get(req.network)
    if req.base is not None and req.base.network not in (None, network.name):
        networks.get(req.base.network, "base.network")  # an unknown name is named as such
        raise Invalid("base.network", f"the sweep runs on {network.name!r}; omit base.network")
    event = RunParams(event=req.event).event_on(network)
    base_req = req.base or RunRequest.model_validate({"event": event})
    base = RunParams(
        **base_req.model_dump(exclude={"forecast_id", "network"})
        | {"event": event, "horizon": req.horizon, "outflow_limit": req.outflow_limit},
        network=networks.source(network),
    )
    sweep = service.create_sweep(
        session,
        network,
        family=req.family,
        event=event,
        base=base,
        axes={str(k): v for k, v in req.axes.items()},
        name=req.name,
    )
    session.commit()
    runner.notify()
    response.headers["Location"] = f"/api/v1/sweeps/{sweep.id}"
    return sweep_out(service.sweep_status(session, sweep))


@router.get("/sweeps", response_model=Page[SweepOut], tags=["sweeps"])
def list_sweeps(
    session: SessionDep,
    _: Reader,
    network: NetworkQuery = None,
    limit: Limit = 20,
    offset: Offset = 0,
) -> Page[SweepOut]:
    rows, total = repo.page(session, repo.sweeps_query(network), limit, offset)
    items = [sweep_out(service.sweep_status(session, s)) for s in rows]
    return Page[SweepOut](items=items, total=total, limit=limit, offset=offset)


@router.get("/sweeps/{sweep_id}", response_model=SweepOut, tags=["sweeps"])
def read_sweep(sweep_id: IdPath, session: SessionDep, _: Reader) -> SweepOut:
    return sweep_out(service.sweep_status(session, service.get_sweep(session, sweep_id)))


@router.post("/sweeps/{sweep_id}/cancel", response_model=SweepOut, tags=["sweeps"])
def cancel_sweep(sweep_id: IdPath, session: SessionDep, runner: RunnerDep, _: Writer) -> SweepOut:
    sweep = service.get_sweep(session, sweep_id)
    service.cancel_sweep(session, sweep)
    session.commit()
    runner.notify()
    return sweep_out(service.sweep_status(session, sweep))


@router.get(
    "/sweeps/{sweep_id}/table",
    tags=["sweeps"],
    responses={200: {"content": {"application/json": {}, "text/markdown": {}, "text/csv": {}}}},
)
def sweep_table(
    sweep_id: IdPath,
    session: SessionDep,
    networks: NetworksDep,
    _: Reader,
    format: Literal["json", "md", "csv"] = "json",
) -> Any:
    """The paper-style CSO and WWTP tables across the sweep's members, one per family; members
    not done yet are empty columns. JSON and CSV in SI; Markdown in the display units of the
    sweep's network (the titles name them)."""
    sweep = service.get_sweep(session, sweep_id)
    reports, run_ids = service.sweep_tables(session, sweep)
    system = networks.display_units(sweep.network)
    if format == "md":
        text = "\n\n".join(to_markdown(r.in_units(system)) for _, r in reports)
        return PlainTextResponse(text, media_type="text/markdown")
    if format == "csv":
        text = "\n".join(f"# {name}\n{to_csv(r)}" for name, r in reports)
        return PlainTextResponse(text, media_type="text/csv")
    return {
        "sweep_id": sweep.id,
        "families": {name: r.to_dict() for name, r in reports},
        "run_ids": run_ids,  # family -> column label -> the run behind it
    }
