"""What the alarm tests share: real plans on astlingen, hand-made step facts, a database, a
local webhook receiver and a hand-moved clock."""

from __future__ import annotations

import json
import threading
from collections.abc import Callable, Generator
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from functools import cache
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from backend.operations.facts import StepFacts, TankState
from solver.controllers import make_plan
from solver.forecast import ForecastWindow
from solver.network import Network, load_network
from storage.db import make_engine, session_factory, upgrade
from storage.models import OperationStep

T0 = datetime(2005, 10, 19, 6, 0, tzinfo=UTC)
SECRET = "s3cret-for-tests"
PLAN_DT = 300.0  # astlingen's control step
PLAN_STEPS = 24


@cache
def astlingen() -> Network:
    return load_network("astlingen")


@cache
def _plan(fill: float, inflow: float, horizon: int, gamma: float) -> dict[str, Any]:
    net = astlingen()
    n = len(net.inflows)
    volumes = {t.name: fill * t.max_volume for t in net.tanks}
    window = ForecastWindow(np.full((horizon, n), inflow), np.full((horizon, n), 0.5 * inflow))
    return make_plan(net, volumes, window, horizon=horizon, gamma=gamma).to_dict()


def plan_dict(
    fill: float, inflow: float, *, horizon: int = 12, gamma: float = 0.9, time: datetime = T0
) -> dict[str, Any]:
    """A real CC-MPC plan from every tank at ``fill`` of its volume with a constant inflow
    forecast (m3/s per inflow), and its time, as the loop stores it."""
    return json.loads(json.dumps(_plan(fill, inflow, horizon, gamma))) | {"time": time.isoformat()}


def step_at(k: int) -> datetime:
    """Control step ``k`` (5 min each)."""
    return T0 + timedelta(seconds=k * PLAN_DT)


def reach_plan(
    time: datetime, tank: str, *, expected: int | None, upper: int | None
) -> dict[str, Any]:
    """A plan (as the loop stores it) in which ``tank``'s expected volume and its
    gamma-quantile reach the top at these plan steps (None: not within the horizon)."""
    top = astlingen().tank(tank).max_volume

    def path(k: int | None) -> list[float]:
        return [top if k is not None and i >= k else 0.5 * top for i in range(PLAN_STEPS + 1)]

    return {
        "time": time.isoformat(),
        "dt": PLAN_DT,
        "gamma": 0.9,
        "max_volume": {tank: top},
        "volumes": {tank: path(expected)},
        "volume_upper": {tank: path(upper)},
        "overflow": {},
    }


def cso_plan(time: datetime, tank: str, volume: float, onset: datetime) -> dict[str, Any]:
    """A plan that spills ``volume`` m3 at ``tank`` in one interval starting at ``onset``."""
    k = int(round((onset - time).total_seconds() / PLAN_DT))
    rates = [volume / PLAN_DT if i == k else 0.0 for i in range(PLAN_STEPS)]
    return {
        "time": time.isoformat(),
        "dt": PLAN_DT,
        "gamma": 0.9,
        "max_volume": {},
        "volumes": {},
        "volume_upper": {},
        "overflow": {tank: rates},
    }


def facts(
    plan: dict[str, Any] | None,
    *,
    fill: float = 0.3,
    time: datetime = T0,
    step_id: int = 1,
    source: str = "plan",
    forecast_id: int | None = 1,
    forecast_age_s: float | None = 300.0,
    obs_age_s: float | None = 60.0,
    states: dict[str, TankState] | None = None,
    fallback_reason: str | None = None,
) -> StepFacts:
    """One control step's facts: every tank observed ``obs_age_s`` ago at ``fill``, unless
    ``states`` says otherwise for some."""
    net = astlingen()
    state = {
        t.name: TankState(
            volume=fill * t.max_volume,
            source="observed",
            time=time - timedelta(seconds=obs_age_s) if obs_age_s is not None else None,
            age_s=obs_age_s,
        )
        for t in net.tanks
    } | (states or {})
    settings = {t.orifice.name: 0.5 for t in net.controlled}
    return StepFacts(
        network=net,
        step_id=step_id,
        time=time,
        source=source,
        settings=settings,
        valid_until=time + timedelta(seconds=2 * net.dt),
        plan=plan,
        state=state,
        forecast_id=forecast_id,
        forecast_age_s=forecast_age_s,
        fallback_reason=fallback_reason,
    )


def database(tmp_path: Path) -> sessionmaker[Session]:
    engine = make_engine(f"sqlite:///{tmp_path / 'alarms.db'}")
    upgrade(engine)
    return session_factory(engine)


def add_step(session: Session, time: datetime, network: str = "astlingen") -> int:
    """The operation_steps row of ``time`` (alarms name their step), made if new."""
    found = session.scalar(
        select(OperationStep.id).where(OperationStep.network == network, OperationStep.time == time)
    )
    if found is not None:
        return int(found)
    row = OperationStep(
        network=network,
        time=time,
        valid_until=time + timedelta(minutes=10),
        source="plan",
        settings={},
    )
    session.add(row)
    session.flush()
    return row.id


class Clock:
    """A clock moved by hand."""

    def __init__(self, t: datetime) -> None:
        self.t = t

    def __call__(self) -> datetime:
        return self.t

    def advance(self, seconds: float) -> None:
        self.t += timedelta(seconds=seconds)


@dataclass
class Received:
    headers: dict[str, str]
    body: bytes

    @property
    def json(self) -> Any:
        return json.loads(self.body)


@dataclass
class Receiver:
    """A local HTTP server that records every POST; ``fail`` answers: the first that many
    requests get 500 (``fail=-1``: all)."""

    url: str
    got: list[Received] = field(default_factory=list)
    fail: int = 0
    delay_s: float = 0.0
    lock: threading.Lock = field(default_factory=threading.Lock)
    calls: int = 0

    @property
    def ok(self) -> list[Received]:
        """The requests answered 2xx."""
        return [r for r in self.got if r.headers.get("x-test-answer") == "204"]


def _handler(rec: Receiver) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        def do_POST(self) -> None:  # noqa: N802 (http.server's name)
            body = self.rfile.read(int(self.headers.get("Content-Length", 0)))
            import time

            if rec.delay_s:
                time.sleep(rec.delay_s)
            with rec.lock:
                rec.calls += 1
                failing = rec.fail < 0 or rec.calls <= rec.fail
                code = 500 if failing else 204
                headers = {k.lower(): v for k, v in self.headers.items()}
                headers["x-test-answer"] = str(code)
                rec.got.append(Received(headers, body))
            self.send_response(code)
            self.send_header("Content-Length", "0")
            self.end_headers()

        def log_message(self, format: str, *args: Any) -> None:
            pass

    return Handler


def receiver(fail: int = 0, delay_s: float = 0.0) -> Generator[Receiver, None, None]:
    """A running receiver (a generator for a fixture)."""
    rec = Receiver(url="", fail=fail, delay_s=delay_s)
    server = ThreadingHTTPServer(("127.0.0.1", 0), _handler(rec))
    rec.url = f"http://127.0.0.1:{server.server_address[1]}/hook"
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield rec
    finally:
        server.shutdown()
        server.server_close()
        thread.join(5)


def webhook(name: str, url: str, **kw: Any) -> dict[str, Any]:
    return {"kind": "webhook", "name": name, "url": url, "secret": SECRET, **kw}


Now = Callable[[], datetime]
