"""Request and response models of the REST API (one family per resource)."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Any, Generic, Literal, TypeVar

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, WithJsonSchema

from backend.vocabulary import (
    DEFAULT_RUN,
    ControllerName,
    FamilyName,
    ForecastKindName,
    FormulationName,
    OutflowLimitName,
    PlanControllerName,
    SolverName,
    Status,
    UncertaintyName,
)
from solver.plant import Bound, Gamma, Horizon, Offset, Scale, Seed

T = TypeVar("T")
MAX_ID = 2**63 - 1  # SQLite's largest integer


def _utc(t: datetime) -> datetime:
    return t.replace(tzinfo=UTC) if t.tzinfo is None else t


#: A time in a response: the database keeps UTC without an offset; answers carry it (``Z``), as
#: the OpenAPI ``date-time`` format requires. Model times (an event's start) are UTC too.
Utc = Annotated[datetime, AfterValidator(_utc)]
#: A UTC time the server already wrote as ISO 8601 text (``2005-10-19T00:05:00Z``): for long
#: lists (a trace's time axis), where a datetime per point would cost more than the values.
IsoUtc = Annotated[str, WithJsonSchema({"type": "string", "format": "date-time"})]


class Page(BaseModel, Generic[T]):
    items: list[T]
    total: int
    limit: int
    offset: int


class ProblemOut(BaseModel):
    loc: list[str | int]
    msg: str
    type: str = "value_error"
    row: int | None = None
    column: str | None = None
    field: str | None = None


class ErrorOut(BaseModel):
    detail: list[ProblemOut] | str


# --- forecasts ---------------------------------------------------------------------------------


class ForecastOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    created_at: Utc
    source: str
    kind: str
    name: str
    content_hash: str
    media_type: str
    reference_time: Utc | None
    dt: float
    steps: int
    inflows: list[str] = Field(description="inflow points (inflow) or rain gauges (rain)")
    meta: dict[str, Any]
    parent_id: int | None = None
    network: str = "astlingen"


class ForecastCreated(ForecastOut):
    duplicate: bool = Field(False, description="an identical file was already stored")
    job_id: int | None = Field(None, description="rain: the run-off job making its inflow")
    inflow_forecast_id: int | None = None


class SeriesBand(BaseModel):
    mean: list[float]
    std: list[float]


class ForecastData(BaseModel):
    id: int
    kind: str
    reference_time: Utc | None
    dt: float
    times: list[Utc]
    unit: str
    series: dict[str, SeriesBand]
    members: list[dict[str, list[float]]] | None = None


# --- plans -------------------------------------------------------------------------------------


class PlanRequest(BaseModel):
    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [{"volumes": {f"T{i}": 100.0 for i in range(1, 7)}, "gamma": 0.9}]
        },
    )

    forecast_id: int | None = Field(
        None, ge=1, le=MAX_ID, description="default: the newest inflow forecast"
    )
    volumes: dict[str, float] | None = Field(None, description="tank -> volume, m3")
    depths: dict[str, float] | None = Field(None, description="tank -> water depth, m")
    time: datetime | None = Field(None, description="plan for this time; default: forecast start")
    previous_settings: dict[str, float] | None = None
    controller: PlanControllerName = "ccmpc"
    gamma: Gamma = DEFAULT_RUN.gamma
    horizon: Horizon = DEFAULT_RUN.horizon
    network: str | None = Field(
        None,
        max_length=255,
        description="the network's name (GET /api/v1/networks); default: the default network",
        examples=["astlingen"],
    )


class PlanOut(BaseModel):
    id: int
    created_at: Utc
    network: str = "astlingen"
    forecast_id: int
    time: Utc
    controller: str
    gamma: float
    horizon: int
    dt: float
    settings: dict[str, float]
    planned_flow: dict[str, float]
    tanks: list[str]
    max_volume: dict[str, float]
    volumes: dict[str, list[float | None]]
    volume_std: dict[str, list[float | None]]
    quantile: float = Field(
        description="Q(gamma) of the truncated normal the CC-MPC tightened with (0 for MPC)"
    )
    volume_upper: dict[str, list[float | None]] = Field(
        description="volumes + quantile x volume_std: the gamma-quantile of each planned volume"
    )
    flows: dict[str, list[float | None]]
    overflow: dict[str, list[float | None]]
    expected_cso: dict[str, float]
    total_expected_cso: float
    status: str
    fallback: bool
    solve_time: float
    objective: float | None
    warnings: list[str]
    stale: bool = Field(
        description="a newer forecast (by issue time) exists, the forecast was issued more than "
        "`stale_after_s` before the plan's time, or the plan was made more than `stale_after_s` "
        "ago; each reason is also one of the warnings"
    )
    stale_reasons: list[str] = Field(
        default_factory=list,
        description="why the plan is stale (empty when it is not): the warnings that make it so",
    )
    forecast_mean: dict[str, list[float]] = Field(default_factory=dict)
    forecast_std: dict[str, list[float]] = Field(default_factory=dict)
    planned_with: dict[str, Any] | None = Field(
        default=None,
        description="which controller made the plan and why: `tail` true is the controller of "
        "`ccmpc simulate` (the default formulation with its coarse tail), false the same "
        "without the tail because the forecast does not reach the tail's end (`covered_h` "
        "against `needed_h`); `rows` the forecast rows read, `reason` in words",
    )


# --- runs and jobs -----------------------------------------------------------------------------


class RunRequest(BaseModel):
    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={"examples": [{"event": "oct2005", "controller": "ccmpc"}]},
    )

    event: str | None = Field(
        DEFAULT_RUN.event, description="default: the network's own default event"
    )
    controller: ControllerName = "ccmpc"
    gamma: Gamma = DEFAULT_RUN.gamma
    bound: Bound = DEFAULT_RUN.bound
    scale: Scale = DEFAULT_RUN.scale
    offset: Offset = DEFAULT_RUN.offset
    horizon: Horizon = DEFAULT_RUN.horizon
    seed: Seed = DEFAULT_RUN.seed
    outflow_limit: OutflowLimitName = "linear"
    solver: SolverName | None = Field(
        None,
        description="the optimization back end of mpc and ccmpc; default: the project's "
        "(highs, the default: the LP path with a certificate, PIQP its fall-back; piqp: PIQP with "
        "a Clarabel retry)",
    )
    formulation: FormulationName | None = Field(
        None,
        description="the controller of mpc and ccmpc: priority (the default: overflow "
        "priorities, a coarse 6-hour tail, the model-error sigma, the identified model with "
        "its passive outflows anchored, each tank's own slack weight; "
        "docs/results.md, 'The default controller') or paper (the paper's eqs. 43-50)",
    )
    uncertainty: UncertaintyName = Field(
        "paper",
        description="what mpc and ccmpc take the forecast's uncertainty from: paper (the "
        "forecast as given, sigma = p actual / 3; the default) or learned (its bias and spread "
        "per lead time, learned online from the inflows that came; docs/results.md, 'Learning "
        "the forecast's bias and spread')",
    )
    forecast_id: int | None = Field(
        None,
        ge=1,
        le=MAX_ID,
        description="steer by this uploaded inflow forecast instead of the synthetic one",
    )
    network: str | None = Field(
        None,
        max_length=255,
        description="the network's name (GET /api/v1/networks); default: the default network",
        examples=["astlingen"],
    )


class JobOut(BaseModel):
    id: int
    network: str = "astlingen"
    kind: str
    status: Status
    progress: float = Field(description="percent")
    sim_time: float = Field(description="simulated seconds reached")
    error: str | None
    attempts: int
    cancel_requested: bool
    created_at: Utc
    started_at: Utc | None
    finished_at: Utc | None
    result_url: str


class TraceFamilyOut(BaseModel):
    """One family of trace names (solver/evaluation/traces.py owns them): what a dashboard or script
    reads instead of building names from patterns."""

    family: str = Field(description="the family's key (volume, setting, cso, ...)")
    pattern: str = Field(description="how its names are made, e.g. V_{tank}")
    over: Literal["tank", "orifice", "structure", "inflow"] | None = Field(
        description="the kind of object each name is for; null: one trace"
    )
    names: list[str]
    by_object: dict[str, str] | None = Field(
        description="object name -> trace name (V2 -> setting_V2); null when over no objects"
    )
    unit: str = Field(description="m3, m3/s, s, or 1 (dimensionless)")
    description: str
    controllers: list[str] | None = Field(
        description="only runs of these controllers have it; null: every run"
    )


#: A KPI's unit: a string for a number, or for every entry of a mapping (``cso``: m3 per
#: structure); a mapping of units for a mapping whose entries differ (``continuity``).
KpiUnits = dict[str, str | dict[str, str]]


class RunOut(JobOut):
    event: str | None
    controller: str
    params: dict[str, Any]
    forecast_id: int | None
    sweep_id: int | None
    label: str | None
    kpis: dict[str, Any] | None
    timings: dict[str, Any] | None
    warnings: list[str]
    trace_names: list[str]
    kpi_units: KpiUnits | None = Field(
        None,
        description="the unit of each KPI, keyed as kpis (m3 for volumes, % for continuity "
        "errors); null without KPIs",
    )
    traces: list[TraceFamilyOut] | None = Field(
        None,
        description="GET /runs/{id} only (null in lists): the trace families of this run, "
        "listing only the names it has",
    )


class TraceSeries(BaseModel):
    t: list[float] = Field(description="seconds after the simulation start")
    values: list[float | None]
    unit: str | None = Field(
        None, description="m3, m3/s, s or 1 (dimensionless); null: not a catalogue name"
    )
    times: list[IsoUtc] | None = Field(
        None,
        description="ISO 8601 UTC time of each point (start_time + t); null without a start time",
    )


class TracesOut(BaseModel):
    run_id: int
    dt: float
    start_time: Utc | None = Field(description="the simulation start (model time, UTC)")
    steps: int = Field(description="steps in the whole run")
    window: tuple[float, float]
    downsampled: bool
    series: dict[str, TraceSeries]


# --- sweeps ------------------------------------------------------------------------------------


class SweepRequest(BaseModel):
    model_config = ConfigDict(
        extra="forbid", json_schema_extra={"examples": [{"family": "gamma", "event": "oct2005"}]}
    )

    family: Literal[FamilyName, "grid"]
    event: str | None = Field(None, description="default: the network's own default event")
    horizon: int = Field(24, ge=1, le=288)
    outflow_limit: Literal["linear", "orifice"] = "linear"
    name: str = Field("", max_length=255)
    base: RunRequest | None = Field(None, description="grid: the parameters not varied")
    axes: dict[
        Literal["controller", "gamma", "bound", "scale", "offset", "horizon", "seed"], list[Any]
    ] = Field(default_factory=dict, description="grid: parameter -> values")
    network: str | None = Field(
        None,
        max_length=255,
        description="the network's name (GET /api/v1/networks); default: the default network",
        examples=["astlingen"],
    )


class SweepOut(BaseModel):
    id: int
    network: str = "astlingen"
    name: str
    family: str
    title: str
    created_at: Utc
    status: Status
    progress: float
    counts: dict[str, int]
    members: list[JobOut]


# --- ingestion and health ----------------------------------------------------------------------


class IngestionOut(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    created_at: Utc
    source: str
    location: str
    status: str
    detail: str
    problems: list[Any]
    forecast_id: int | None
    plan_id: int | None


class WhoAmI(BaseModel):
    name: str = Field(
        description="the token's or the person's name, or 'anonymous' when reads are open"
    )
    kind: Literal["token", "user", "anonymous"] = Field(
        description="a machine's token, a signed-in person, or no one (reads open)"
    )
    by: str = Field(description="how the audit names the caller: token:NAME or user:NAME")
    scope: Literal["read", "write", "observe", "operate", "forecast"]  # tokens.SCOPES
    role: Literal["read", "operate", "admin"] | None = Field(description="a person's role")
    token_id: int | None
    csrf_token: str | None = Field(
        description="a person's session: send as X-CSRF-Token with every unsafe request"
    )
    reads_open: bool


class HealthOut(BaseModel):
    status: Literal["ok", "degraded"]
    database: bool
    workers: dict[str, Any]
    version: str


# --- vocabulary --------------------------------------------------------------------------------


class ControllerOut(BaseModel):
    name: ControllerName
    label: str = Field(description="the column label, as the paper writes it")
    uses_forecast: bool = Field(description="acts on an inflow forecast (rules read volumes only)")
    optimizer: bool = Field(description="solves an optimization problem; can make a plan")
    chance_constrained: bool = Field(
        description="tightens its constraints by the forecast uncertainty (gamma, bound)"
    )


class RunStatusOut(BaseModel):
    name: Status
    waiting: bool = Field(description="in the queue: no worker has taken it yet")
    finished: bool = Field(description="it will not change any more")
    succeeded: bool = Field(description="finished with a result")


class OutflowLimitOut(BaseModel):
    name: OutflowLimitName
    label: str


class FamilyOut(BaseModel):
    name: FamilyName
    label: str = Field(description="the family's title")
    runs: int = Field(description="the distinct runs a sweep of it queues (default parameters)")


class RunParameterOut(BaseModel):
    """A parameter of POST /runs: its default and the bounds its validation applies (JSON
    schema's, e.g. gamma: exclusive_minimum 0, maximum 1)."""

    type: Literal["number", "integer", "string"]
    nullable: bool = Field(
        description="null is accepted (for event, solver, formulation: the default)"
    )
    default: float | int | str | None = Field(
        description="null for event: the network's default_event (GET /networks)"
    )
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: float | None = None
    exclusive_maximum: float | None = None
    requirement: str | None = Field(
        None, description="what a refused value's message says it must be"
    )
    description: str | None = None


class VocabularyOut(BaseModel):
    """The names, labels, statuses, defaults and bounds the service's owners define, for clients
    that would otherwise spell them (the dashboard reads this once)."""

    controllers: list[ControllerOut]
    run_statuses: list[RunStatusOut]
    outflow_limits: list[OutflowLimitOut]
    solvers: list[SolverName]
    default_solver: SolverName = Field(description="the solver of mpc and ccmpc when none is given")
    formulations: list[FormulationName]
    default_formulation: FormulationName = Field(
        description="the formulation of mpc and ccmpc when none is given"
    )
    uncertainties: list[UncertaintyName]
    default_uncertainty: UncertaintyName = Field(
        description="what mpc and ccmpc take the forecast's uncertainty from when none is given"
    )
    families: list[FamilyOut] = Field(
        description="the paper's sweep families (POST /sweeps also takes grid)"
    )
    forecast_kinds: list[ForecastKindName]
    run_parameters: dict[str, RunParameterOut] = Field(
        description="every parameter of POST /runs but network and forecast_id, in order"
    )
