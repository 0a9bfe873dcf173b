"""The service's words for the vocabularies that solver and storage own: controller, outflow
limit and solver names, run statuses and the kinds of runners, forecasts and ingestions, and the
defaults of a run. The API's schemas, the settings and ``GET /api/v1/vocabulary`` take them from
here; the dashboard reads that endpoint and spells none of them.

They are Literals (not built from the owners at run time) so that the OpenAPI document and mypy
see each value; tests/backend/test_vocabularies.py keeps each equal to its owner.
"""

from __future__ import annotations

from typing import Literal

from solver.plant import RunParams

#: the prefix of every resource of the REST API
API = "/api/v1"

#: The defaults of every run parameter are RunParams' (solver/plant/params.py owns them and their
#: bounds); the Literals below are the names of solver.controllers.CONTROLLERS, of
#: solver.qp's OUTFLOW_LIMITS, SOLVERS and FORMULATIONS and of solver.studies.ALL_FAMILIES,
#: spelled out for the OpenAPI document (tests/backend/test_vocabularies.py keeps them equal).
DEFAULT_RUN = RunParams()
ControllerName = Literal["static", "bc", "efd", "mpc", "ccmpc"]
PlanControllerName = Literal["mpc", "ccmpc"]
OutflowLimitName = Literal["linear", "orifice"]
SolverName = Literal["piqp", "clarabel", "osqp", "highs"]  # solver.qp.settings.SOLVERS
FormulationName = Literal["paper", "priority"]  # solver.qp.FORMULATIONS
UncertaintyName = Literal["paper", "learned"]  # solver.uncertainty.UNCERTAINTIES
#: the paper's experiment families (solver.studies.ALL_FAMILIES); a sweep also takes "grid"
FamilyName = Literal["gamma", "bound", "scale", "offset", "paper"]

# The API's names of the fixed vocabularies of storage.models (RunStatus, JobKind, ForecastKind,
# IngestionStatus), spelled out as Literals so the OpenAPI document and the 422 messages stay as
# they are; tests/backend/test_vocabularies.py keeps each equal to its enum.
Status = Literal["queued", "running", "done", "failed", "cancelled"]  # RunStatus
RunnerKindName = Literal["run", "runoff"]  # storage.models.RUNNER_KINDS
ForecastKindName = Literal["inflow", "rain"]  # ForecastKind
IngestionStatusName = Literal["ok", "unchanged", "rejected", "error"]  # IngestionStatus
