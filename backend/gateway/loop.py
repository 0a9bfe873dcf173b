"""The gateway's loop: levels from the plant into the disk queue and on to the service, and
every control step the settings in force onto the actuators, with what they really did back.

At each control step ``t_k`` (multiples of the step since the UNIX epoch, as the service's
loop counts them; on the wall clock, or with ``[control] clock = "service"`` on the service's,
:class:`backend.gateway.clock.ServiceClock`, for a replay or the digital twin) :meth:`Gateway.step`:

1. reads every level and queues it (beside the data changes queued as they came);
2. sends what is queued, oldest first;
3. asks for the settings in force, waiting up to ``settings_wait_s`` for the service's step of
   ``t_k``; decides (:func:`backend.gateway.rules.decide`): the service's settings while valid,
   else the settings held until their ``valid_until``, else the network's safe rule (logged
   loudly, and said in the applied record);
4. writes each outlet's setpoint, waits up to ``feedback_wait_s`` for the feedback to come
   within the tolerance, and queues the applied record: what the actuators report, with every
   failed write, every difference beyond the tolerance and every missing feedback in its
   ``problems`` (and its note);
5. sends what is queued and prints one health line.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import signal
import sys
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from typing import Any

from backend.gateway.clock import ServiceClock, boundary, wall_clock
from backend.gateway.config import GatewayConfig
from backend.gateway.plant import Plant
from backend.gateway.queue import DiskQueue, Reading
from backend.gateway.rules import (
    FRESH,
    LOCAL_FALLBACK,
    Decision,
    Held,
    decide,
    iso,
    parse_time,
    safe_rule_from,
)
from backend.gateway.service import Answer, ServiceClient

Log = Callable[[str], None]
Clock = Callable[[], datetime]
FEEDBACK_POLL_S = 0.1
#: the state file's keys
SAFE_KEY, HELD_KEY, NETWORK_KEY = "safe_rule", "held", "network"


def stderr_log(message: str) -> None:
    print(f"gateway: {message}", file=sys.stderr, flush=True)


@dataclass
class StepReport:
    """What one control step did (the health line)."""

    time: datetime
    levels_sent: int = 0
    written: int = 0
    kind: str = ""
    step: str = ""
    failed: list[str] = field(default_factory=list)  # outlets whose write failed
    off: dict[str, float] = field(default_factory=dict)  # outlet -> feedback - setpoint
    queued_readings: int = 0
    queued_applied: int = 0
    applied: dict[str, Any] = field(default_factory=dict)

    def line(self) -> str:
        problems = ""
        if self.failed:
            problems += f"; write failed: {', '.join(self.failed)}"
        if self.off:
            problems += "; off setpoint: " + ", ".join(f"{k} {v:+.3f}" for k, v in self.off.items())
        return (
            f"{iso(self.time)} levels sent {self.levels_sent}, settings written {self.written} "
            f"({self.kind}: {self.step}), queue {self.queued_readings} readings "
            f"{self.queued_applied} applied{problems}"
        )


class Gateway:
    def __init__(
        self,
        cfg: GatewayConfig,
        plant: Plant,
        service: ServiceClient,
        queue: DiskQueue,
        *,
        now: Clock = wall_clock,
        log: Log = stderr_log,
        health: Log | None = None,
        tick: Callable[[], Awaitable[bool]] | None = None,
    ) -> None:
        self.cfg = cfg
        self.plant = plant
        self.service = service
        self.queue = queue
        self.now = now
        self.log = log
        self.health = health or (lambda line: print(line, flush=True))
        # a clock to read before looking at ``now`` (the service's); whether its time is known
        self.tick = tick
        self.outlets = list(cfg.outlets)
        self.held = Held.of_json(queue.get(HELD_KEY))
        self.safe = self._initial_safe()
        self.dt: float | None = cfg.control.step_s
        self.described = False
        self.down: dict[str, datetime] = {}  # request -> since when it fails
        self.kind = ""
        self.sent = 0  # readings delivered since the last step's line
        self.dropped: list[str] = []  # readings or records the service refused for good
        self._last_flush = 0.0

    # --- the safe rule ---------------------------------------------------------------------

    def _initial_safe(self) -> dict[str, float]:
        """The cached rule of the service, else each outlet's ``safe`` from the file, else
        fully open (the service's own rule for an outlet without a base case)."""
        cached = self.queue.get(SAFE_KEY) or {}
        out = {}
        for name, o in self.cfg.outlets.items():
            if name in cached:
                out[name] = float(cached[name])
            elif o.safe is not None:
                out[name] = o.safe
            else:
                out[name] = 1.0
        return out

    def learn_safe(self, network: dict[str, Any] | None, current: dict[str, Any] | None) -> None:
        found = {k: v for k, v in safe_rule_from(network, current).items() if k in self.safe}
        if found and any(self.safe.get(k) != v for k, v in found.items()):
            self.safe.update(found)
            cached = dict(self.queue.get(SAFE_KEY) or {}) | found
            self.queue.set(SAFE_KEY, cached)
            self.log(
                "the safe rule from the service: "
                + ", ".join(f"{k} {v:g}" for k, v in sorted(self.safe.items()))
            )

    # --- start -----------------------------------------------------------------------------

    async def start(self) -> None:
        """Connect to the plant (or go on without it: it is tried again at each step), then
        learn the network from the service (or from the state file)."""
        try:
            await self.plant.start(self.on_level)
        except Exception as exc:
            self.log(f"the plant cannot be reached: {exc}; trying again at each step")
        await self.describe()

    async def describe(self) -> bool:
        """The network's step, names and safe rule from the service (cached in the state
        file); True once known. Names the gateway maps that the network lacks are an error."""
        if self.described:
            return True
        me = await self.service.whoami()
        if me.ok and isinstance(me.body, dict) and me.body.get("scope") != "operate":
            raise GatewayError(
                f"service.operate_token_env: the token's scope is {me.body.get('scope')!r}; the "
                "gateway takes an operate token (and an observe token), never a write token"
            )
        if me.refused:
            raise GatewayError(f"service.operate_token_env: the service refused it: {me.detail}")
        obs = await self.service.whoami(observe=True)  # an observe token may not read: 403
        if obs.ok and isinstance(obs.body, dict):
            raise GatewayError(
                f"service.observe_token_env: the token's scope is {obs.body.get('scope')!r}; the "
                "gateway posts the levels with an observe token, never a write token"
            )
        if obs.status == 401:
            raise GatewayError(f"service.observe_token_env: the service refused it: {obs.detail}")
        answer = await self.service.describe()
        if answer.ok and isinstance(answer.body, dict):
            self.queue.set(NETWORK_KEY, answer.body)
            body = answer.body
        elif answer.refused:
            raise GatewayError(f"GET /networks/{self.cfg.network}: {answer.detail}")
        else:
            body = self.queue.get(NETWORK_KEY)
            if body is None:
                if self.dt is None:
                    self.log(f"the service cannot be reached ({answer.detail}); waiting for it")
                return self.dt is not None
        self._check_names(body)
        if self.dt is None:
            self.dt = float(body["dt"])
        self.learn_safe(body, None)
        self.described = True
        return True

    def _check_names(self, body: dict[str, Any]) -> None:
        tanks = {t["name"] for t in body.get("tanks", [])}
        controlled = {o["name"] for o in body.get("outlets", []) if o.get("controlled")}
        known = ", ".join(sorted(controlled))
        problems = [f"tanks.{t}: the network has no such tank" for t in self.cfg.tanks]
        problems = [p for t, p in zip(self.cfg.tanks, problems, strict=True) if t not in tanks]
        problems += [
            f"outlets.{o}: the network has no such controlled outlet ({known})"
            for o in self.cfg.outlets
            if o not in controlled
        ]
        problems += self._unit_problems(body)
        if problems:
            raise GatewayError(f"network {self.cfg.network!r}: " + "; ".join(problems))
        missing = sorted(controlled - set(self.cfg.outlets))
        if missing:
            self.log(f"outlets not mapped, not driven by this gateway: {', '.join(missing)}")

    def _unit_problems(self, body: dict[str, Any]) -> list[str]:
        """The tanks whose unit the service does not accept (its ``observation_units``, matched
        case-insensitively as the service matches them; none: a service that does not say)."""
        accepted = body.get("observation_units")
        if not isinstance(accepted, dict):
            return []
        out = []
        for name, m in self.cfg.tanks.items():
            units = [str(u) for u in accepted.get(m.quantity, [])]
            if m.unit.strip().casefold() not in {u.casefold() for u in units}:
                out.append(
                    f"tanks.{name}.unit: {m.unit!r} is not a unit of {m.quantity} the service "
                    f"accepts ({', '.join(units)})"
                )
        return out

    # --- levels in -------------------------------------------------------------------------

    def _reading(self, tank: str, raw: float, stamp: datetime | None) -> Reading | None:
        m = self.cfg.tanks[tank]
        value = m.value(raw)
        if not math.isfinite(value):
            self.log(f"the level of {tank} is not finite ({raw!r}); not sent")
            return None
        t = stamp if self.cfg.timestamps == "source" and stamp is not None else self.now()
        return Reading(iso(t), tank, m.quantity, max(0.0, value), m.unit)

    def on_level(self, tank: str, raw: float, stamp: datetime | None) -> None:
        """A data change from the plant: on the disk at once."""
        reading = self._reading(tank, raw, stamp)
        if reading is not None:
            self.queue.put_readings([reading])

    async def sample(self) -> int:
        """Every level read now and queued; how many."""
        try:
            levels = await self.plant.read_levels()
        except Exception as exc:
            self.log(f"cannot read the levels: {exc}")
            return 0
        readings = [r for k, (v, s) in levels.items() if (r := self._reading(k, v, s))]
        self.queue.put_readings(readings)
        return len(readings)

    async def flush(self) -> bool:
        """Send the queue, oldest first: True when what was queued when it began is sent,
        False when the service is away (the rest stays on the disk). Readings that come in
        meanwhile wait for the next flush."""
        self._last_flush = time.monotonic()
        delivered = False
        upto = self.queue.last_reading_id()
        while batch := self.queue.head_readings(self.cfg.control.max_batch, upto):
            answer = await self.service.post_observations(self.cfg.source, _rows(batch))
            if answer.ok:
                self.queue.drop_readings([i for i, _ in batch])
                self.sent += len(batch)
                delivered = True
                continue
            if not await self._refused(answer, batch):
                return False
        while (head := self.queue.head_applied()) is not None:
            ident, body = head
            answer = await self.service.post_applied(body)
            if answer.status == 422 and "problems" in body and "problems" in answer.detail:
                # a service older than the structured problems: they are in the note too
                answer = await self.service.post_applied(
                    {k: v for k, v in body.items() if k != "problems"}
                )
            if answer.ok or answer.status == 422:
                if not answer.ok:
                    self._drop(f"applied record of {body.get('time')}: {answer.detail}")
                self.queue.drop_applied(ident)
                delivered = True
                continue
            self._away("applied", answer)
            return False
        if delivered:
            self._back("observations")
            self._back("applied")
        return True

    async def _refused(self, answer: Answer, batch: list[tuple[int, Reading]]) -> bool:
        """A batch not delivered: True when it was dealt with (go on), False to wait."""
        if answer.status == 422:
            # a bad reading refuses the whole batch: each key alone, the refused ones dropped
            keys: dict[tuple[str, str, str], list[tuple[int, Reading]]] = {}
            for ident, reading in batch:
                keys.setdefault((reading.sensor, reading.quantity, reading.time), []).append(
                    (ident, reading)
                )
            for same in keys.values():
                reading = same[-1][1]  # the last value read wins, as in a batch
                one = await self.service.post_observations(self.cfg.source, [reading.row()])
                if one.ok or one.status == 422:
                    if not one.ok:
                        self._drop(
                            f"{reading.sensor} {reading.value:g} {reading.unit} at "
                            f"{reading.time}: {one.detail}"
                        )
                    else:
                        self.sent += len(same)
                    self.queue.drop_readings([i for i, _ in same])
                    continue
                self._away("observations", one)
                return False
            return True
        self._away("observations", answer)  # away, or the token refused: keep it all, say so
        return False

    def _drop(self, what: str) -> None:
        self.dropped.append(what)
        self.log(f"the service refused {what}; dropped")

    def _away(self, what: str, answer: Answer) -> None:
        if what not in self.down:
            self.down[what] = self.now()
            r, a = self.queue.sizes()
            self.log(
                f"{what}: the service cannot be reached or refused the gateway "
                f"({answer.detail}); queued on disk: {r} readings, {a} applied records"
            )

    def _back(self, what: str) -> None:
        since = self.down.pop(what, None)
        if since is not None:
            self.log(f"{what}: the service answers again (not since {iso(since)})")

    # --- settings out ----------------------------------------------------------------------

    async def _settings(self, t_k: datetime) -> dict[str, Any] | None:
        """The service's settings in force, waiting for the step of ``t_k`` up to the
        configured time; the last answer; None when it did not answer."""
        end = time.monotonic() + self.cfg.service.settings_wait_s
        last: dict[str, Any] | None = None
        while True:
            answer = await self.service.current()
            if answer.ok and isinstance(answer.body, dict):
                self._back("settings")
                last = answer.body
                self.learn_safe(None, last)
                t = parse_time(last.get("time"))
                if t is not None and t >= t_k:
                    return last
            elif not answer.ok:
                self._away("settings", answer)
                return last
            if time.monotonic() >= end:
                return last
            await asyncio.sleep(0.1)

    async def drive(self, decision: Decision, t_k: datetime, report: StepReport) -> dict[str, Any]:
        """Write the decision's setpoints, read the feedback, build the applied record: the
        settings the actuators report, and ``problems``: every failed write, every feedback
        further than its tolerance from the setpoint and every feedback missing (said in the
        note as well)."""
        written: dict[str, float] = {}
        problems: list[dict[str, Any]] = []
        for outlet in self.outlets:
            if outlet not in decision.settings:
                continue
            setting = decision.settings[outlet]
            why = await self.plant.write(outlet, self.cfg.outlets[outlet].plant_value(setting))
            if why is None:
                written[outlet] = setting
            else:
                report.failed.append(outlet)
                problems.append(_problem(outlet, "write_failed", setting, detail=why))
        report.written = len(written)
        feedback = await self._feedback(
            written, [o for o in self.outlets if o in decision.settings]
        )
        applied: dict[str, float] = {}
        for outlet in self.outlets:
            if outlet not in decision.settings:
                continue
            target = decision.settings[outlet]
            fb = feedback.get(outlet)
            if fb is None:
                if outlet in written:
                    applied[outlet] = target
                    if self.cfg.outlets[outlet].feedback is not None:
                        problems.append(_problem(outlet, "no_feedback", target))
                continue
            applied[outlet] = min(1.0, max(0.0, fb))
            diff = fb - target
            tol = self.cfg.tolerance(outlet)
            if abs(diff) > tol + 1e-9:
                report.off[outlet] = diff
                failed = next((p for p in problems if p["outlet"] == outlet), None)
                if failed is not None:  # one problem per outlet: the write, where it stands
                    failed |= {"feedback": fb, "tolerance": tol}
                else:
                    problems.append(_problem(outlet, "feedback_off", target, fb, tol))
        note = f"gateway {self.cfg.source}: {decision.note}"
        if problems:
            note += "; " + "; ".join(_said(p) for p in problems)
        body: dict[str, Any] = {"time": iso(t_k), "settings": applied, "note": note[:2000]}
        if problems:
            body["problems"] = problems
        return body

    async def _feedback(self, written: dict[str, float], outlets: list[str]) -> dict[str, float]:
        """Each outlet's feedback as a setting, once every written one is within its tolerance
        or ``feedback_wait_s`` passed (the last values read)."""
        with_fb = [o for o in written if self.cfg.outlets[o].feedback is not None]
        end = time.monotonic() + self.cfg.control.feedback_wait_s
        out: dict[str, float] = {}
        for outlet in outlets:  # those not written too: what they report is what they do
            if outlet not in written and self.cfg.outlets[outlet].feedback is not None:
                raw = await self.plant.read_feedback(outlet)
                if raw is not None and math.isfinite(raw):
                    out[outlet] = self.cfg.outlets[outlet].setting_of(raw)
        while True:
            for outlet in with_fb:
                raw = await self.plant.read_feedback(outlet)
                if raw is not None and math.isfinite(raw):
                    out[outlet] = self.cfg.outlets[outlet].setting_of(raw)
            if (
                all(
                    o in out and abs(out[o] - written[o]) <= self.cfg.tolerance(o) + 1e-9
                    for o in with_fb
                )
                or time.monotonic() >= end
            ):
                return out
            await asyncio.sleep(FEEDBACK_POLL_S)

    # --- one step --------------------------------------------------------------------------

    async def step(self) -> StepReport:
        """One control step at the clock's step boundary (see the module's docstring)."""
        if not self.described:
            await self.describe()
        now = self.now()
        t_k = boundary(now, self.dt or 300.0)
        report = StepReport(time=t_k)
        self.sent = 0
        await self.sample()
        await self.flush()
        current = await self._settings(t_k)
        decision, held = decide(
            current, self.held, self.now(), self.safe, self.outlets, self.down.get("settings")
        )
        if held != self.held and held is not None:
            self.held = held
            self.queue.set(HELD_KEY, held.to_json())
        if decision.kind != self.kind:
            if decision.kind == LOCAL_FALLBACK:
                self.log(
                    "!!! SAFE RULE: "
                    + decision.note
                    + " -> writing "
                    + ", ".join(f"{k} {v:g}" for k, v in decision.settings.items())
                )
            elif decision.kind == FRESH and self.kind:
                self.log("settings from the service again")
            elif self.kind or decision.kind != FRESH:
                self.log(decision.note)
        elif decision.kind == LOCAL_FALLBACK:
            self.log(f"!!! SAFE RULE still in force ({decision.note})")
        self.kind = decision.kind
        report.kind, report.step = decision.kind, decision.note.split(": ")[0]
        body = await self.drive(decision, t_k, report)
        report.applied = body
        if body["settings"] or body.get("problems"):
            self.queue.put_applied(body)
        if not body["settings"]:  # only the problems go to the service
            self.log(f"!!! nothing applied can be confirmed at {iso(t_k)}: {body['note']}")
        await self.flush()
        report.levels_sent = self.sent
        report.queued_readings, report.queued_applied = self.queue.sizes()
        self.health(report.line())
        return report

    async def run(self, steps: int | None = None) -> None:
        """Steps at each boundary of the clock (after a first one at once), sending the queue
        every ``batch_s`` in between; ``steps``: stop after that many. A step that ended
        past the next boundary is followed at once by the step of the boundary it is in (none
        is made twice in a row, none made for a boundary long past). On the service's clock
        (``tick``) the first step waits until the service tells its time, and the clock is
        read every ``clock_poll_s``."""
        await self.start()
        done = 0
        last: datetime | None = None  # the time of the last step made
        while True:
            if not self.described:
                await self.describe()
            known = await self.tick() if self.tick is not None else True
            dt = self.dt or self.cfg.control.batch_s
            due = last is None or boundary(self.now(), dt) != last
            if self.dt is not None and known and due:
                last = (await self.step()).time
                done += 1
                if steps is not None and done >= steps:
                    return
                continue
            if self.tick is not None:
                pause = self.cfg.control.clock_poll_s
            else:
                ahead = boundary(self.now(), dt) + timedelta(seconds=dt)
                pause = max(0.0, (ahead - self.now()).total_seconds())
            await asyncio.sleep(min(pause, self.cfg.control.batch_s))
            if time.monotonic() - self._last_flush >= self.cfg.control.batch_s:
                await self.flush()


def _problem(
    outlet: str,
    kind: str,
    setpoint: float,
    feedback: float | None = None,
    tolerance: float | None = None,
    detail: str = "",
) -> dict[str, Any]:
    """One entry of an applied record's ``problems`` (the service's ActuatorProblem)."""
    out: dict[str, Any] = {"outlet": outlet, "kind": kind, "setpoint": setpoint}
    if feedback is not None:
        out["feedback"] = feedback
    if tolerance is not None:
        out["tolerance"] = tolerance
    if detail:
        out["detail"] = detail[:500]
    return out


def _said(p: dict[str, Any]) -> str:
    """A problem in the note's words."""
    outlet, setpoint = p["outlet"], p["setpoint"]
    if p["kind"] == "write_failed":
        at = f", feedback {p['feedback']:.4g}" if "feedback" in p else ""
        return f"{outlet}: writing {setpoint:.4g} failed ({p.get('detail', '')}){at}"
    if p["kind"] == "no_feedback":
        return f"{outlet}: no feedback"
    diff = p["feedback"] - setpoint
    return (
        f"{outlet}: feedback {p['feedback']:.4g} for setpoint {setpoint:.4g} (difference "
        f"{diff:+.4g}, tolerance {p['tolerance']:g})"
    )


def _rows(batch: list[tuple[int, Reading]]) -> list[dict[str, Any]]:
    """The batch's rows, one per (sensor, quantity, time): the last value read wins (the
    service refuses a batch that gives one key two values)."""
    rows = {(r.sensor, r.quantity, r.time): r.row() for _, r in batch}
    return list(rows.values())


class GatewayError(Exception):
    """The gateway cannot go on (the message says why)."""


def make_plant(cfg: GatewayConfig, log: Log) -> Plant:
    if cfg.opcua is not None:
        from backend.gateway.opcua import OpcUaPlant

        return OpcUaPlant(cfg, log)
    from backend.gateway.mqtt import MqttPlant

    return MqttPlant(cfg, log)


async def run_gateway(cfg: GatewayConfig, steps: int | None = None) -> None:
    """``ccmpc gateway``: the loop on the wall clock until ``steps`` steps (None: forever) or
    SIGTERM / SIGINT (what was read is on the disk already; the connections are closed)."""
    queue = DiskQueue(cfg.state)
    plant = make_plant(cfg, stderr_log)
    service = ServiceClient(cfg.service, cfg.network)
    r, a = queue.sizes()
    stderr_log(
        f"{cfg.network} at {cfg.service.url} over {cfg.protocol}; state {cfg.state} "
        f"({r} readings, {a} applied records queued)"
    )
    task = asyncio.current_task()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        with contextlib.suppress(NotImplementedError, RuntimeError):  # not the main thread
            loop.add_signal_handler(sig, task.cancel if task is not None else (lambda: None))
    clock = ServiceClock(service) if cfg.control.clock == "service" else None
    try:
        if clock is None:
            gateway = Gateway(cfg, plant, service, queue)
        else:
            gateway = Gateway(cfg, plant, service, queue, now=clock, tick=clock.refresh)
        await gateway.run(steps)
    except asyncio.CancelledError:
        stderr_log("stopped")
    finally:
        await plant.close()
        await service.close()
        queue.close()
