"""Time to overflow in ``GET /operations/current``: the alarm rule's definition
(backend.operations.overflow), so what the page shows equals what the alarm says."""

from __future__ import annotations

from datetime import timedelta
from pathlib import Path

import pytest

from backend.operations.overflow import reach, time_to_overflow
from tests.backend.ops_helpers import T0, V1, fills, ops_app, step


def test_reach_and_time_to_overflow() -> None:
    assert reach([1.0, None, 99.995, 100.0], 100.0) == 2
    assert reach([1.0, float("nan"), 50.0], 100.0) is None
    plan = {
        "dt": 300.0,
        "max_volume": {"T1": 100.0, "T2": 10.0},
        "volumes": {"T1": [90.0, 95.0, 100.0], "T2": [1.0, 2.0, 3.0]},
        "volume_upper": {"T1": [95.0, 100.0, 100.0], "T2": [1.0, 2.0, 10.0]},
    }
    got = time_to_overflow(plan, step(1), step(0))
    assert got == {
        "T1": {"expected": 900.0, "upper": 600.0},
        "T2": {"expected": None, "upper": 900.0},
    }


def test_current_gives_the_alarms_time_to_overflow(tmp_path: Path) -> None:
    with ops_app(tmp_path, horizon=12) as ops:
        network = ops.app.state.networks.get("astlingen")
        ops.forecast(T0 - timedelta(seconds=600), level=2.0)
        ops.observe(step(0), fills(0.97, network))
        ops.at(step(0))
        facts = ops.loop.tick()
        assert facts is not None and facts.source == "plan"
        cur = ops.current()
        ttf = cur["time_to_overflow"]
        assert set(ttf) == {t.name for t in network.tanks}
        alarms = ops.get(f"{V1}/alarms", params={"rule": "time_to_overflow"}).json()["items"]
        assert alarms, "a tank at 97 % with a big inflow is expected to overflow soon"
        for a in alarms:
            tank = a["detail"]["tank"]
            assert ttf[tank]["expected"] == pytest.approx(a["detail"]["expected_s"])
            assert ttf[tank]["upper"] == pytest.approx(a["detail"]["upper_s"])


def test_current_gives_the_fill_limit(tmp_path: Path) -> None:
    """The Now page's "high" limit is the service's ``[alarms] fill_pct``, not a constant."""
    from fastapi.testclient import TestClient

    from backend.app import create_app
    from tests.backend.conftest import Api, _tokens, make_settings

    for fill_pct in (90.0, 75.0):
        settings = make_settings(tmp_path / f"f{fill_pct:g}", alarms={"fill_pct": fill_pct})
        app = create_app(settings, start_jobs=False)
        with TestClient(app) as client:
            api = Api(client, *_tokens(app))
            r = api.get(f"{V1}/operations/current")
            assert r.status_code == 200, r.text
            assert r.json()["fill_limit_pct"] == fill_pct
