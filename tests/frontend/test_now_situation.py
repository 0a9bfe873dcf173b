"""The Now page as a situational picture, in Chromium against a real ``ccmpc serve`` with the
operations loop on a replay clock and observations and a forecast posted over HTTP: the
schematic shows every tank with the posted fill, a tank crossing the fill limit changes colour
and raises an alarm on the page, acknowledging (operate token) moves it out of the active list,
the time to overflow equals the API's, and a new step shows without a reload. On astlingen and
on theta (the operations network of a service that serves both)."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import UTC, datetime
from typing import Any

import pytest

from tests.frontend.conftest import Server
from tests.frontend.ops_server import OpsServer, ops_server, step_time

T0 = datetime(2005, 10, 19, 6, 0, tzinfo=UTC)
LOW = 0.5
HIGH = 0.95  # above the fill_high limit (90 %)


def minutes(seconds: float | None) -> str:
    """backend/alarms/rules.py minutes(), as the page shows it ("—": not within the horizon)."""
    if seconds is None:
        return "—"
    if seconds <= 0:
        return "now"
    m = int(round(seconds / 60.0))
    return f"{max(m, 1)} min" if m < 60 else f"{m // 60} h {m % 60:02d} min"


@pytest.fixture(scope="module", params=["astlingen", "theta"])
def ops(request: Any, tmp_path_factory: pytest.TempPathFactory) -> Iterator[OpsServer]:
    root = tmp_path_factory.mktemp(f"now-{request.param}")
    with ops_server(root, request.param) as o:
        o.forecast(step_time(T0, -2), level=0.05 if request.param == "astlingen" else 0.1)
        o.step_at(T0, {t["name"]: LOW for t in o.tanks})
        yield o


@pytest.fixture(scope="module")
def server(ops: OpsServer) -> Server:
    """new_tab's server: the operations one."""
    return ops.srv


def fills_on_page(page: Any) -> dict[str, float]:
    return {
        g.get_attribute("data-tank"): float(g.get_attribute("data-fill"))
        for g in page.locator("#now-schematic g.sch-tank").all()
    }


def test_now_situation(new_tab: Any, ops: OpsServer, tmp_path: Any) -> None:
    names = [t["name"] for t in ops.tanks]
    tab = new_tab(ops.operate_token)
    page = tab.open("#/now?poll=700")
    page.wait_for_selector("#now-schematic g.sch-tank")
    page.wait_for_selector("#now-updated[data-step-id]:not([data-step-id=''])", state="attached")
    # every tank, with the fill of the posted observation
    assert sorted(fills_on_page(page)) == sorted(names)
    assert all(v == pytest.approx(100 * LOW, abs=0.05) for v in fills_on_page(page).values())
    states = {g.get_attribute("data-tank"): g.get_attribute("data-state")
              for g in page.locator("#now-schematic g.sch-tank").all()}
    hot = names[0]
    assert states[hot] == "normal"
    colour_before = page.eval_on_selector(
        f"#now-schematic g[data-tank='{hot}'] .sch-level", "e => getComputedStyle(e).fill")
    assert page.locator("#now-headline [data-kind='ok']").inner_text().startswith(
        "No overflow expected")
    assert page.locator("#chart-now-" + hot + " .main-svg").count() > 0
    first_step = page.get_attribute("#now-updated", "data-step-id")
    renders = int(page.get_attribute("#now-updated", "data-renders") or 0)

    # a new step: the first tank crosses the fill limit; the page follows without a reload
    page.evaluate("() => { window.__noReload = true; }")
    t1 = step_time(T0, 1)
    cur = ops.step_at(t1, {n: (HIGH if n == hot else LOW) for n in names})
    page.wait_for_selector(f"#now-updated[data-step-id='{cur['step_id']}']", state="attached")
    assert page.evaluate("() => window.__noReload") is True
    assert cur["step_id"] != int(first_step or 0)
    assert int(page.get_attribute("#now-updated", "data-renders") or 0) > renders
    page.wait_for_selector(
        f"#now-schematic g[data-tank='{hot}']:not([data-state='normal'])", state="attached")
    assert float(page.get_attribute(f"#now-schematic g[data-tank='{hot}']", "data-fill")) == (
        pytest.approx(100 * HIGH, abs=0.05))
    colour_after = page.eval_on_selector(
        f"#now-schematic g[data-tank='{hot}'] .sch-level", "e => getComputedStyle(e).fill")
    assert colour_after != colour_before
    raised = [a for a in ops.alarms("raised") if a["key"] == f"fill_high:{hot}"]
    assert len(raised) == 1
    item = page.locator(f"#alarms-active li[data-key='fill_high:{hot}']")
    item.wait_for()
    assert f"tank {hot} at 95 %" in item.inner_text()

    # time to overflow: what GET /operations/current gives, for every tank
    ttf = cur["time_to_overflow"]
    assert sorted(ttf) == sorted(names)
    for n in names:
        row = page.locator(f"#now-tanks tr[data-tank='{n}']")
        assert row.locator(".ttf-expected").inner_text() == minutes(ttf[n]["expected"]), n
        assert row.locator(".ttf-upper").inner_text() == minutes(ttf[n]["upper"]), n
    near = [n for n in names if ttf[n]["expected"] is not None or ttf[n]["upper"] is not None]
    head = page.locator("#now-headline").inner_text()
    if near:
        assert "No overflow expected" not in head
        first = min(near, key=lambda n: ttf[n]["expected"] if ttf[n]["expected"] is not None
                    else 1e9 + ttf[n]["upper"])
        if ttf[first]["expected"] is not None:
            assert f"tank {first} at " in head and minutes(ttf[first]["expected"]) in head
    else:
        assert head.startswith("No overflow expected")

    page.set_viewport_size({"width": 1440, "height": 900})
    page.evaluate("() => window.scrollTo(0, 0)")
    page.screenshot(path=str(tmp_path / f"now-{ops.network}-1440x900.png"), full_page=True)
    # acknowledge (operate token): out of the active list, into the acknowledged one
    item.locator("button.ack").click()
    page.locator(f"#alarms-acknowledged li[data-key='fill_high:{hot}']").wait_for()
    assert page.locator(f"#alarms-active li[data-key='fill_high:{hot}']").count() == 0
    [acked] = [a for a in ops.alarms() if a["key"] == f"fill_high:{hot}"]
    assert acked["state"] == "acknowledged" and acked["acknowledged_by"] == "operator-anna"
    page.set_viewport_size({"width": 800, "height": 1100})
    page.wait_for_timeout(300)
    page.evaluate("() => window.scrollTo(0, 0)")
    page.screenshot(path=str(tmp_path / f"now-{ops.network}-800x1100.png"), full_page=True)
    assert page.evaluate("() => document.documentElement.scrollWidth <= window.innerWidth + 1")


def test_read_token_sees_no_acknowledge(new_tab: Any, ops: OpsServer) -> None:
    tab = new_tab("read")
    page = tab.open("#/now?poll=700")
    page.wait_for_selector("#now-schematic g.sch-tank")
    page.locator("#alarms-active").wait_for()
    assert page.locator("#now-alarms button.ack").count() == 0
    settings = ops.current()["settings"]
    assert page.locator("#ops-settings tbody tr").count() == len(settings)
