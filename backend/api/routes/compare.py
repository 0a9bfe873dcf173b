"""The paper-style tables across any runs (:func:`backend.services.runs.compare`)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query
from fastapi.responses import PlainTextResponse

from backend.api.deps import MAX_ID, NetworksDep, Reader, SessionDep
from backend.api.schemas import ErrorOut
from backend.services.errors import Invalid
from backend.services.runs import compare, get_run
from solver.evaluation import to_csv, to_markdown

router = APIRouter(tags=["runs"])


def run_ids(text: str) -> list[int]:
    """``"3,1,2"`` as ids; Invalid for ``runs`` otherwise."""
    try:
        ids = [int(x) for x in text.split(",") if x.strip()]
    except ValueError as exc:
        raise Invalid("runs", "run ids must be integers, comma-separated") from exc
    if not ids:
        raise Invalid("runs", "give at least one run id")
    if not all(1 <= i <= MAX_ID for i in ids):
        raise Invalid("runs", f"run ids are integers from 1 to {MAX_ID}")
    return ids


@router.get(
    "/compare",
    tags=["runs"],
    responses={404: {"model": ErrorOut, "description": "a run does not exist"}},
)
def compare_runs(
    session: SessionDep,
    networks: NetworksDep,
    _: Reader,
    runs: Annotated[str, Query(description="comma-separated run ids; the first is the reference")],
    format: Literal["json", "md", "csv"] = "json",
) -> Any:
    """The paper-style tables across any finished runs: JSON and CSV (numbers without a unit
    column, for machines) in SI; Markdown in the display units of the first run's network (its
    description's ``display_units``: the titles name them)."""
    ids = run_ids(runs)
    report = compare(session, ids)
    if format == "md":
        shown = report.in_units(networks.display_units(get_run(session, ids[0]).network))
        return PlainTextResponse(to_markdown(shown), media_type="text/markdown")
    if format == "csv":
        return PlainTextResponse(to_csv(report), media_type="text/csv")
    return report.to_dict() | {"run_ids": ids}
