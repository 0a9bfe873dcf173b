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
    headers_env = { "Authorization" = "CCMPC_FEED_TOKEN" }  # the value from the environment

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
import os
import re
import tempfile
import tomllib
from pathlib import Path
from typing import Any, Literal
from urllib.parse import unquote_plus, urlsplit

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    SecretStr,
    field_validator,
    model_validator,
)
from pydantic_settings import BaseSettings, SettingsConfigDict

from backend.config.accounts import AccountSettings
from backend.config.alarms import AlarmSettings, Targets
from backend.config.limits import UploadLimits
from backend.config.operations import OperationsSettings
from backend.config.runoff import RunoffOverride, RunoffSettings
from backend.config.transport import plain_text_credentials, redact_url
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
    """A folder with a glob, or an HTTP(S) URL (docs/settings.md "URL sources").

    A URL source sends what the settings give from environment variables (``headers_env``,
    ``query_env``, ``username`` with ``password_env``; read once, when the settings load, and
    an unset variable is an error then), fetches only public addresses (``allow_private``),
    follows no redirect (``redirects``) and only the hosts of ``allowed_hosts`` if any. Its
    :attr:`location`, as stored and shown, has no user info and no query values.
    """

    model_config = ConfigDict(extra="forbid")

    name: str = Field(min_length=1, max_length=100)
    folder: Path | None = None
    glob: str = "*"
    url: str | None = None
    kind: IngestKindName = "inflow"
    interval_s: float | None = Field(None, gt=0)
    cron: str | None = None
    plan: PlanTrigger | None = None
    timeout_s: float = Field(30.0, gt=0)  # a URL's whole fetch, connecting included
    # the served network (by name) its files belong to; None: the default network
    network: str | None = Field(None, min_length=1, max_length=255)
    mapping: NameMapping | None = None  # on top of the settings' [mapping]
    runoff: RunoffOverride | None = None  # on top of the settings' [runoff]
    # --- URL sources only ---
    # "none": a redirect is an error; "same-origin": followed to the same scheme, host and port
    redirects: Literal["none", "same-origin"] = "none"
    # the hosts it may fetch from (names as in the URL, "*.example.org" for subdomains); empty: any
    allowed_hosts: list[str] = Field(default_factory=list)
    allow_private: bool = False  # fetch from loopback, private and link-local addresses too
    headers_env: dict[str, str] = Field(default_factory=dict)  # header -> environment variable
    query_env: dict[str, str] = Field(default_factory=dict)  # query parameter -> variable
    username: str | None = None  # HTTP basic authentication, with password_env
    password_env: str | None = None
    allow_insecure: bool = False  # credentials over http:// to a host that is not loopback
    _headers: dict[str, SecretStr] = PrivateAttr(default_factory=dict)
    _query: dict[str, SecretStr] = PrivateAttr(default_factory=dict)
    _password: SecretStr | None = PrivateAttr(None)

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
        if self.url is None:
            given = sorted(k for k in _URL_ONLY if k in self.model_fields_set)
            if given:
                raise ValueError(
                    f"ingest source {self.name!r}: {', '.join(given)} only for a url source"
                )
            return self
        self._check_url(self.url)
        return self

    def _check_url(self, url: str) -> None:
        what = f"ingest source {self.name!r}"
        try:
            parts = urlsplit(url)
            parts.port  # noqa: B018 (raises on a bad port)
        except ValueError as exc:
            raise ValueError(f"{what}: url cannot be parsed: {exc}") from None
        if not parts.hostname:
            raise ValueError(f"{what}: url has no host")
        if "@" in parts.netloc:
            raise ValueError(
                f"{what}: no user or password in the url (it is shown and stored); give "
                "username and password_env"
            )
        self.allowed_hosts = [h.strip().rstrip(".").lower() for h in self.allowed_hosts]
        if self.allowed_hosts and not self.host_allowed(parts.hostname):
            raise ValueError(
                f"{what}: the url's host {parts.hostname!r} is not in allowed_hosts "
                f"{self.allowed_hosts}"
            )
        self._headers = {
            h: _env(what, f"headers_env[{h!r}]", v) for h, v in self.headers_env.items()
        }
        self._query = {q: _env(what, f"query_env[{q!r}]", v) for q, v in self.query_env.items()}
        if (self.username is None) != (self.password_env is None):
            raise ValueError(f"{what}: give username and password_env together")
        if self.username is not None and "authorization" in {h.lower() for h in self.headers_env}:
            raise ValueError(f"{what}: give username or an Authorization header, not both")
        if self.password_env is not None:
            self._password = _env(what, "password_env", self.password_env)
        if parts.scheme == "http" and (self._headers or self._query or self.username is not None):
            plain_text_credentials(what, parts.hostname, self.allow_insecure)

    def host_allowed(self, host: str) -> bool:
        """``host`` is one of ``allowed_hosts`` (any host when that is empty)."""
        if not self.allowed_hosts:
            return True
        host = host.rstrip(".").lower()
        return any(
            host == h or (h.startswith("*.") and host.endswith(h[1:])) for h in self.allowed_hosts
        )

    @property
    def headers(self) -> dict[str, str]:
        """The headers a fetch sends (their values from ``headers_env``)."""
        return {h: v.get_secret_value() for h, v in self._headers.items()}

    @property
    def query(self) -> dict[str, str]:
        """The query parameters added to the url (their values from ``query_env``)."""
        return {q: v.get_secret_value() for q, v in self._query.items()}

    @property
    def basic_auth(self) -> tuple[str, str] | None:
        if self.username is None or self._password is None:
            return None
        return self.username, self._password.get_secret_value()

    def secrets(self) -> list[str]:
        """Every value a message about this source must not show: the header, query and
        password values given by the environment, and the url's query values of 8 characters
        or more."""
        out = [v.get_secret_value() for v in (*self._headers.values(), *self._query.values())]
        if self._password is not None:
            out.append(self._password.get_secret_value())
        out = [s for s in out if len(s) >= 4]
        if self.url is not None:  # its query values, those long enough to be keys
            values = [p.split("=", 1)[-1] for p in urlsplit(self.url).query.split("&") if p]
            out += [v for raw in values for v in (raw, unquote_plus(raw)) if len(v) >= 8]
        return sorted(set(out), key=len, reverse=True)

    @property
    def location(self) -> str:
        """Where it reads, as stored and shown: the folder and glob, or the url redacted."""
        return (
            str(self.folder / self.glob) if self.folder is not None else redact_url(str(self.url))
        )


#: the settings of an ingest source that only a url source takes
_URL_ONLY = (
    "redirects",
    "allowed_hosts",
    "allow_private",
    "headers_env",
    "query_env",
    "username",
    "password_env",
    "allow_insecure",
)


def _env(what: str, field: str, name: str) -> SecretStr:
    """The environment variable ``name`` (ValueError if it is not set)."""
    if name not in os.environ:
        raise ValueError(f"{what}: {field} names {name!r}, which is not set")
    return SecretStr(os.environ[name])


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
    # the worker processes' niceness (added to the service's): their SWMM runs yield the CPU to
    # the API's reads and the operations loop; 0: the same priority as the service
    worker_nice: int = Field(10, ge=0, le=19)
    # the jobs' SWMM copies and caches; default: a temporary directory (see work_path), never
    # beside the database
    workdir: Path | None = None
    reads_open: bool = False  # reads without a token
    max_upload_bytes: int = Field(5_000_000, ge=1)
    # what an upload or ingested file may declare, the NetCDF reader's child (config/limits.py)
    limits: UploadLimits = Field(default_factory=UploadLimits)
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
    accounts: AccountSettings = Field(default_factory=AccountSettings)  # sessions, lock-out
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
