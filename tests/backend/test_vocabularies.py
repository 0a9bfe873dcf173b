"""The API's Literal names of the fixed vocabularies are the enums of storage.models, and the
layering the service layer promises holds (no route imports the worker or another route)."""

from __future__ import annotations

import ast
from pathlib import Path
from typing import get_args

import pytest

from backend import vocabulary as schemas
from solver.controllers import CONTROLLERS, PLAN_CONTROLLERS
from solver.qp import OUTFLOW_LIMITS
from storage.models import RUNNER_KINDS, ForecastKind, IngestionStatus, JobKind, RunStatus

BACKEND = Path(__file__).resolve().parents[2] / "backend"


@pytest.mark.parametrize(
    ("literal", "values"),
    [
        (schemas.Status, [s.value for s in RunStatus]),
        (schemas.RunnerKindName, [k.value for k in RUNNER_KINDS]),
        (schemas.ForecastKindName, [k.value for k in ForecastKind]),
        (schemas.IngestionStatusName, [s.value for s in IngestionStatus]),
        (schemas.ControllerName, list(CONTROLLERS)),
        (schemas.PlanControllerName, list(PLAN_CONTROLLERS)),
        (schemas.OutflowLimitName, list(OUTFLOW_LIMITS)),
    ],
)
def test_api_literals_are_the_storage_enums(literal: object, values: list[str]) -> None:
    assert list(get_args(literal)) == values


def test_stored_strings_are_unchanged() -> None:
    assert [s.value for s in RunStatus] == ["queued", "running", "done", "failed", "cancelled"]
    assert [k.value for k in JobKind] == ["run", "plan", "runoff"]
    assert [s for s in RunStatus if s.finished] == ["done", "failed", "cancelled"]


def _imports(path: Path) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out


@pytest.mark.parametrize("path", sorted((BACKEND / "routes").glob("*.py")), ids=lambda p: p.name)
def test_routes_import_neither_the_worker_nor_each_other(path: Path) -> None:
    bad = {
        m
        for m in _imports(path)
        if m.startswith(("backend.jobs.worker", "backend.jobs", "backend.api.routes"))
    }
    assert not bad


@pytest.mark.parametrize(
    "path",
    sorted(BACKEND.rglob("*.py")),
    ids=lambda p: str(p.relative_to(BACKEND)),
)
def test_no_queries_outside_the_repository(path: Path) -> None:
    """Statements are built in storage.repository, nowhere in the backend."""
    bad = {
        m
        for m in _imports(path)
        if m in ("sqlalchemy.select", "sqlalchemy.update", "sqlalchemy.delete", "sqlalchemy.func")
    }
    assert not bad
