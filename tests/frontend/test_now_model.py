"""What the Now page derives for a tank (frontend/js/now/model.js), run in the browser on the
served module: the trend of a tank whose shown volume is an estimate newer than its last
readings, and the flow through an outlet an override holds; and the numbers of its light SVG
timelines (frontend/js/now/svgplot.js: scales, ticks, paths with gaps, a point alone, none)."""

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


def plot(page: Any, body: str) -> Any:
    """``body`` (of an async function with ``p``, the served now/svgplot.js) run in the page."""
    return page.evaluate(
        f"async () => {{ const p = await import('/static/js/now/svgplot.js'); {body} }}"
    )


def test_the_timelines_scales_ticks_and_paths(new_tab: Any) -> None:
    """The light SVG timeline's numbers (frontend/js/now/svgplot.js): a linear scale and its
    inverse, nice value ticks and their labels, UTC time ticks, and the paths of a line and a
    band with a gap at every missing value, a point alone, and nothing for an empty series."""
    page = new_tab().open("#/forecasts")
    out = plot(
        page,
        """
        const sx = p.linear([0, 10], [50, 150]);
        const sy = p.linear([0, 100], [200, 0]);
        const flat = p.linear([5, 5], [0, 100]);
        return {
          sx: [sx(0), sx(5), sx(10), sx.invert(125)], sy: [sy(0), sy(25)], flat: flat(5),
          ticks: p.niceTicks(0, 1080, 4), small: p.niceTicks(0, 0.54, 4),
          one: p.niceTicks(3, 3), none: p.niceTicks(NaN, 1),
          labels: [p.tickLabel(1000, 200), p.tickLabel(0.25, 0.05), p.tickLabel(20000, 5000, 75000),
                   p.tickLabel(2500, 500, 12000), p.tickLabel(0, 5000, 75000)],
          hours: p.timeTicks(Date.UTC(2005, 9, 19, 5, 28), Date.UTC(2005, 9, 19, 7, 0), 6),
          clock: p.clock(Date.UTC(2005, 9, 19, 5, 30)), day: p.day(Date.UTC(2005, 9, 19, 5, 30)),
          line: p.linePath([0, 1, 2, 3, 4, 5], [0, 10, null, 30, NaN, 50], sx, sy),
          single: p.linePath([5], [50], sx, sy),
          empty: p.linePath([], [], sx, sy), allNull: p.linePath([1, 2], [null, undefined], sx, sy),
          band: p.bandPath([0, 1, 2, 3], [0, 0, null, 10], [10, 20, 30, 20], sx, sy),
          noBand: p.bandPath([], [], [], sx, sy),
          extent: p.extent([3, null, -1], [NaN, 7]), noExtent: p.extent([], [null]),
          near: [p.nearest([0, 10, 20], 14), p.nearest([0, 10, 20], 16), p.nearest([], 3)],
        };
        """,
    )
    assert out["sx"] == [50, 100, 150, 7.5]
    assert out["sy"] == [200, 150] and out["flat"] == 50
    assert out["ticks"] == {"step": 200, "ticks": [0, 200, 400, 600, 800, 1000]}
    assert out["small"]["ticks"] == pytest.approx([0, 0.1, 0.2, 0.3, 0.4, 0.5])
    assert out["one"] == {"step": 0, "ticks": [3]} and out["none"] == {"step": 0, "ticks": []}
    assert out["labels"] == ["1,000", "0.25", "20k", "2.5k", "0"]
    hour = 3600 * 1000
    assert out["hours"]["step"] == hour / 2  # 92 min in at most 6 ticks: every 30 min
    assert [t % (hour / 2) for t in out["hours"]["ticks"]] == [0, 0, 0, 0]
    assert out["clock"] == "05:30" and out["day"] == "2005-10-19"
    # broken at the null and at the NaN; 30 stands alone (a dot), 50 too
    assert out["line"] == "M50,200L60,180M80,140h0M100,100h0"
    assert out["single"] == "M100,100h0"
    assert out["empty"] == "" and out["allNull"] == ""
    # the band: one polygon over 0..1 (the top forward, the bottom back), 3 alone
    assert out["band"] == "M50,180L60,160L60,200L50,200ZM80,160L80,180Z"
    assert out["noBand"] == ""
    assert out["extent"] == [-1, 7] and out["noExtent"] is None
    assert out["near"] == [1, 2, -1]
