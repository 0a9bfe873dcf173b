"""The fixes from the dashboard walk, each in a real browser against a real
``ccmpc serve``: mixed runs on Compare, empty CSO charts, empty progress bars and names as
uploaded, the KPIs' scope and the day numbering on Run detail, named labels, read tokens without
write forms, the 800 px tablet layout, Plotly loaded only where charts are drawn, a missing run's
page and a first visit to an empty database without a failing request."""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from typing import Any

import pytest

from solver.evaluation import controller_label
from tests.frontend.conftest import (
    CHROMIUM_ARGS,
    Server,
    Tab,
    dashboard_server,
    forecast_csv,
)
from tests.frontend.test_dashboard import wait_drawn

V1 = "/api/v1"
PLOTLY = "/static/vendor/plotly.min.js"


def _label(run: dict[str, Any]) -> str:
    return f"#{run['id']} {controller_label(run['controller'])}"


@pytest.fixture(scope="module")
def other_event_run(server: Server, two_runs: list[dict[str, Any]]) -> dict[str, Any]:
    """A finished static run of another rain event than the baseline runs' oct2005."""
    events = server.get(f"{V1}/events").json()
    other = min((e for e in events if e["name"] != "oct2005"), key=lambda e: e["duration_s"])
    r = server.post(f"{V1}/runs", json={"event": other["name"], "controller": "static"})
    assert r.status_code == 202, r.text
    server.wait(r.json()["id"], timeout=300)
    return server.get(f"{V1}/runs/{r.json()['id']}").json()


# --- Compare ---------------------------------------------------------------------------------


@pytest.mark.slow
def test_compare_warns_on_mixed_events_and_prints_no_percents(
    new_tab: Any, two_runs: list[dict[str, Any]], other_event_run: dict[str, Any]
) -> None:
    ref, other = two_runs[0], other_event_run
    assert ref["event"] != other["event"]
    tab: Tab = new_tab(token="read")
    page = tab.open(f"#/compare?runs={ref['id']},{other['id']}")
    warning = page.locator("#compare-mixed[data-kind='mixed']")
    warning.wait_for()
    text = warning.inner_text()
    assert "different rain events" in text and ref["event"] in text and other["event"] in text
    assert "no percent changes" in text
    for row in ("R. %", "C. %", "Tot. %"):
        cells = page.locator(f"table.table-cso tr[data-row='{row}'] td").all_inner_texts()
        assert cells == ["", ""], (row, cells)
    assert page.locator("table.table-wwtp tr[data-row='Imp. %'] td").all_inner_texts() == ["", ""]
    # the volumes themselves are still shown
    total = page.locator("table.table-cso tr[data-row='Total'] td").all_inner_texts()
    assert all(re.fullmatch(r"[\d,]+", c) for c in total), total
    tab.shot("compare-mixed")

    # one event on one network: no warning, the percents are printed
    page = tab.open(f"#/compare?runs={two_runs[0]['id']},{two_runs[1]['id']}")
    page.wait_for_selector("table.table-cso")
    assert page.locator("#compare-mixed").count() == 0
    cells = page.locator("table.table-cso tr[data-row='Tot. %'] td").all_inner_texts()
    assert cells[0] == "" and re.fullmatch(r"-?[\d,]+\.\d{4}", cells[1]), cells


# --- empty charts ----------------------------------------------------------------------------


def _y_ticks(page: Any, div: str) -> list[str]:
    return page.locator(f"#{div} .yaxislayer-above .ytick text").all_text_contents()


# (Now draws no expected-CSO chart any more: its zero-CSO plan is said in words, see
# tests/frontend/test_now_situation.py::test_headline_is_never_green_at_the_fill_limit.)


@pytest.mark.slow
def test_a_window_without_cso_says_so(
    new_tab: Any, server: Server, two_runs: list[dict[str, Any]]
) -> None:
    run = two_runs[0]
    detail = server.get(f"{V1}/runs/{run['id']}").json()
    cso = next(f for f in detail["traces"] if f["family"] == "cso")
    names = ",".join(cso["names"])
    whole = server.get(f"{V1}/runs/{run['id']}/traces", params={"names": names}).json()
    # the first hour of the run: dry at the start of the event, as the API's traces show
    first = server.get(
        f"{V1}/runs/{run['id']}/traces", params={"names": names, "start": 0, "end": 3600}
    ).json()
    assert all(v == 0 for s in first["series"].values() for v in s["values"]), "not dry"
    assert any(v > 0 for s in whole["series"].values() for v in s["values"]), "no CSO at all"
    tab: Tab = new_tab(token="read")
    page = tab.open(f"#/runs/{run['id']}?start=0&end=3600")
    page.wait_for_selector("#chart-cso[data-window='0,3600']")
    assert page.locator("#no-cso-window").inner_text().strip() == (
        "No CSO at any structure in this window."
    )
    assert int(page.locator("#chart-cso").get_attribute("data-empty-panels")) == 2
    notes = page.locator("#chart-cso .annotation-text").all_text_contents()
    assert "no tank overflow in this window" in notes, notes
    assert "no pipe CSO structure in this window" in notes, notes
    for tick in ("0", "1"):
        assert tick in _y_ticks(page, "chart-cso")
    # the whole run has CSO: no such note
    page.click("#window-whole")
    page.wait_for_selector("#chart-cso[data-window]:not([data-window='0,3600'])")
    assert page.locator("#no-cso-window").count() == 0
    assert page.locator("#chart-cso").get_attribute("data-empty-panels") == "0"


# --- progress bars and names -----------------------------------------------------------------


@pytest.mark.slow
def test_queued_and_zero_percent_bars_look_empty(new_tab: Any) -> None:
    tab: Tab = new_tab(token="read")
    page = tab.open("#/runs")
    page.wait_for_selector("#runs-list table, #runs-list .empty")
    widths = page.evaluate(
        """async () => {
            const { progressBar } = await import('/static/js/ui.js');
            const out = {};
            const jobs = {
              queued: { id: 1, status: 'queued', progress: 37 },
              zero: { id: 2, status: 'running', progress: 0 },
              half: { id: 3, status: 'running', progress: 50 },
              done: { id: 4, status: 'done', progress: 80 },
            };
            for (const [k, job] of Object.entries(jobs)) {
              const node = progressBar(job);
              node.id = `probe-${k}`;
              document.getElementById('main').prepend(node);
              const track = node.querySelector('.progress-track').getBoundingClientRect();
              const fill = node.querySelector('.progress-fill').getBoundingClientRect();
              out[k] = [fill.width, track.width, node.querySelector('progress').value];
            }
            return out;
        }"""
    )
    for key in ("queued", "zero"):
        fill, track, value = widths[key]
        assert fill == 0 and track > 100 and value == 0, (key, widths[key])
    fill, track, value = widths["half"]
    assert abs(fill - (track - 2) / 2) <= 2 and value == 50, widths["half"]
    fill, track, value = widths["done"]
    assert abs(fill - (track - 2)) <= 1 and value == 100, widths["done"]
    assert page.locator("#probe-queued").get_attribute("data-empty") == "true"
    assert page.locator("#probe-queued .progress-text").inner_text() == "queued"


@pytest.mark.slow
def test_a_typed_upload_name_is_shown_as_typed(new_tab: Any, server: Server) -> None:
    tab: Tab = new_tab()
    page = tab.open("#/forecasts")
    page.wait_for_selector("#upload-form")
    name = "Storm (v2) #3 · Küste & Nord"
    page.set_input_files(
        "#upload-file",
        files=[{"name": "s.csv", "mimeType": "text/csv", "buffer": forecast_csv(seed=41)}],
    )
    page.fill("#upload-name", name)
    page.click("#upload-submit")
    ok = page.locator("#upload-result .alert-ok")
    ok.wait_for()
    fid = int(ok.get_attribute("data-forecast"))
    assert server.get(f"{V1}/forecasts/{fid}").json()["name"] == name
    assert f"“{name}”" in ok.inner_text()
    row = page.locator(f"#forecast-table tr[data-id='{fid}'] td").nth(1)
    row.wait_for()
    assert row.inner_text() == name


# --- Run detail ------------------------------------------------------------------------------


@pytest.mark.slow
def test_run_detail_says_the_kpis_are_the_whole_runs_and_numbers_days_from_one(
    new_tab: Any, two_runs: list[dict[str, Any]]
) -> None:
    run = two_runs[0]
    tab: Tab = new_tab(token="read")
    page = tab.open(f"#/runs/{run['id']}")
    scope = page.locator("#kpi-scope")
    scope.wait_for()
    assert scope.get_attribute("data-scope") == "run"
    assert "for the whole run" in scope.inner_text()
    assert page.locator("section h2", has_text="KPIs of the whole run").count() == 1
    # the chips count days from 1, as the docs and the paper do; the form says its 0 is the start
    chips = page.locator(".chips .chip")
    assert chips.first.inner_text() == "day 1 · 19 Oct"  # (its day, by a lazily made format)
    assert chips.nth(1).inner_text().startswith("day 2 · ")
    note = page.locator("#window-days-note").inner_text()
    assert "days after the start (0 = 2005-10-19 00:00 UTC; day 1 of the run is 0 to 1)" in note
    chips.nth(1).click()  # day 2 = 1 to 2 days after the start
    page.wait_for_selector("#chart-volumes[data-window='86400,172800']")
    assert page.locator("#window-from").input_value() == "1.00"
    assert scope.get_attribute("data-scope") == "run-not-window"
    text = scope.inner_text()
    assert "not only the window" in text and "2005-10-20 00:00 UTC → 2005-10-21 00:00 UTC" in text


@pytest.mark.slow
def test_missing_run_has_a_page_with_a_way_back(new_tab: Any) -> None:
    tab: Tab = new_tab(token="read")
    page = tab.open("#/runs/987654")
    box = page.locator("#missing-run")
    box.wait_for()
    assert "Run #987654 not found" in box.inner_text()
    page.click("#back-to-runs")
    page.wait_for_selector("#runs-list table, #runs-list .empty")
    assert page.url.endswith("#/runs")


# --- labels ----------------------------------------------------------------------------------


@pytest.mark.slow
def test_labels_are_the_same_everywhere(
    new_tab: Any, server: Server, two_runs: list[dict[str, Any]]
) -> None:
    ccmpc, mpc = two_runs
    tab: Tab = new_tab(token="read")
    page = tab.open("#/runs")
    row = page.locator(f"#runs-table tr[data-id='{mpc['id']}']")
    row.wait_for()
    assert f"#{mpc['id']} MPC" in row.inner_text()
    crow = page.locator(f"#runs-table tr[data-id='{ccmpc['id']}']").inner_text()
    p = ccmpc["params"]
    assert f"γ = {p['gamma']}" in crow and f"p = {round(p['bound'] * 100)} %" in crow, crow
    page = tab.open(f"#/runs/{mpc['id']}")
    page.wait_for_selector(".page-head h1")
    assert page.locator(".page-head h1").inner_text() == f"Run #{mpc['id']} · #{mpc['id']} MPC"
    page = tab.open(f"#/compare?runs={ccmpc['id']},{mpc['id']}")
    page.wait_for_selector("table.table-cso")
    heads = page.locator("table.table-cso thead th").all_inner_texts()
    assert heads[1].startswith(_label(ccmpc)) and heads[2] == _label(mpc), heads
    assert _label(ccmpc) == f"#{ccmpc['id']} CC-MPC"
    legend = page.locator("#compare-legend").inner_text()
    assert "γ = " in legend and "p = " in legend and " %" in legend
    ids = f"{ccmpc['id']},{mpc['id']}"
    csv = server.get(f"{V1}/compare", params={"runs": ids, "format": "csv"})
    assert csv.text.splitlines()[0] == f"table,row,{_label(ccmpc)},{_label(mpc)}"


# --- scopes ----------------------------------------------------------------------------------


@pytest.mark.slow
def test_a_read_token_sees_no_write_forms(new_tab: Any, server: Server) -> None:
    me = server.get(f"{V1}/auth/me").json()
    assert me["scope"] == "read"
    tab: Tab = new_tab(token="read")
    page = tab.open("#/runs")
    page.wait_for_selector("#read-only-note")
    assert page.locator("#launch-form").count() == 0
    assert "write scope" in page.locator("#read-only-note").inner_text()
    page.wait_for_selector("#runs-list table, #runs-list .empty")
    page = tab.open("#/forecasts")
    page.wait_for_selector("#read-only-note")
    assert page.locator("#upload-form").count() == 0
    page.wait_for_selector("#forecast-list table, #forecast-list .empty")
    # a write token sees both forms
    tab = new_tab(token="write")
    page = tab.open("#/runs")
    page.wait_for_selector("#launch-form")
    assert page.locator("#read-only-note").count() == 0
    page = tab.open("#/forecasts")
    page.wait_for_selector("#upload-form")


# --- the tablet layout -----------------------------------------------------------------------


def _page_scroll(page: Any) -> tuple[int, int]:
    return page.evaluate(
        "[document.documentElement.scrollWidth, document.documentElement.clientWidth]"
    )


@pytest.mark.slow
def test_tablet_layout_at_800px(
    new_tab: Any, server: Server, two_runs: list[dict[str, Any]]
) -> None:
    server.upload(forecast_csv(seed=42), name="tablet.csv")
    tab: Tab = new_tab(token="write")
    tab.page.set_viewport_size({"width": 800, "height": 1100})
    run_id = two_runs[0]["id"]
    routes = {
        "#/runs": "#runs-table",
        "#/forecasts": "#forecast-table",
        f"#/compare?runs={run_id},{two_runs[1]['id']}": "table.table-cso",
        f"#/runs/{run_id}": "#kpi-cso",
    }
    for route, ready in routes.items():
        page = tab.open(route)
        page.wait_for_selector(ready)
        page.wait_for_timeout(300)
        scroll, width = _page_scroll(page)
        assert scroll <= width <= 800, (route, scroll, width)
        # every table fits its card or scrolls inside it
        outside = page.evaluate(
            """() => [...document.querySelectorAll('main table')].filter((t) => {
                const card = t.closest('.card');
                const r = t.getBoundingClientRect();
                const c = card.getBoundingClientRect();
                const scrolls = ['auto', 'scroll'].includes(getComputedStyle(card).overflowX)
                  || t.closest('.scroll, .report-tables, .snippet-wrap');
                return r.width > c.width + 1 && !scrolls;
            }).map((t) => t.id || t.className)"""
        )
        assert outside == [], (route, outside)
        tab.shot("tablet-" + re.sub(r"\W+", "-", route).strip("-"))
    runs_card = (
        tab.open("#/runs")
        .locator("#runs-table")
        .evaluate("t => { const c = t.closest('.card'); return [c.scrollWidth, c.clientWidth]; }")
    )
    assert runs_card[0] >= runs_card[1]
    # charts stack in one column, each panel the plot's full width, the axes labelled
    page = tab.open(f"#/runs/{run_id}")
    for div in ("chart-volumes", "chart-outflows", "chart-cso", "chart-inflows"):
        wait_drawn(page, div)
        assert page.locator(f"#{div}").get_attribute("data-columns") == "1", div
        domains = page.evaluate(
            f"Object.entries(document.getElementById('{div}').layout)"
            ".filter(([k]) => /^xaxis\\d*$/.test(k)).map(([, a]) => a.domain.join(','))"
        )
        assert set(domains) == {"0,1"}, (div, domains)
        width = page.evaluate(f"document.getElementById('{div}')._fullLayout.xaxis._length")
        assert width >= 500, (div, width)
        ticks = page.locator(f"#{div} .xaxislayer-above text").all_text_contents()
        assert len([t for t in ticks if t]) >= 3, (div, ticks)  # the bottom panel's dates
    scroll, width = _page_scroll(page)
    assert scroll <= width, (scroll, width)
    tab.shot("tablet-run-detail")


# --- Plotly only where charts are drawn ------------------------------------------------------


@pytest.mark.slow
def test_plotly_is_loaded_only_by_pages_with_charts(
    new_tab: Any, server: Server, two_runs: list[dict[str, Any]]
) -> None:
    server.upload(forecast_csv(seed=43), name="lazy.csv")
    tab: Tab = new_tab(token="read")
    page = tab.page
    asked: list[str] = []
    page.on("request", lambda r: asked.append(r.url) if PLOTLY in r.url else None)
    held: list[Any] = []
    page.route(f"**{PLOTLY}", lambda route: held.append(route))
    tab.open("#/runs")
    page.wait_for_selector("#runs-table")
    page.wait_for_timeout(500)
    assert asked == [] and page.evaluate("typeof window.Plotly") == "undefined"
    assert page.locator("script[src*='plotly']").count() == 0
    # Forecasts: the list is there while Plotly is still on its way
    page.click("nav a[data-page='forecasts']")
    page.wait_for_selector("#forecast-table")
    page.wait_for_selector("#chart-forecast", state="attached")
    assert len(asked) == 1 and page.evaluate("typeof window.Plotly") == "undefined"
    assert page.locator("#chart-forecast").get_attribute("data-drawn") is None
    assert len(held) == 1
    held[0].continue_()
    wait_drawn(page, "chart-forecast")
    # a chart page after that: the one copy is used again, not loaded a second time
    page.click("nav a[data-page='runs']")
    page.wait_for_selector("#runs-table")
    page.goto(f"{server.base}/#/runs/{two_runs[0]['id']}")  # a hash change: the same document
    wait_drawn(page, "chart-volumes")
    assert page.locator("script[src*='plotly']").count() == 1
    assert len(asked) == 1


# --- a first visit to an empty database ------------------------------------------------------


@pytest.fixture(scope="module")
def empty_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    with dashboard_server(tmp_path_factory.mktemp("empty-server"), "empty") as (srv, _):
        yield srv


@pytest.mark.slow
def test_first_visit_to_an_empty_database_makes_no_failing_request(
    browser: Any, empty_server: Server
) -> None:
    assert CHROMIUM_ARGS  # the browser fixture drives Debian's Chromium with these
    srv = empty_server
    assert srv.get(f"{V1}/plans").json()["total"] == 0
    ctx = browser.new_context(viewport={"width": 1400, "height": 900})
    try:
        ctx.add_init_script(f"sessionStorage.setItem('ccmpc.token', {srv.write_token!r});")
        page = ctx.new_page()
        failed: list[str] = []
        page.on(
            "response", lambda r: failed.append(f"{r.status} {r.url}") if r.status >= 400 else None
        )
        errors: list[str] = []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda exc: errors.append(str(exc)))
        # requests in flight: the Now page keeps its event stream open, so the document never
        # reaches Playwright's "network idle"; every other request must end
        pending: set[Any] = set()
        page.on("request", pending.add)
        page.on("requestfinished", pending.discard)
        page.on("requestfailed", pending.discard)

        def stream(r: Any) -> bool:
            return "/operations/events" in r.url

        def settled() -> None:  # 500 ms with nothing in flight but the stream
            quiet, deadline = 0.0, time.monotonic() + 30
            while quiet < 0.5:
                busy = [r.url for r in pending if not stream(r)]
                assert time.monotonic() < deadline, f"requests that never ended: {busy}"
                quiet = 0.0 if busy else quiet + 0.05
                page.wait_for_timeout(50)

        for route in ("#/now", "#/forecasts", "#/runs", "#/compare"):
            page.goto(f"{srv.base}/{route}")
            page.wait_for_selector("main h1")
            if route == "#/now":
                page.wait_for_selector("#now-updated[data-renders][data-stream]", state="attached")
            settled()
            # the stream is open on the Now page only: leaving it closes it
            assert any(stream(r) for r in pending) == (route == "#/now"), route
        assert failed == [] and errors == [], (failed, errors)
        # /plans/latest answers 200 with null: asked, never a 404
        log = srv.log.read_text(errors="replace").splitlines()
        asked = [line for line in log if "/plans/latest" in line]
        assert asked and not [line for line in asked if " 404" in line], asked
    finally:
        ctx.close()
