"""What the Now page derives for a tank (frontend/js/now/model.js), run in the browser on the
served module: the trend of a tank whose shown volume is an estimate newer than its last
readings, and the flow through an outlet an override holds."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from tests.frontend.conftest import Server, dashboard_server

NETWORK = {
    "name": "two",
    "tanks": [
        {"name": "P2", "max_volume": 1000.0, "area": 100.0, "orifice": "O2", "controlled": True},
    ],
}
NOW = "2026-01-01T01:00:00Z"


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    with dashboard_server(tmp_path_factory.mktemp("now-model"), "model") as (srv, _):
        yield srv


def rows(page: Any, **given: Any) -> list[dict[str, Any]]:
    """model.tankRows over NETWORK with ``given`` (current, plan, latest, series)."""
    args = {"network": NETWORK, "current": {}, "plan": None, "alarms": [], "latest": []}
    args.update(given)
    return page.evaluate(
        """async (args) => {
            const m = await import('/static/js/now/model.js');
            const { parseTime } = await import('/static/js/format.js');
            const series = args.series
              ? { P2: args.series.map(([t, v]) => [parseTime(t), v]) } : { P2: [] };
            return m.tankRows({ ...args, series });
        }""",
        args,
    )


def test_the_trend_of_an_estimate_is_not_taken_from_older_readings(new_tab: Any) -> None:
    """P2's readings rose 30 minutes ago; since then the step estimates it falling (318, 286,
    262 m3): the trend is the plan's fall, never the old readings' rise."""
    page = new_tab().open("#/forecasts")
    old = [["2026-01-01T00:25:00Z", 100.0], ["2026-01-01T00:30:00Z", 150.0]]
    latest = [{"sensor": "P2", "quantity": "volume", "value": 150.0, "time": old[-1][0]}]
    current = {"state": {"P2": {"volume": 262.0, "source": "estimated", "time": NOW}}}
    plan = {"volumes": {"P2": [262.0, 240.0]}, "dt": 300.0}
    [row] = rows(page, current=current, plan=plan, latest=latest, series=old)
    assert row["source"] == "estimated" and row["volume"] == 262.0
    assert row["trend"]["from"] == "planned"
    assert row["trend"]["rate"] == pytest.approx((240.0 - 262.0) * 3600 / 300.0)
    # with the newest reading the volume shown, the readings give the trend
    fresh = [*old, [NOW, 270.0]]
    latest = [{"sensor": "P2", "quantity": "volume", "value": 270.0, "time": NOW}]
    current = {"state": {"P2": {"volume": 270.0, "source": "observed", "time": NOW}}}
    [row] = rows(page, current=current, plan=plan, latest=latest, series=fresh)
    assert row["source"] == "observed" and row["trend"]["from"] == "observed"
    assert row["trend"]["rate"] == pytest.approx((270.0 - 150.0) * 3600 / (30 * 60))


def test_an_overridden_outlet_shows_no_planned_flow(new_tab: Any) -> None:
    """The plan sends 0.030 m3/s through O2; an override holds O2 closed: 0 is shown, and an
    override at 50 % shows no flow (the plan's is for another opening)."""
    page = new_tab().open("#/forecasts")
    plan = {"planned_flow": {"O2": 0.03}, "volumes": {"P2": [500.0, 500.0]}, "dt": 300.0}
    [planned] = rows(page, current={"settings": {"O2": 0.4}}, plan=plan)
    assert planned["flow"] == pytest.approx(0.03)
    closed = {
        "settings": {"O2": 0.0},
        "overrides": [{"outlet": "O2", "setting": 0.0, "active": True}],
    }
    [row] = rows(page, current=closed, plan=plan)
    assert row["flow"] == 0
    half = {
        "settings": {"O2": 0.5},
        "overrides": [{"outlet": "O2", "setting": 0.5, "active": True}],
    }
    [row] = rows(page, current=half, plan=plan)
    assert row["flow"] is None
    ended = {
        "settings": {"O2": 0.4},
        "overrides": [{"outlet": "O2", "setting": 0.0, "active": False}],
    }
    [row] = rows(page, current=ended, plan=plan)
    assert row["flow"] == pytest.approx(0.03)
