"""The digital twin's side of the REST contract: posts that are never lost, the service's
settings in force, and the loop that couples SWMM's clock to the service's.

- :class:`Outbox`: observations, forecasts and applied settings in one first-in-first-out queue.
  A post that fails for a reason that may pass (no connection, a timeout, 5xx, 429, 503 busy)
  stays at the head and is retried with exponential backoff; nothing behind it overtakes it, so
  the service sees every post once (observations are idempotent by time and sensor, a resent
  post that had arrived is "unchanged") and in order. A post the service rejects for good (4xx)
  is dropped and logged.
- :class:`Service`: the calls that are answered at once (health, the token's scope, the replay
  clock, the settings in force).
- :func:`run_twin`: one control step after another (see its docstring for the order).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any, Protocol

import httpx

from solver.forecast import InflowForecast
from solver.formats import inflow_json
from solver.network import Network
from solver.plant import Plant, Reading, safe_settings

Log = Callable[[str], None]
#: Statuses after which the same request may succeed later.
TRANSIENT = frozenset({408, 425, 429, 500, 502, 503, 504})
POLL_S = 0.02  # wall seconds between two looks at /operations/current


def iso(t: datetime) -> str:
    """ISO 8601 UTC with a ``Z`` (whole seconds: the model's clock)."""
    return t.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def parse_time(text: object) -> datetime | None:
    """An ISO 8601 time from the service as aware UTC (no offset: UTC); None if it is none."""
    if not isinstance(text, str):
        return None
    try:
        t = datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        return None
    return t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)


@dataclass
class Post:
    """One request of the outbox."""

    what: str  # "observations", "forecast", "applied": for the log and the counts
    path: str  # under /api/v1
    params: dict[str, str]
    json: dict[str, Any] | None = None
    file: tuple[str, bytes, str] | None = None  # multipart "file": (name, content, media type)
    attempts: int = 0


class Outbox:
    """Posts in order, each delivered once; see the module's docstring."""

    def __init__(
        self,
        client: httpx.Client,
        log: Log,
        *,
        backoff_s: float = 0.05,
        backoff_max_s: float = 2.0,
    ) -> None:
        self.client = client
        self.log = log
        self.backoff_s = backoff_s
        self.backoff_max_s = backoff_max_s
        self.pending: deque[Post] = deque()
        self.retries = 0  # failed attempts that were tried again later
        self.sent: dict[str, int] = {}
        self.rejected: list[str] = []
        self._delay = 0.0
        self._next_try = 0.0
        self._failing = False

    def put(self, post: Post) -> None:
        self.pending.append(post)

    def flush(self) -> bool:
        """Send from the head until the queue is empty (True) or a post fails (False: the rest
        waits for its backoff). Does nothing before the backoff of the last failure is over."""
        if self.pending and time.monotonic() < self._next_try:
            return False
        while self.pending:
            post = self.pending[0]
            problem = self._send(post)
            if problem is None:
                self.pending.popleft()
                self.sent[post.what] = self.sent.get(post.what, 0) + 1
                continue
            if problem.startswith("rejected"):
                self.pending.popleft()
                self.rejected.append(f"{post.what}: {problem}")
                self.log(f"the service {problem}; the {post.what} post is dropped")
                continue
            self.retries += 1
            self._delay = min(self.backoff_max_s, max(self.backoff_s, 2.0 * self._delay))
            self._next_try = time.monotonic() + self._delay
            if not self._failing:
                self.log(f"{post.what} not delivered ({problem}); queued, retrying with backoff")
            self._failing = True
            return False
        if self._failing:
            self.log("the queued posts were delivered")
        self._failing = False
        self._delay = 0.0
        return True

    def drain(self, timeout_s: float) -> bool:
        """Flush until empty (True) or ``timeout_s`` wall seconds passed (False)."""
        end = time.monotonic() + timeout_s
        while not self.flush():
            if time.monotonic() >= end:
                return False
            time.sleep(max(0.0, min(self._next_try - time.monotonic(), end - time.monotonic())))
        return True

    def _send(self, post: Post) -> str | None:
        """None when delivered; else why ("rejected ..." when it will never be accepted)."""
        post.attempts += 1
        try:
            if post.file is not None:
                r = self.client.post(post.path, params=post.params, files={"file": post.file})
            else:
                r = self.client.post(post.path, params=post.params, json=post.json)
        except httpx.HTTPError as exc:
            return f"{type(exc).__name__}: {exc}"
        if r.status_code < 300:
            return None
        if r.status_code in TRANSIENT:
            return f"HTTP {r.status_code}"
        return f"rejected it: HTTP {r.status_code} {r.text[:300]}"


class Service:
    """The calls to the service that are not queued."""

    def __init__(self, client: httpx.Client, network: str) -> None:
        self.client = client
        self.network = network

    def check(self) -> str | None:
        """Why the twin cannot work with the service (None: it can): unreachable, the token
        refused, or a token without the write scope (the clock and the forecasts need it)."""
        try:
            self.client.get("/health").raise_for_status()
            me = self.client.get("/auth/me")
        except httpx.HTTPError as exc:
            return f"cannot reach the service at {self.client.base_url}: {exc}"
        if me.status_code in (401, 403):
            return f"the service refused the token (HTTP {me.status_code})"
        if me.status_code != 200:
            return f"GET /auth/me answered HTTP {me.status_code}"
        scope = me.json().get("scope")
        if scope != "write":
            return f"the token's scope is {scope!r}; the twin needs 'write' (clock, forecasts)"
        return None

    def set_clock(self, t: datetime, speed: float) -> tuple[bool, str]:
        """PUT /clock; (done, why not)."""
        try:
            r = self.client.put("/clock", json={"time": iso(t), "speed": speed})
        except httpx.HTTPError as exc:
            return False, f"{type(exc).__name__}: {exc}"
        if r.status_code == 200:
            return True, ""
        return False, f"HTTP {r.status_code} {r.text[:300]}"

    def current(self) -> tuple[dict[str, Any] | None, bool]:
        """GET /operations/current: (the step, or None; whether the service answered)."""
        try:
            r = self.client.get("/operations/current", params={"network": self.network})
        except httpx.HTTPError:
            return None, False
        if r.status_code != 200:
            return None, r.status_code < 500
        body = r.json()
        return (body if isinstance(body, dict) else None), True


@dataclass(frozen=True)
class TwinConfig:
    speed: float | None  # model seconds per wall second; None: as fast as the service answers
    forecast_every: int  # control steps between two forecasts
    rows: int  # forecast rows posted (the horizon plus the steps until the next forecast)
    wait_s: float  # wall seconds to wait for the service's settings of a step
    max_steps: int | None = None  # stop driving after this many steps (SWMM then runs on)
    source: str = "twin"

    @property
    def clock_speed(self) -> float:
        """The speed told to the service's clock: the twin's, or 1 when it runs flat out (the
        service's clock then stays within the step until the twin moves it on)."""
        return self.speed if self.speed is not None else 1.0


@dataclass
class TwinStats:
    steps: int = 0
    fresh_steps: int = 0  # steps with settings the service made for that step
    held_steps: int = 0  # steps with earlier settings still valid
    fallback_steps: int = 0  # steps the safe rule applied (the service's word or the twin's)
    local_fallback_steps: int = 0  # of them: decided by the twin (nothing valid from the service)
    clock_failures: int = 0
    max_gap_s: float = 0.0  # longest model-time stretch without settings made for the step
    events: list[str] = field(default_factory=list)


@dataclass
class _Held:
    settings: dict[str, float]
    valid_until: datetime | None
    source: str


def _observations(reading: Reading, source: str) -> dict[str, Any]:
    t = iso(reading.time)
    rows: list[dict[str, Any]] = []
    for tank, v in reading.volume.items():
        rows.append(
            {"time": t, "sensor": tank, "quantity": "volume", "value": max(0.0, v), "unit": "m3"}
        )
        rows.append(
            {
                "time": t,
                "sensor": tank,
                "quantity": "depth",
                "value": max(0.0, reading.depth[tank]),
                "unit": "m",
            }
        )
    return {"source": source, "observations": rows}


def forecast_post(
    forecast: InflowForecast, k: int, rows: int, issued: datetime, network: str
) -> Post:
    """Rows k..k+rows-1 of ``forecast`` (persistence past its end) as a JSON upload."""
    win = forecast.window(k, rows)
    data = inflow_json(issued, forecast.dt, list(forecast.names), win.mean, win.std)
    name = f"twin-{issued.strftime('%Y%m%dT%H%M%SZ')}.json"
    params = {"network": network, "kind": "inflow", "name": name, "min_steps": str(rows)}
    return Post("forecast", "/forecasts", params, file=(name, data, "application/json"))


def _settings_of(step: Mapping[str, Any], names: list[str]) -> dict[str, float] | None:
    raw = step.get("settings")
    if not isinstance(raw, dict):
        return None
    out: dict[str, float] = {}
    for n in names:
        v = raw.get(n)
        if isinstance(v, int | float) and not isinstance(v, bool):
            out[n] = float(v)
    return out


class _Pace:
    """Model time at ``speed`` times real time: step k starts ``k dt / speed`` wall seconds
    after the start (a twin that fell more than a step behind starts counting again)."""

    def __init__(self, speed: float | None, dt: float) -> None:
        self.step_wall = dt / speed if speed else 0.0
        self.anchor: float | None = None

    def next_start(self, k: int) -> float | None:
        """The monotonic time step k + 1 is due (None: no pace)."""
        if not self.step_wall or self.anchor is None:
            return None
        return self.anchor + (k + 1) * self.step_wall

    def wait(self, k: int) -> None:
        if not self.step_wall:
            return
        now = time.monotonic()
        if self.anchor is None:
            self.anchor = now - k * self.step_wall
        target = self.anchor + k * self.step_wall
        if target > now:
            time.sleep(target - now)
        elif now - target > self.step_wall:
            self.anchor = now - k * self.step_wall


def _wait_for_step(
    service: Service, t_k: datetime, wait_s: float, down_until: float | None
) -> dict[str, Any] | None:
    """The service's step for ``t_k`` (time >= t_k), polled for ``wait_s`` wall seconds;
    otherwise the last answer (None if none). While the service does not answer, polling stops
    at the monotonic time ``down_until`` (None: it does not stop early)."""
    start = time.monotonic()
    end = start + wait_s
    last: dict[str, Any] | None = None
    while True:
        step, ok = service.current()
        if step is not None:
            last = step
            t = parse_time(step.get("time"))
            if t is not None and t >= t_k:
                return step
        now = time.monotonic()
        if now >= end or (not ok and down_until is not None and now >= down_until):
            return last
        time.sleep(POLL_S)


@dataclass
class Decision:
    """What the twin applies at a step, and why."""

    settings: dict[str, float]
    note: str
    kind: str  # "fresh", "held", "service fallback", "local fallback"


def _decide(
    step: Mapping[str, Any] | None,
    held: _Held | None,
    t_k: datetime,
    names: list[str],
    safe: dict[str, float],
    safe_title: str = "",
) -> tuple[Decision, _Held | None]:
    """What to apply at ``t_k`` from the service's answer and the settings held before."""
    if step is not None and (settings := _settings_of(step, names)) is not None:
        t = parse_time(step.get("time"))
        until = parse_time(step.get("valid_until"))
        source = str(step.get("source", ""))
        expired = bool(step.get("expired")) or until is None or until <= t_k
        ident = f"step {step.get('step_id')} of {step.get('time')} ({source})"
        if not expired:
            held = _Held(settings, until, source)
            if t is not None and t >= t_k:
                kind = "service fallback" if source == "fallback" else "fresh"
                return Decision(settings, ident, kind), held
        elif source == "fallback":  # the service publishes its safe rule itself
            return Decision(
                settings, f"{ident}: expired, the service's safe rule", "service fallback"
            ), held
    if held is not None and held.valid_until is not None and held.valid_until > t_k:
        note = f"held: {held.source} settings valid until {iso(held.valid_until)}"
        return Decision(dict(held.settings), note, "held"), held
    last = iso(held.valid_until) if held is not None and held.valid_until else "never"
    note = f"twin fallback: no settings in force from the service (last valid until {last})"
    note += f"; the safe rule ({safe_title})" if safe_title else ""
    return Decision(dict(safe), note, "local fallback"), held


def _count(stats: TwinStats, d: Decision, gap: int, dt: float) -> int:
    """Count the decision; the steps without settings made for them so far (the gap)."""
    if d.kind == "fresh":
        stats.fresh_steps += 1
    elif d.kind == "held":
        stats.held_steps += 1
    else:
        stats.fallback_steps += 1
        stats.local_fallback_steps += d.kind == "local fallback"
    gap = 0 if d.kind == "fresh" else gap + 1
    stats.max_gap_s = max(stats.max_gap_s, gap * dt)
    return gap


class Link(Protocol):
    """How the twin's plant talks to the outside at a step: its readings out, the settings to
    apply in, and what it applied out. :class:`RestLink` is the service's REST API (the twin
    is its own gateway); :class:`backend.cli.twin_opcua.OpcUaLink` is an OPC UA server the
    twin hosts, which ``ccmpc gateway`` connects to the service."""

    def publish(self, reading: Reading) -> None:
        """The plant's readings at the step's time (before the service's clock is set)."""

    def settings(self, t_k: datetime, down_until: float | None) -> Decision:
        """What to apply at ``t_k`` (after the service's clock was set to it); while the
        service does not answer, waiting stops at the monotonic time ``down_until``."""

    def applied(self, t_k: datetime, settings: dict[str, float], note: str) -> None:
        """What the plant applied at ``t_k``."""


class RestLink:
    """The twin is its own gateway: observations and applied settings posted through the
    outbox, the settings in force read from ``/operations/current`` (held while valid, else
    the network's safe rule)."""

    def __init__(self, net: Network, service: Service, outbox: Outbox, cfg: TwinConfig) -> None:
        self.net = net
        self.service = service
        self.outbox = outbox
        self.cfg = cfg
        self.names = [t.orifice.name for t in net.controlled]
        self.safe = safe_settings(net)
        self.held: _Held | None = None
        self.query = {"network": net.name}

    def publish(self, reading: Reading) -> None:
        body = _observations(reading, self.cfg.source)
        self.outbox.put(Post("observations", "/observations", self.query, json=body))

    def settings(self, t_k: datetime, down_until: float | None) -> Decision:
        step = _wait_for_step(self.service, t_k, self.cfg.wait_s, down_until)
        decision, self.held = _decide(
            step, self.held, t_k, self.names, self.safe, self.net.safe_rule.title
        )
        return decision

    def applied(self, t_k: datetime, settings: dict[str, float], note: str) -> None:
        body = {"time": iso(t_k), "settings": settings, "note": note}
        self.outbox.put(Post("applied", "/operations/applied", self.query, json=body))


def run_twin(
    plant: Plant,
    service: Service,
    outbox: Outbox,
    cfg: TwinConfig,
    forecast: InflowForecast | None,
    log: Log,
    link: Link | None = None,
) -> TwinStats:
    """Drive ``plant`` with the settings that come through ``link`` (default: the service's
    REST API, :class:`RestLink`) until the event's last control step.

    At each step k (model time t_k): wait for the wall time of t_k (``cfg.speed``); queue,
    every ``cfg.forecast_every`` steps, the forecast issued at t_k; publish the tanks' volumes
    and depths at t_k (as observations, or on the OPC UA server: the service plans once every
    tank reported); send what is queued; set the service's clock to t_k (after the data, so
    the plan for t_k finds it); take the settings for t_k from the link (REST: the step of
    time >= t_k in ``/operations/current``, else the settings held while they are valid, else
    the safe rule; OPC UA: the setpoints the gateway wrote); report what was applied; advance
    SWMM one step.
    """
    net = plant.network
    link = link if link is not None else RestLink(net, service, outbox, cfg)
    stats = TwinStats()
    pace = _Pace(cfg.speed, plant.dt)
    gap, kind = 0, "fresh"
    report_every = max(1, plant.steps // 10)
    while True:
        k = plant.step
        pace.wait(k)
        t_k = plant.now
        # the forecast first: the service plans a step as soon as every tank has reported
        if forecast is not None and k % cfg.forecast_every == 0:
            outbox.put(forecast_post(forecast, k, cfg.rows, t_k, net.name))
        link.publish(plant.observe())
        outbox.flush()
        clock_set, why = service.set_clock(t_k, cfg.clock_speed)
        if not clock_set:
            stats.clock_failures += 1
        decision = link.settings(t_k, pace.next_start(k))
        if decision.kind != kind:
            what = decision.note if decision.kind != "fresh" else "settings from the service again"
            extra = f" (clock: {why})" if not clock_set else ""
            stats.events.append(f"{iso(t_k)}: {what}{extra}")
            log(stats.events[-1])
        kind = decision.kind
        gap = _count(stats, decision, gap, plant.dt)
        link.applied(t_k, plant.apply(decision.settings), decision.note)
        outbox.flush()
        stats.steps += 1
        if stats.steps % report_every == 0:
            log(
                f"{iso(t_k)} step {stats.steps}/{plant.steps}: {stats.fresh_steps} planned, "
                f"{stats.fallback_steps} fallback, {len(outbox.pending)} posts queued"
            )
        if not plant.advance() or (cfg.max_steps is not None and stats.steps >= cfg.max_steps):
            return stats
