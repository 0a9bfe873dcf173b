"""The ``[alarms]`` table (rule thresholds) and ``[[targets]]`` (where alarms and settings
are delivered) of the service settings.

Example::

    [alarms]
    cso_expected_m3 = 1.0        # a tank's planned spill over the horizon above this
    fill_pct = 90.0              # a tank fuller than this now
    time_to_overflow_s = 1800    # the planned (or gamma-quantile) volume reaches the top sooner
    fill_deadband_pct = 5.0      # fill_high clears only below fill_pct minus this
    # cso_deadband_m3: unset, half of cso_expected_m3; time_to_overflow_deadband_s = 300
    cso_volume_change_pct = 25   # an open cso_expected whose volume changed this much (and
    cso_volume_change_m3 = 10    # by this many m3) since its last message: a new message
    cso_onset_shift_s = 600      # ... or whose onset moved this much
    loop_silent_s = 900          # no control step for this long: the loop is not running
    gateways = ["plc-observe"]   # gateways' token names: quiet > gateway_silent_s
    # forecast_max_age_s / observation_max_age_s: unset, the [operations] ages

    [[targets]]
    kind = "webhook"
    name = "scada"
    url = "https://scada.example.org/ccmpc"
    secret_env = "CCMPC_SCADA_SECRET"     # or secret = "..."
    events = ["alarms", "settings"]

    [[targets]]
    kind = "email"
    name = "on-call"
    host = "smtp.example.org"
    port = 587
    security = "starttls"
    username = "ccmpc"
    password_env = "CCMPC_SMTP_PASSWORD"
    sender = "ccmpc@example.org"
    to = ["on-call@example.org"]

The secrets are read once, when the settings are loaded; a ``*_env`` variable that is not set
is an error then, not at the first alarm. Credentials never travel without TLS: a webhook's
``url`` is https (its signature is made with the secret, and the messages carry the settings),
an e-mail target with a username uses ``starttls`` or ``ssl``, unless the host is loopback or
the target says ``allow_insecure = true`` (then a warning in the log when the settings load).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Literal
from urllib.parse import urlsplit

from pydantic import AfterValidator, BaseModel, Field, SecretStr, model_validator

from backend.config.operations import OperationsSettings
from backend.config.transport import plain_text_credentials

EventKind = Literal["alarms", "settings"]


class AlarmSettings(BaseModel):
    """Thresholds of the alarm rules (docs/operations.md)."""

    model_config = {"extra": "forbid"}

    enabled: bool = True  # off: no rule is evaluated (the outbox still delivers settings)
    # a tank's planned overflow volume within the horizon above this raises "cso_expected"
    cso_expected_m3: float = Field(1.0, gt=0)
    fill_pct: float = Field(90.0, gt=0, le=100)  # a tank fuller than this now: "fill_high"
    # the planned trajectory (or its gamma-quantile) reaches the tank's top sooner than this
    time_to_overflow_s: float = Field(1800.0, gt=0)
    # older: "forecast_old" / "observation_old"; None: the [operations] ages (the ones that
    # make the loop call a forecast stale or a tank's state an estimate)
    forecast_max_age_s: float | None = Field(None, gt=0)
    observation_max_age_s: float | None = Field(None, gt=0)
    loop_silent_s: float = Field(900.0, gt=0)  # no control step for this long: the watchdog
    # the gateways watched, by their tokens' names: the observations a token sent (never a
    # batch's own source label) and the applied settings it posted; one quiet for longer than
    # gateway_silent_s raises "gateway_silent"
    gateways: list[str] = Field(default_factory=list)
    gateway_silent_s: float = Field(900.0, gt=0)
    # an applied setting (POST /operations/applied: what the actuator reports) further than
    # this from the setting in force at its time raises "applied_off" for its outlet
    applied_tolerance: float = Field(0.05, ge=0, le=1)
    # [operations] uncertainty = "learned": a forecast whose learned multiplicative bias (at any
    # lead time) leaves [1 / forecast_scale_band, forecast_scale_band], or whose additive bias
    # leaves +-forecast_offset_m3s, raises "forecast_bias" (the forecasting system has drifted)
    forecast_scale_band: float = Field(1.25, gt=1)
    forecast_offset_m3s: float = Field(0.05, gt=0)
    outbox_poll_s: float = Field(1.0, gt=0)  # how often the dispatcher looks for due messages
    # hysteresis: an open alarm of a threshold rule clears only once its value is past the
    # threshold by the deadband (below fill_pct - fill_deadband_pct, below cso_expected_m3 -
    # cso_deadband_m3, both times to overflow at or beyond time_to_overflow_s + its deadband)
    fill_deadband_pct: float = Field(5.0, ge=0)  # percentage points
    cso_deadband_m3: float | None = Field(None, ge=0)  # None: half of cso_expected_m3
    time_to_overflow_deadband_s: float = Field(300.0, ge=0)
    # a material change of an open cso_expected since its last message (raised or changed):
    # the volume by at least cso_volume_change_pct % of it and cso_volume_change_m3, or the
    # onset by at least cso_onset_shift_s; with a change of severity, a delivered "escalated"
    # (worse) or "updated" (better) that re-opens the acknowledgement
    cso_volume_change_pct: float = Field(25.0, gt=0)
    cso_volume_change_m3: float = Field(10.0, ge=0)
    cso_onset_shift_s: float = Field(600.0, gt=0)

    @model_validator(mode="after")
    def _deadbands(self) -> AlarmSettings:
        if self.fill_deadband_pct >= self.fill_pct:
            raise ValueError(
                f"fill_deadband_pct ({self.fill_deadband_pct:g}) must be below fill_pct "
                f"({self.fill_pct:g}): fill_high would never clear"
            )
        if self.cso_deadband_m3 is not None and self.cso_deadband_m3 >= self.cso_expected_m3:
            raise ValueError(
                f"cso_deadband_m3 ({self.cso_deadband_m3:g}) must be below cso_expected_m3 "
                f"({self.cso_expected_m3:g}): cso_expected would never clear"
            )
        return self

    @property
    def fill_clear_pct(self) -> float:
        """An open fill_high holds at or above this fill (%)."""
        return self.fill_pct - self.fill_deadband_pct

    @property
    def cso_clear_m3(self) -> float:
        """An open cso_expected holds at or above this planned volume (m3)."""
        band = (
            self.cso_deadband_m3 if self.cso_deadband_m3 is not None else self.cso_expected_m3 / 2
        )
        return self.cso_expected_m3 - band

    def resolved(self, operations: OperationsSettings) -> AlarmSettings:
        """These thresholds with the unset ages taken from ``operations``."""
        return self.model_copy(
            update={
                "forecast_max_age_s": self.forecast_max_age_s or operations.forecast_max_age_s,
                "observation_max_age_s": self.observation_max_age_s
                or operations.observation_max_age_s,
            }
        )


def _secret(name: str, field: str, value: SecretStr | None, env: str | None) -> SecretStr | None:
    """``value``, or the environment variable ``env`` (not both)."""
    if value is not None and env is not None:
        raise ValueError(f"target {name!r}: give {field} or {field}_env, not both")
    if env is None:
        return value
    if env not in os.environ:
        raise ValueError(f"target {name!r}: {field}_env names {env!r}, which is not set")
    return SecretStr(os.environ[env])


def _alarms_only() -> list[Literal["alarms"]]:
    return ["alarms"]


def _alarm_events() -> list[EventKind]:
    return ["alarms"]


class _Target(BaseModel):
    model_config = {"extra": "forbid"}

    name: str = Field(min_length=1, max_length=100)
    timeout_s: float = Field(10.0, gt=0, le=300)
    max_attempts: int = Field(5, ge=1, le=100)
    backoff_s: float = Field(5.0, gt=0)  # the first retry's wait; it doubles each time

    def wants(self, kind: str) -> bool:
        return kind in getattr(self, "events", ())

    def backoff(self, attempts: int) -> float:
        """The wait after the ``attempts``-th failed attempt (at most an hour)."""
        return float(min(self.backoff_s * 2 ** max(attempts - 1, 0), 3600.0))


class WebhookTarget(_Target):
    """An HTTP POST of the JSON message, signed with HMAC-SHA256 of the body."""

    kind: Literal["webhook"] = "webhook"
    url: str
    secret: SecretStr | None = None
    secret_env: str | None = None
    events: list[EventKind] = Field(default_factory=_alarm_events, min_length=1)
    allow_insecure: bool = False  # http:// to a host that is not loopback (a warning at start)

    @model_validator(mode="after")
    def _check(self) -> WebhookTarget:
        if not self.url.startswith(("http://", "https://")):
            raise ValueError(f"target {self.name!r}: url must be http:// or https://")
        self.secret = _secret(self.name, "secret", self.secret, self.secret_env)
        if self.secret is None or not self.secret.get_secret_value():
            raise ValueError(
                f"target {self.name!r}: a webhook needs its signing secret (secret or secret_env)"
            )
        try:
            host = urlsplit(self.url).hostname
        except ValueError:
            host = None
        if not host:
            raise ValueError(f"target {self.name!r}: url has no host")
        if self.url.startswith("http://"):
            plain_text_credentials(f"target {self.name!r}", host, self.allow_insecure)
        return self

    @property
    def key(self) -> bytes:
        assert self.secret is not None  # checked above
        return self.secret.get_secret_value().encode("utf-8")


class EmailTarget(_Target):
    """One e-mail per alarm change over SMTP (plain, STARTTLS or SMTPS)."""

    kind: Literal["email"] = "email"
    host: str = Field(min_length=1)
    port: int = Field(587, ge=1, le=65535)
    security: Literal["none", "starttls", "ssl"] = "starttls"
    ca_file: Path | None = None  # trust this CA (a private server); default: the system's
    username: str | None = None
    password: SecretStr | None = None
    password_env: str | None = None
    sender: str = Field(min_length=3)
    to: list[str] = Field(min_length=1)
    events: list[Literal["alarms"]] = Field(default_factory=_alarms_only, min_length=1)
    # a login with security = "none" to a host that is not loopback (a warning at start)
    allow_insecure: bool = False

    @model_validator(mode="after")
    def _check(self) -> EmailTarget:
        self.password = _secret(self.name, "password", self.password, self.password_env)
        if self.password is not None and self.username is None:
            raise ValueError(f"target {self.name!r}: a password needs a username")
        if self.security == "none" and self.username is not None:
            plain_text_credentials(f"target {self.name!r}", self.host, self.allow_insecure)
        for addr in [self.sender, *self.to]:
            if "@" not in addr:
                raise ValueError(f"target {self.name!r}: {addr!r} is not an e-mail address")
        return self


Target = Annotated[WebhookTarget | EmailTarget, Field(discriminator="kind")]


def _unique(targets: list[WebhookTarget | EmailTarget]) -> list[WebhookTarget | EmailTarget]:
    names = [t.name for t in targets]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ValueError(f"targets: {', '.join(map(repr, dupes))} named more than once")
    return targets


#: ``Settings.targets``: every place alarms and settings are delivered to
Targets = Annotated[list[Target], AfterValidator(_unique)]
