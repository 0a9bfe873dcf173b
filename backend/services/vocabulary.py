"""The vocabularies a client needs to speak to the service, read from their owners (``GET
/api/v1/vocabulary``; the dashboard loads it once and spells none of them): the controllers with
their labels and capabilities (solver.controllers.CONTROLLERS), the run statuses with what each
means (storage.models.RunStatus), the outflow limits with their labels, the solvers and the
formulations (solver.qp), the paper's experiment families (solver.studies), the forecast kinds
(storage.models.ForecastKind), and every run parameter with its default and its bounds as the
API validates them (solver.plant.RunParams and its Annotated types, through pydantic's JSON
schema of each).
"""

from __future__ import annotations

import functools
import typing
from dataclasses import fields
from typing import Any

from pydantic import TypeAdapter

from solver.controllers import CONTROLLERS
from solver.plant import RunParams, rules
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
from storage.models import ForecastKind, RunStatus

#: RunParams fields that are no parameter of a request's run: the network is chosen apart (its
#: default is the service's default network, GET /api/v1/networks, not RunParams')
NOT_REQUEST_PARAMETERS = frozenset({"network"})
#: JSON schema keywords -> the answer's names for them
BOUNDS = {
    "minimum": "minimum",
    "maximum": "maximum",
    "exclusiveMinimum": "exclusive_minimum",
    "exclusiveMaximum": "exclusive_maximum",
}


def parameter(name: str, hint: Any, default: Any) -> dict[str, Any]:
    """One run parameter: its JSON type, whether null is allowed, its default, and the bounds
    and description of pydantic's JSON schema of ``hint`` (what the API's models validate)."""
    schema = TypeAdapter(hint).json_schema()
    branches = schema.get("anyOf", [schema])
    values = [b for b in branches if b.get("type") != "null"]
    if len(values) != 1:
        raise TypeError(f"run parameter {name}: no single JSON type in {schema}")
    value = values[0]
    out: dict[str, Any] = {
        "type": value["type"],
        "nullable": len(branches) > len(values),
        "default": default,
        "description": schema.get("description"),
    }
    out.update({key: value.get(word) for word, key in BOUNDS.items()})
    return out


def run_parameters() -> dict[str, dict[str, Any]]:
    """Every parameter of a run request that RunParams owns, in its order, with the
    requirement words of a bounded one (``"in (0, 1]"``: the message of a refused value)."""
    hints = typing.get_type_hints(RunParams, include_extras=True)
    words = {name: rule.requirement for name, rule in rules().items()}
    return {
        f.name: parameter(f.name, hints[f.name], f.default) | {"requirement": words.get(f.name)}
        for f in fields(RunParams)
        if f.name not in NOT_REQUEST_PARAMETERS
    }


def family_entries() -> list[dict[str, Any]]:
    """The paper's families: a family's title as its label (several at once, ``paper``: their
    names), and how many runs a sweep of it queues at the default parameters."""
    out = []
    for name in ALL_FAMILIES:
        fams = families(name)
        label = fams[0].title if len(fams) == 1 else ", ".join(f.name for f in fams) + " together"
        runs = len(distinct([m.params for f in fams for m in f.members]))
        out.append({"name": name, "label": label, "runs": runs})
    return out


@functools.cache
def vocabulary() -> dict[str, Any]:
    """The answer of ``GET /api/v1/vocabulary`` (the same for every caller and network)."""
    return {
        "controllers": [
            {
                "name": name,
                "label": spec.label,
                "uses_forecast": spec.uses_forecast,
                "optimizer": spec.optimizer,
                "chance_constrained": spec.chance_constrained,
            }
            for name, spec in CONTROLLERS.items()
        ],
        "run_statuses": [
            {
                "name": s.value,
                "waiting": s.waiting,
                "finished": s.finished,
                "succeeded": s.succeeded,
            }
            for s in RunStatus
        ],
        "outflow_limits": [
            {"name": name, "label": OUTFLOW_LIMIT_LABELS[name]} for name in OUTFLOW_LIMITS
        ],
        "solvers": list(SOLVERS),
        "default_solver": MPCSettings().solver,
        "formulations": list(FORMULATIONS),
        "default_formulation": DEFAULT_FORMULATION,
        "uncertainties": list(UNCERTAINTIES),
        "default_uncertainty": RunParams().uncertainty,
        "families": family_entries(),
        "forecast_kinds": [k.value for k in ForecastKind],
        "run_parameters": run_parameters(),
    }
