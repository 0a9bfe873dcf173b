"""Shared by the test_operations* files: an app with the operations loop on a replay clock,
observations inserted as rows, forecasts uploaded on the network's grid."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient

from backend.app import create_app
from backend.operations.clock import ReplayClock
from backend.operations.loop import OperationsLoop
from backend.services.tokens import create_token
from solver.formats.observations import ObservationRow
from storage.repository.observations import add_observations
from tests.backend.conftest import Api, _tokens, forecast_bytes, make_settings

V1 = "/api/v1"
T0 = datetime(2005, 10, 19, 6, 0, tzinfo=UTC)  # a step boundary (a multiple of 300 s)
DT = 300.0
HORIZON = 6
TANKS = ("T1", "T2", "T3", "T4", "T5", "T6")


class OpsApi(Api):
    """An :class:`Api` with an operate token and the loop at hand."""

    def __init__(self, client: TestClient, write: str, read: str, operate: str) -> None:
        super().__init__(client, write, read)
        self.operate = {"Authorization": f"Bearer {operate}"}

    @property
    def loop(self) -> OperationsLoop:
        loop = self.app.state.operations
        assert isinstance(loop, OperationsLoop)
        return loop

    @property
    def clock(self) -> ReplayClock:
        clock = self.app.state.clock
        assert isinstance(clock, ReplayClock)
        return clock

    def at(self, t: datetime) -> None:
        """Stop the replay clock at ``t`` (a speed so small it does not move in a test)."""
        self.clock.set(t, 1e-9)

    def observe(
        self,
        t: datetime,
        volumes: Mapping[str, float],
        quantity: str = "volume",
        arrived_at: datetime | None = None,
    ) -> None:
        """Store observations as a batch does (a changed value is a revision)."""
        unit = "m3" if quantity == "volume" else "m"
        rows = [
            ObservationRow(t, tank, quantity, float(v), float(v), unit, k + 1)
            for k, (tank, v) in enumerate(volumes.items())
        ]
        with self.app.state.sessions.begin() as s:
            add_observations(s, "astlingen", rows, "test", arrived_at or datetime.now(UTC))

    def forecast(self, ref: datetime, steps: int = 48, level: float = 0.2, seed: int = 0) -> int:
        data = forecast_bytes(steps=steps, level=level, ref=ref, seed=seed)
        r = self.post(f"{V1}/forecasts", files={"file": ("fc.csv", data, "text/csv")})
        assert r.status_code == 201, r.text
        return int(r.json()["id"])

    def current(self) -> dict[str, Any]:
        r = self.get(f"{V1}/operations/current")
        assert r.status_code == 200, r.text
        return dict(r.json())


def fills(fill: float, network: Any) -> dict[str, float]:
    return {t.name: fill * t.max_volume for t in network.tanks}


def step(k: int) -> datetime:
    return T0 + timedelta(seconds=DT * k)


@contextmanager
def ops_app(
    tmp_path: Path,
    targets: list[dict[str, Any]] | None = None,
    database: str | None = None,
    **ops: Any,
) -> Iterator[OpsApi]:
    """The app with ``[operations]`` = the test defaults | ``ops`` and delivery ``targets``
    (on ``database``, a URL, if given; else a SQLite file in ``tmp_path``)."""
    options = {
        "enabled": True,
        "clock": "replay",
        "horizon": HORIZON,
        "grace_s": 30.0,
        "controller": "ccmpc",
    } | ops
    extra = {"database": database} if database is not None else {}
    settings = make_settings(tmp_path, operations=options, targets=targets or [], **extra)
    app = create_app(settings, start_jobs=False)
    with TestClient(app) as client:
        write, read = _tokens(app)
        with app.state.sessions.begin() as s:
            _, operate = create_token(s, "operator-anna", "operate")
        yield OpsApi(client, write, read, operate)
