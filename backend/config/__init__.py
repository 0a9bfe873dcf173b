"""Service settings (pydantic-settings): from arguments, ``CCMPC_*`` environment variables or a
TOML file given with ``--config`` / ``CCMPC_CONFIG``.

Example ``ccmpc.toml``::

    database = "/var/lib/ccmpc/ccmpc.db"
    networks = ["astlingen", "theta", "/etc/ccmpc/mine.toml"]  # the first is the default
    workers = 2
    reads_open = false
    cors_origins = ["https://ops.example.org"]   # default: none (no CORS headers)
    auth_failures_per_minute = 20                # per client address, then 429; 0: no limit
    trusted_proxies = ["127.0.0.1"]              # default: none (forwarded headers ignored)

    [[ingest]]
    name = "radar-folder"
    folder = "/data/forecasts"
    glob = "*.csv"
    interval_s = 300
    kind = "inflow"
    plan = { controller = "ccmpc", volumes_from = "latest" }

    [[ingest]]
    name = "scada"
    folder = "/data/levels"        # observation batches (CSV or JSON)
    kind = "observations"
    network = "theta"              # one of the served networks; default: the first
    interval_s = 60

    [[ingest]]
    name = "provider"
    url = "https://forecasts.example.org/astlingen/latest.json"
    cron = "*/15 * * * *"

    [mapping]                      # sender's ids (PI-XML) -> the network's (FORMATS.md)
    locations = { "FEWS_LOC_1" = "w1" }
    parameters = { "Q.sim" = "inflow", "P.fcst" = "rain", "H.obs" = "depth" }
    fill = "none"                  # or "linear": interior missing values interpolated

    [runoff]                       # a rain forecast's starting state (backend/config/runoff.py)
    warmup_s = 86400
    chain = true                   # each conversion saves SWMM's state for the next one
"""

from __future__ import annotations

import ipaddress
import re
import tempfile
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from backend.config.alarms import AlarmSettings, Targets
from backend.config.operations import OperationsSettings
from backend.config.runoff import RunoffOverride, RunoffSettings
from backend.vocabulary import DEFAULT_RUN, ForecastKindName, PlanControllerName
from solver.formats import NameMap
from solver.plant import Gamma, Horizon

_ORIGIN = re.compile(r"https?://[A-Za-z0-9.\-\[\]:]+")
#: what an ingest source's files hold: a forecast (inflow, rain) or an observation batch
IngestKindName = ForecastKindName | Literal["observations"]


class PlanTrigger(BaseModel):
    """A plan made right after a new forecast is ingested."""

    controller: PlanControllerName = "ccmpc"
    gamma: Gamma = DEFAULT_RUN.gamma
    horizon: Horizon = DEFAULT_RUN.horizon
    # the state to plan from: the previous plan's starting volumes ("latest") or empty tanks
    volumes_from: Literal["latest", "empty"] = "latest"


class NameMapping(BaseModel):
    """Sender's ids -> the network's names (FORMATS.md "Names and units")."""

    model_config = ConfigDict(extra="forbid")
    locations: dict[str, str] = Field(default_factory=dict)  # "FEWS_LOC_1" = "w1"
    parameters: dict[str, str] = Field(default_factory=dict)  # "Q.sim" = "inflow"
    fill: Literal["none", "linear"] = "none"  # missing values: a problem, or interior filled

    def to_map(self) -> NameMap:
        return NameMap(dict(self.locations), dict(self.parameters), self.fill)


class IngestSource(BaseModel):
    name: str = Field(min_length=1, max_length=100)
    folder: Path | None = None
    glob: str = "*"
    url: str | None = None
    kind: IngestKindName = "inflow"
    interval_s: float | None = Field(None, gt=0)
    cron: str | None = None
    plan: PlanTrigger | None = None
    timeout_s: float = Field(30.0, gt=0)
    # the served network (by name) its files belong to; None: the default network
    network: str | None = Field(None, min_length=1, max_length=255)
    mapping: NameMapping | None = None  # on top of the settings' [mapping]
    runoff: RunoffOverride | None = None  # on top of the settings' [runoff]

    @model_validator(mode="after")
    def _one_location(self) -> IngestSource:
        if self.kind == "observations" and self.plan is not None:
            raise ValueError(f"ingest source {self.name!r}: observations make no plan")
        if (self.folder is None) == (self.url is None):
            raise ValueError(f"ingest source {self.name!r}: give exactly one of folder or url")
        if self.url is not None and not self.url.startswith(("http://", "https://")):
            raise ValueError(f"ingest source {self.name!r}: url must be http:// or https://")
        if self.interval_s is not None and self.cron is not None:
            raise ValueError(f"ingest source {self.name!r}: give interval_s or cron, not both")
        return self

    @property
    def location(self) -> str:
        return str(self.folder / self.glob) if self.folder is not None else str(self.url)


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="CCMPC_", extra="forbid")

    # a SQLite file (relative: in the current folder) or a SQLAlchemy URL of a database server,
    # e.g. postgresql+psycopg://user:password@host:5432/ccmpc (docs/deployment.md)
    database: Path | str = Path("ccmpc.db")
    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    # the networks served: shipped names (solver/network/shipped) or paths of description files
    # (docs/networks.md); the first is the default. Each is loaded and validated at start.
    networks: list[str] = Field(default_factory=lambda: ["astlingen"], min_length=1)
    workers: int = Field(2, ge=0, le=64)  # job worker processes; 0 = do not run jobs
    # the jobs' SWMM copies and caches; default: a temporary directory (see work_path), never
    # beside the database
    workdir: Path | None = None
    reads_open: bool = False  # reads without a token
    max_upload_bytes: int = Field(5_000_000, ge=1)
    poll_s: float = Field(0.5, gt=0)  # how often the job runner looks for queued jobs
    max_attempts: int = Field(2, ge=1)  # a job interrupted by a restart is re-run this often
    # several instances on one database (docs/deployment.md): this instance's id (default:
    # host:pid:random) and the length of its lease and of the leader lease, renewed every third
    instance_id: str | None = None
    lease_s: float = Field(30.0, ge=0.3)
    stale_after_s: float = Field(3600.0, gt=0)  # a plan's forecast older than this is stale
    # closed-loop runs (and sweep members) on a dask.distributed cluster, e.g. tcp://host:8786;
    # None or "local": the service's own worker processes
    executor: str | None = None
    # browser origins allowed to call the API from another site (CORS); empty: none (closed)
    cors_origins: list[str] = Field(default_factory=list)
    # requests with an unknown or revoked token from one client address within a minute before
    # that address gets 429 (with Retry-After); 0: no limit
    auth_failures_per_minute: int = Field(20, ge=0, le=1000)
    # reverse proxies (addresses or CIDR networks) whose X-Forwarded-For / Forwarded header names
    # the client address that limit counts; empty: trust none, count the peer's address
    trusted_proxies: list[str] = Field(default_factory=list)
    ingest: list[IngestSource] = Field(default_factory=list)
    mapping: NameMapping = Field(default_factory=NameMapping)  # ids, units, fill
    runoff: RunoffSettings = Field(default_factory=RunoffSettings)  # starting state
    operations: OperationsSettings = Field(default_factory=OperationsSettings)
    alarms: AlarmSettings = Field(default_factory=AlarmSettings)
    targets: Targets = Field(default_factory=list)  # where alarms and settings are delivered
    _work_tmp: Path | None = PrivateAttr(None)

    @field_validator("networks")
    @classmethod
    def _networks(cls, value: list[str]) -> list[str]:
        out = [entry.strip() for entry in value]
        for entry in out:
            if not entry:
                raise ValueError("networks: an entry is empty; give a network name or a path")
        dupes = sorted({e for e in out if out.count(e) > 1})
        if dupes:
            raise ValueError(f"networks: {', '.join(map(repr, dupes))} given more than once")
        return out

    @field_validator("cors_origins")
    @classmethod
    def _origins(cls, value: list[str]) -> list[str]:
        out = []
        for origin in value:
            origin = origin.strip().rstrip("/")
            if origin != "*" and not _ORIGIN.fullmatch(origin):
                raise ValueError(
                    f"cors_origins: {origin!r} is not an origin (scheme://host[:port], no path) "
                    "or '*'"
                )
            out.append(origin)
        return out

    @field_validator("trusted_proxies")
    @classmethod
    def _proxies(cls, value: list[str]) -> list[str]:
        out = []
        for entry in value:
            try:
                out.append(str(ipaddress.ip_network(entry.strip(), strict=False)))
            except ValueError:
                raise ValueError(
                    f"trusted_proxies: {entry!r} is not an IP address or network (CIDR, e.g. "
                    "10.0.0.0/8)"
                ) from None
        return out

    @field_validator("database", mode="before")
    @classmethod
    def _database(cls, value: Any) -> Path | str:
        text = str(value).strip()
        if "://" in text:
            return text  # a URL, as given
        if not text:
            raise ValueError("database: empty; give a file path or a SQLAlchemy URL")
        return Path(value)

    @property
    def database_is_file(self) -> bool:
        """SQLite in a file (not a database server's URL)."""
        return isinstance(self.database, Path)

    @property
    def database_url(self) -> str:
        if isinstance(self.database, Path):
            return f"sqlite:///{self.database}"
        return self.database

    def runoff_params(self, src: IngestSource | None = None) -> dict[str, Any]:
        """A run-off job's params from ``[runoff]`` (and a source's own)."""
        if isinstance(self.database, Path):
            default = self.database.parent / f"{self.database.stem}-runoff-states"
        else:
            default = self.work_path / "runoff-states"
        if src is None:
            return self.runoff.job_params(default)
        return self.runoff.job_params(default, src.runoff, src.interval_s)

    @property
    def work_path(self) -> Path:
        """``workdir``, or (unset) a temporary directory made on first use in the system's
        temporary folder. ``ccmpc serve`` sets ``workdir`` to one it removes when it stops."""
        if self.workdir is not None:
            return self.workdir
        if self._work_tmp is None:
            self._work_tmp = Path(tempfile.mkdtemp(prefix="ccmpc-work-"))
        return self._work_tmp


def load_settings(config: Path | None = None, **overrides: Any) -> Settings:
    """Settings from the TOML file (if any), then the environment, then ``overrides``."""
    data: dict[str, Any] = {}
    if config is not None:
        try:
            data = tomllib.loads(Path(config).read_text(encoding="utf-8"))
        except OSError as exc:
            raise ValueError(f"config: cannot read {config}: {exc.strerror}") from exc
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"config: {config} is not valid TOML: {exc}") from exc
    env = Settings()  # environment and defaults
    merged = env.model_dump(exclude_unset=True) | data
    merged |= {k: v for k, v in overrides.items() if v is not None}
    return Settings(**merged)
