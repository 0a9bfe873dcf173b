"""The API's Literal names of the fixed vocabularies are the enums of storage.models and the
registries of solver, ``GET /api/v1/vocabulary`` answers exactly the owners' values (and the
bounds POST /runs applies), and the layering the service layer promises holds (no route imports
the worker or another route)."""

from __future__ import annotations

import ast
import math
from pathlib import Path
from typing import Any, get_args

import pytest

from backend import vocabulary as schemas
from backend.api.schemas import RunRequest, SweepRequest
from solver.controllers import CONTROLLERS, PLAN_CONTROLLERS
from solver.plant import RunParams
from solver.qp import (
    DEFAULT_FORMULATION,
    FORMULATIONS,
    OUTFLOW_LIMIT_LABELS,
    OUTFLOW_LIMITS,
    SOLVERS,
    MPCSettings,
)
from solver.studies import ALL_FAMILIES, distinct, families
from solver.uncertainty import UNCERTAINTIES
from storage.models import RUNNER_KINDS, ForecastKind, IngestionStatus, JobKind, RunStatus
from tests.backend.conftest import Api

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
        (schemas.SolverName, list(SOLVERS)),
        (schemas.FormulationName, list(FORMULATIONS)),
        (schemas.UncertaintyName, list(UNCERTAINTIES)),
        (schemas.FamilyName, list(ALL_FAMILIES)),
    ],
)
def test_api_literals_are_the_storage_enums(literal: object, values: list[str]) -> None:
    assert list(get_args(literal)) == values


def test_stored_strings_are_unchanged() -> None:
    assert [s.value for s in RunStatus] == ["queued", "running", "done", "failed", "cancelled"]
    assert [k.value for k in JobKind] == ["run", "plan", "runoff"]
    assert [s for s in RunStatus if s.finished] == ["done", "failed", "cancelled"]
    assert [s for s in RunStatus if s.waiting] == ["queued"]
    assert [s for s in RunStatus if s.succeeded] == ["done"]


def test_a_sweep_takes_the_families_and_grid() -> None:
    family = SweepRequest.model_json_schema()["properties"]["family"]
    assert family["enum"] == [*ALL_FAMILIES, "grid"]


def test_every_outflow_limit_has_a_label() -> None:
    assert list(OUTFLOW_LIMIT_LABELS) == list(OUTFLOW_LIMITS)
    assert all(OUTFLOW_LIMIT_LABELS.values())


# --- GET /api/v1/vocabulary -----------------------------------------------------------------------

V1 = "/api/v1"


@pytest.fixture
def vocab(api: Api) -> dict[str, Any]:
    r = api.get(f"{V1}/vocabulary")
    assert r.status_code == 200, r.text
    return dict(r.json())


def test_vocabulary_needs_a_read_token(api: Api) -> None:
    assert api.client.get(f"{V1}/vocabulary").status_code == 401
    assert api.get(f"{V1}/vocabulary", headers=api.write).status_code == 200
    doc = api.client.get("/openapi.json").json()
    op = doc["paths"][f"{V1}/vocabulary"]["get"]
    assert op["responses"]["200"]["content"]["application/json"]["schema"] == {
        "$ref": "#/components/schemas/VocabularyOut"
    }
    assert "VocabularyOut" in doc["components"]["schemas"]


def test_vocabulary_is_the_owners(vocab: dict[str, Any]) -> None:
    assert vocab["controllers"] == [
        {
            "name": name,
            "label": spec.label,
            "uses_forecast": spec.uses_forecast,
            "optimizer": spec.optimizer,
            "chance_constrained": spec.chance_constrained,
        }
        for name, spec in CONTROLLERS.items()
    ]
    assert vocab["run_statuses"] == [
        {"name": s.value, "waiting": s.waiting, "finished": s.finished, "succeeded": s.succeeded}
        for s in RunStatus
    ]
    assert vocab["outflow_limits"] == [
        {"name": n, "label": OUTFLOW_LIMIT_LABELS[n]} for n in OUTFLOW_LIMITS
    ]
    assert vocab["solvers"] == list(SOLVERS)
    assert vocab["default_solver"] == MPCSettings().solver
    assert vocab["formulations"] == list(FORMULATIONS)
    assert vocab["default_formulation"] == DEFAULT_FORMULATION
    assert vocab["uncertainties"] == list(UNCERTAINTIES) == ["paper", "learned"]
    assert vocab["default_uncertainty"] == "paper"
    assert vocab["forecast_kinds"] == [k.value for k in ForecastKind]
    assert [f["name"] for f in vocab["families"]] == list(ALL_FAMILIES)
    for entry in vocab["families"]:
        fams = families(entry["name"])
        assert entry["runs"] == len(distinct([m.params for f in fams for m in f.members]))
        if len(fams) == 1:
            assert entry["label"] == fams[0].title
        else:  # "paper": every family it runs, by name
            assert all(f.name in entry["label"] for f in fams)


def test_run_parameters_are_the_requests(vocab: dict[str, Any]) -> None:
    """Defaults, types and bounds equal RunRequest's (its JSON schema, what it validates) and
    RunParams' defaults, for every parameter of a run request but the network and forecast."""
    params = vocab["run_parameters"]
    assert list(params) == [
        n for n in RunRequest.model_fields if n not in ("forecast_id", "network")
    ]
    schema = RunRequest.model_json_schema()["properties"]
    words = {"minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum", "type"}
    for name, p in params.items():
        assert p["default"] == RunRequest.model_fields[name].default == getattr(RunParams(), name)
        branches = schema[name].get("anyOf", [schema[name]])
        values = [b for b in branches if b.get("type") != "null"]
        assert p["nullable"] == (len(values) < len(branches)), name
        (value,) = values
        mine = {
            "type": p["type"],
            "minimum": p["minimum"],
            "maximum": p["maximum"],
            "exclusiveMinimum": p["exclusive_minimum"],
            "exclusiveMaximum": p["exclusive_maximum"],
        }
        assert {k: v for k, v in mine.items() if v is not None} == {
            k: v for k, v in value.items() if k in words
        }, name
    assert params["gamma"]["exclusive_minimum"] == 0 and params["gamma"]["maximum"] == 1


def _beyond(p: dict[str, Any], bound: float, way: float) -> float:
    return bound + way if p["type"] == "integer" else math.nextafter(bound, way * math.inf)


def test_run_parameter_bounds_are_what_post_runs_accepts(api: Api, vocab: dict[str, Any]) -> None:
    """At an inclusive bound and just inside an exclusive one POST /runs queues the run; just
    outside an inclusive bound and at an exclusive one it refuses, naming the field."""
    accepted, refused = [], []
    for name, p in vocab["run_parameters"].items():
        for key, way in (("minimum", -1), ("maximum", 1)):
            if p[key] is not None:
                accepted.append((name, p[key]))
                refused.append((name, _beyond(p, p[key], way)))
            if p[f"exclusive_{key}"] is not None:
                refused.append((name, p[f"exclusive_{key}"]))
                accepted.append((name, _beyond(p, p[f"exclusive_{key}"], -way)))
    assert ("gamma", 0) in refused and ("gamma", math.nextafter(0, 1)) in accepted
    for name, value in accepted:
        r = api.post(f"{V1}/runs", json={name: value})
        assert r.status_code == 202, (name, value, r.text)
    for name, value in refused:
        r = api.post(f"{V1}/runs", json={name: value})
        assert r.status_code == 422, (name, value, r.text)
        assert any(d.get("field") == name for d in r.json()["detail"]), (name, r.json())
    assert api.count("runs") == len(accepted)


def _imports(path: Path) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out


@pytest.mark.parametrize(
    "path", sorted((BACKEND / "api" / "routes").glob("*.py")), ids=lambda p: p.name
)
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
