"""A real ``ccmpc serve`` with the operations loop on a replay clock (for the Now page's
browser tests and bench/now_render.py): tokens of every scope, the clock set with
PUT /clock, forecasts and observations posted over HTTP as a SCADA gateway would."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np

from solver.formats import inflow_csv
from tests.frontend.conftest import Server, dashboard_server

V1 = "/api/v1"


@dataclass
class OpsServer:
    """A :class:`Server` with an operate and an observe token and the network it operates."""

    srv: Server
    operate_token: str
    observe_token: str
    network: str
    description: dict[str, Any]

    @property
    def tanks(self) -> list[dict[str, Any]]:
        return list(self.description["tanks"])

    def put_clock(self, t: datetime) -> None:
        r = self.srv.client.put(
            f"{V1}/clock", headers=self.srv.headers(), json={"time": t.isoformat(), "speed": 1e-9}
        )
        assert r.status_code == 200, r.text

    def forecast(self, ref: datetime, level: float, steps: int = 48, seed: int = 0) -> int:
        names = list(self.description["inflows"])
        rng = np.random.default_rng(seed)
        mean = level * rng.uniform(0.8, 1.2, (steps, len(names)))
        data = inflow_csv(ref, 300.0, names, mean, 0.2 * mean)
        r = self.srv.post(
            f"{V1}/forecasts",
            params={"network": self.network},
            files={"file": ("ops-forecast.csv", data, "text/csv")},
        )
        assert r.status_code in (200, 201), r.text
        return int(r.json()["id"])

    def observe(self, t: datetime, fills: dict[str, float]) -> None:
        """Post each tank's volume at ``t`` (fill fractions) with the observe token."""
        rows = [
            {
                "time": t.isoformat(),
                "sensor": tank["name"],
                "quantity": "volume",
                "value": fills[tank["name"]] * tank["max_volume"],
                "unit": "m3",
            }
            for tank in self.tanks
            if tank["name"] in fills
        ]
        r = self.srv.client.post(
            f"{V1}/observations",
            params={"network": self.network},
            headers=self.srv.headers(self.observe_token),
            json={"source": "scada-test", "observations": rows},
        )
        assert r.status_code == 200, r.text

    def current(self) -> dict[str, Any]:
        r = self.srv.get(f"{V1}/operations/current", params={"network": self.network})
        assert r.status_code == 200, r.text
        return dict(r.json())

    def wait_step(self, t: datetime, timeout: float = 60.0) -> dict[str, Any]:
        """The current step once the loop has planned the step at ``t``."""
        deadline = time.monotonic() + timeout
        cur: dict[str, Any] = {}
        while time.monotonic() < deadline:
            cur = self.current()
            if cur["time"] is not None and datetime.fromisoformat(cur["time"]) >= t:
                return cur
            time.sleep(0.2)
        raise AssertionError(f"no step at {t}: {cur}\n{self.srv.log_tail()}")

    def step_at(self, t: datetime, fills: dict[str, float]) -> dict[str, Any]:
        self.observe(t, fills)
        self.put_clock(t)
        return self.wait_step(t)

    def alarms(self, state: str | None = None) -> list[dict[str, Any]]:
        params: dict[str, Any] = {"network": self.network, "limit": 200}
        if state:
            params["state"] = state
        r = self.srv.get(f"{V1}/alarms", params=params)
        assert r.status_code == 200, r.text
        return list(r.json()["items"])


def config_toml(
    network: str,
    horizon: int = 12,
    fill_pct: float | None = None,
    gateways: list[str] | None = None,
) -> str:
    """``fill_pct``: the ``[alarms] fill_pct`` (None: the default, 90); ``gateways``: the
    ``[alarms] gateways`` watched (None: none)."""
    lines = [] if fill_pct is None else [f"fill_pct = {fill_pct}"]
    if gateways is not None:
        lines.append(f"gateways = {gateways!r}".replace("'", '"'))
    alarms = "" if not lines else "\n[alarms]\n" + "\n".join(lines) + "\n"
    return (
        'networks = ["astlingen", "theta"]\n\n[operations]\nenabled = true\n'
        f'network = "{network}"\nclock = "replay"\nhorizon = {horizon}\ngrace_s = 30\n'
        'controller = "ccmpc"\ntick_s = 0.1\n' + alarms
    )


@contextmanager
def ops_server(
    root: Path, network: str, fill_pct: float | None = None, gateways: list[str] | None = None
) -> Iterator[OpsServer]:
    cfg = root / "ccmpc.toml"
    cfg.write_text(config_toml(network, fill_pct=fill_pct, gateways=gateways))
    extra = ("--workers", "0", "--config", str(cfg))
    tokens = {"operate": "operator-anna", "observe": "scada-gateway"}
    with dashboard_server(root, "now", extra, tokens) as (srv, more):
        desc = srv.get(f"{V1}/networks/{network}").json()
        yield OpsServer(srv, more["operate"], more["observe"], network, desc)


def step_time(t0: datetime, k: int) -> datetime:
    return t0 + timedelta(seconds=300 * k)
