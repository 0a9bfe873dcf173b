"""``gateway.toml``: the service, the plant's protocol (OPC UA or MQTT) and the map from the
network's names to the plant's.

Example (docs/gateway.md has the reference)::

    network = "astlingen"
    state = "/var/lib/ccmpc-gateway/gateway.db"   # the disk queue and the cached safe rule

    [service]
    url = "https://ccmpc.example.org"
    observe_token_env = "CCMPC_OBSERVE_TOKEN"     # POST /observations
    operate_token_env = "CCMPC_OPERATE_TOKEN"     # GET /operations/current, POST /applied

    [opcua]
    endpoint = "opc.tcp://plc.example.org:4840"
    security = "Basic256Sha256"
    mode = "SignAndEncrypt"
    certificate = "/etc/ccmpc-gateway/client.der"
    private_key = "/etc/ccmpc-gateway/client.pem"

    [tanks.T1]
    node = "ns=2;s=T1.Level"
    unit = "cm"

    [outlets.V2]
    setpoint = "ns=2;s=V2.Setpoint"
    feedback = "ns=2;s=V2.Position"

Tokens are never written in the file: the file names the environment variables that hold them
(an observe and an operate token; a write token is refused). Every problem is reported at once,
each with the key it is about (``tanks.T1.unit: ...``).
"""

from __future__ import annotations

import math
import os
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, SecretStr, ValidationError, model_validator

#: the SI unit of each quantity (the default); the gateway sends the unit it is given on and the
#: service converts: which units it accepts the service says (GET /networks/{name}
#: ``observation_units``), checked when the gateway starts (loop.Gateway.describe)
SI = {"depth": "m", "volume": "m3"}


class GatewayConfigError(ValueError):
    """The configuration cannot be used; the message names every key at fault."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")


def _env(env: str, key: str) -> SecretStr:
    value = os.environ.get(env)
    if not value:
        raise ValueError(f"{key} names the environment variable {env!r}, which is not set")
    return SecretStr(value)


class ServiceConfig(_Section):
    """Where the service is and the two tokens the gateway uses."""

    url: str
    observe_token_env: str = Field("CCMPC_OBSERVE_TOKEN", min_length=1)
    operate_token_env: str = Field("CCMPC_OPERATE_TOKEN", min_length=1)
    timeout_s: float = Field(10.0, gt=0, le=300)  # one request
    connect_timeout_s: float = Field(3.0, gt=0, le=300)
    # after posting a step's levels, how long to wait for the service's settings of that step
    settings_wait_s: float = Field(20.0, ge=0, le=3600)
    ca_file: Path | None = None  # trust this CA for https (a private one); default: the system's
    _observe: SecretStr | None = None
    _operate: SecretStr | None = None

    @model_validator(mode="after")
    def _check(self) -> ServiceConfig:
        self.url = self.url.rstrip("/")
        if not self.url.startswith(("http://", "https://")):
            raise ValueError(f"service.url: must be http:// or https://, got {self.url!r}")
        self._observe = _env(self.observe_token_env, "service.observe_token_env")
        self._operate = _env(self.operate_token_env, "service.operate_token_env")
        return self

    @property
    def observe_token(self) -> str:
        assert self._observe is not None
        return self._observe.get_secret_value()

    @property
    def operate_token(self) -> str:
        assert self._operate is not None
        return self._operate.get_secret_value()


class OpcUaConfig(_Section):
    """The plant's OPC UA server."""

    endpoint: str
    security: Literal["None", "Basic256Sha256"] = "None"
    mode: Literal["Sign", "SignAndEncrypt"] = "SignAndEncrypt"
    certificate: Path | None = None  # the gateway's client certificate (DER or PEM)
    private_key: Path | None = None  # its private key (PEM)
    server_certificate: Path | None = None  # pin the server's certificate (optional)
    # the gateway's application URI: the URI in its certificate's subject alternative name
    application_uri: str = Field("urn:ccmpc:gateway", min_length=1)
    user: str | None = None
    password_env: str | None = None
    # "subscribe": data changes pushed by the server (and every level read at each step);
    # "poll": every level read each interval_s
    levels: Literal["subscribe", "poll"] = "subscribe"
    interval_s: float = Field(1.0, gt=0, le=3600)  # publishing or polling interval
    timeout_s: float = Field(5.0, gt=0, le=300)  # connecting and each request
    reconnect_s: float = Field(5.0, gt=0, le=3600)  # wait before connecting again
    _password: SecretStr | None = None

    @model_validator(mode="after")
    def _check(self) -> OpcUaConfig:
        if not self.endpoint.startswith("opc.tcp://"):
            raise ValueError(f"opcua.endpoint: must be opc.tcp://host:port, got {self.endpoint!r}")
        if self.security != "None":
            for key in ("certificate", "private_key"):
                path = getattr(self, key)
                if path is None:
                    raise ValueError(f"opcua.{key}: security {self.security} needs it")
                if not Path(path).is_file():
                    raise ValueError(f"opcua.{key}: no file {str(path)!r}")
        if self.password_env is not None:
            if self.user is None:
                raise ValueError("opcua.password_env: a password needs opcua.user")
            self._password = _env(self.password_env, "opcua.password_env")
        return self

    @property
    def password(self) -> str | None:
        return None if self._password is None else self._password.get_secret_value()


class MqttConfig(_Section):
    """The plant's MQTT broker."""

    host: str = Field(min_length=1)
    port: int = Field(1883, ge=1, le=65535)
    tls: bool = False
    ca_file: Path | None = None  # with tls: trust this CA; default: the system's
    user: str | None = None
    password_env: str | None = None
    client_id: str = Field("ccmpc-gateway", min_length=1, max_length=128)
    qos: Literal[0, 1, 2] = 1
    retain: bool = True  # setpoints are published retained (a restarted PLC reads the last)
    # the payload of a level or feedback message: a number, or JSON with the number at json_key
    payload: Literal["number", "json"] = "number"
    json_key: str = "value"
    keepalive_s: int = Field(30, ge=5, le=3600)
    reconnect_s: float = Field(5.0, gt=0, le=3600)
    _password: SecretStr | None = None

    @model_validator(mode="after")
    def _check(self) -> MqttConfig:
        if self.password_env is not None:
            if self.user is None:
                raise ValueError("mqtt.password_env: a password needs mqtt.user")
            self._password = _env(self.password_env, "mqtt.password_env")
        if self.ca_file is not None and not self.tls:
            raise ValueError("mqtt.ca_file: only with tls = true")
        return self

    @property
    def password(self) -> str | None:
        return None if self._password is None else self._password.get_secret_value()


class TankMap(_Section):
    """One tank's level (or volume) on the plant: value_sent = raw * scale + offset, in unit."""

    node: str | None = Field(None, min_length=1)  # OPC UA node id, e.g. "ns=2;s=T1.Level"
    topic: str | None = Field(None, min_length=1)  # MQTT topic
    quantity: Literal["depth", "volume"] = "depth"
    unit: str = "m"
    scale: float = 1.0
    offset: float = 0.0

    @model_validator(mode="after")
    def _check(self) -> TankMap:
        if not self.unit.strip():
            raise ValueError(f"unit: empty; give a unit of {self.quantity} ({SI[self.quantity]})")
        if not (math.isfinite(self.scale) and self.scale != 0 and math.isfinite(self.offset)):
            raise ValueError("scale must be finite and not 0, offset finite")
        return self

    def value(self, raw: float) -> float:
        return raw * self.scale + self.offset


class OutletMap(_Section):
    """One outlet's actuator: plant_value = setting * scale + offset (a setting is 0..1 open).

    ``feedback`` is where the actuator reports its position (same scale); without it the
    gateway reports the setpoint it wrote as applied. ``safe`` is this outlet's safe rule until
    the service has told the gateway its own (then the service's wins)."""

    setpoint: str = Field(min_length=1)  # OPC UA node id or MQTT topic
    feedback: str | None = Field(None, min_length=1)
    scale: float = 1.0  # e.g. 100 for a PLC in percent
    offset: float = 0.0
    tolerance: float | None = Field(None, ge=0, le=1)  # default: [control] tolerance
    safe: float | None = Field(None, ge=0, le=1)

    @model_validator(mode="after")
    def _check(self) -> OutletMap:
        if not (math.isfinite(self.scale) and self.scale != 0 and math.isfinite(self.offset)):
            raise ValueError("scale must be finite and not 0, offset finite")
        return self

    def plant_value(self, setting: float) -> float:
        return setting * self.scale + self.offset

    def setting_of(self, raw: float) -> float:
        return (raw - self.offset) / self.scale


class ControlConfig(_Section):
    """Timing of the loop."""

    step_s: float | None = Field(None, gt=0, le=86400)  # default: the network's dt (service)
    # whose time the steps follow: "wall" (a plant), or "service": the service's clock (GET
    # /clock), for a replay or the digital twin (ccmpc twin --via opcua), read every
    # clock_poll_s and extrapolated at its speed in between
    clock: Literal["wall", "service"] = "wall"
    clock_poll_s: float = Field(0.2, gt=0, le=60)
    tolerance: float = Field(0.02, ge=0, le=1)  # feedback further from the setpoint is reported
    feedback_wait_s: float = Field(10.0, ge=0, le=600)  # how long the actuators may take
    batch_s: float = Field(5.0, gt=0, le=3600)  # send queued readings at least this often
    max_batch: int = Field(500, ge=1, le=10_000)  # readings per POST /observations


class GatewayConfig(_Section):
    network: str = Field(min_length=1, max_length=255)
    state: Path = Path("gateway.db")  # the SQLite file: queue, settings held, safe rule
    source: str = Field("gateway", min_length=1, max_length=100)  # the batches' "source"
    timestamps: Literal["gateway", "source"] = "gateway"  # a reading's time: ours, or the plant's
    service: ServiceConfig
    opcua: OpcUaConfig | None = None
    mqtt: MqttConfig | None = None
    control: ControlConfig = Field(default_factory=ControlConfig)
    tanks: dict[str, TankMap] = Field(min_length=1)
    outlets: dict[str, OutletMap] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _check(self) -> GatewayConfig:
        if (self.opcua is None) == (self.mqtt is None):
            raise ValueError("give exactly one of [opcua] or [mqtt]")
        key, other = ("node", "topic") if self.opcua is not None else ("topic", "node")
        proto = "OPC UA" if self.opcua is not None else "MQTT"
        problems = []
        for name, tank in self.tanks.items():
            if getattr(tank, key) is None:
                problems.append(f"tanks.{name}.{key}: missing ({proto})")
            if getattr(tank, other) is not None:
                problems.append(f"tanks.{name}.{other}: not used with {proto}; give {key}")
        if problems:
            raise ValueError("; ".join(problems))
        return self

    @property
    def protocol(self) -> Literal["opcua", "mqtt"]:
        return "opcua" if self.opcua is not None else "mqtt"

    def tolerance(self, outlet: str) -> float:
        tol = self.outlets[outlet].tolerance
        return self.control.tolerance if tol is None else tol


def _where(loc: tuple[Any, ...]) -> str:
    return ".".join(str(p) for p in loc if not str(p).startswith("function-"))


def problems(exc: ValidationError) -> list[str]:
    """One line per problem, each starting with its key (``tanks.T1.unit: ...``)."""
    out = []
    for err in exc.errors():
        msg = str(err["msg"]).removeprefix("Value error, ")
        where = _where(tuple(err["loc"]))
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        head, sep, rest = msg.partition(": ")
        if where and sep and head.isidentifier():  # "unit: ..." of the model at ``where``
            where, msg = f"{where}.{head}", rest
        out.append(f"{where}: {msg}" if where and not msg.startswith(where) else msg)
    return out


def parse_config(data: dict[str, Any], origin: str = "gateway.toml") -> GatewayConfig:
    try:
        return GatewayConfig.model_validate(data)
    except ValidationError as exc:
        lines = "\n".join(f"  {p}" for p in problems(exc))
        raise GatewayConfigError(f"{origin}:\n{lines}") from None


def load_config(path: Path) -> GatewayConfig:
    """The configuration in ``path`` (TOML); :class:`GatewayConfigError` with every problem.
    A relative ``state`` or certificate path is relative to the file's folder."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise GatewayConfigError(f"{path}: cannot read it: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise GatewayConfigError(f"{path}: not valid TOML: {exc}") from None
    base = Path(path).resolve().parent
    if isinstance(data.get("state"), str) and not Path(data["state"]).is_absolute():
        data["state"] = str(base / data["state"])
    ua = data.get("opcua")
    if isinstance(ua, dict):
        for key in ("certificate", "private_key", "server_certificate"):
            if isinstance(ua.get(key), str) and not Path(ua[key]).is_absolute():
                ua[key] = str(base / ua[key])
    return parse_config(data, str(path))
