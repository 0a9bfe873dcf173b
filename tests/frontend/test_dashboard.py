"""The dashboard in a real browser against a real ``ccmpc serve``: the token dialog and 401/403,
forecast upload with its validation errors, a run's live progress, a run's traces in a window,
the paper's tables against the API's KPIs, and a plan on the Now page. A screenshot of every page
is saved under the test's tmp_path.

The first tests check the static routes through the ASGI app (no browser, no server process).
"""

from __future__ import annotations

import base64
import hashlib
import json
import re
import time
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.config import Settings
from solver.evaluation import controller_label
from tests.frontend.conftest import Server, Tab, forecast_csv

V1 = "/api/v1"
CSO_ROWS = ["T1", "T2", "T3", "T4", "T5", "T6", "P7", "P8", "P9", "P10", "River", "Creek", "Total"]
PCT_ROWS = ["R. %", "C. %", "Tot. %"]


def volume_text(v: float) -> str:
    return f"{round(v):,}"


def pct_text(v: float) -> str:
    """format.js num(v, 4): en-US separators, no "-0.0000" for a change that rounds to zero."""
    return f"{round(v, 4) + 0.0:,.4f}"


def cell_number(text: str) -> float:
    return float(text.replace(",", ""))


def traces_in(page: Any, div_id: str) -> int:
    return page.locator(f"#{div_id} .scatterlayer .trace").count()


def y_titles(page: Any, div_id: str) -> list[str]:
    """The y-axis titles of every panel (g-ytitle, g-y2title, ...; SVG text has no innerText)."""
    found = page.locator(f"#{div_id} [class^='g-y'][class$='title']").all_text_contents()
    assert found, f"no y-axis titles in #{div_id}"
    return found


def x_titles(page: Any, div_id: str) -> list[str]:
    return page.locator(f"#{div_id} [class^='g-x'][class$='title']").all_text_contents()


def wait_drawn(page: Any, div_id: str) -> None:
    page.wait_for_selector(f"#{div_id}[data-drawn='true'] .trace", state="attached")


# --- the static routes (no browser) ---------------------------------------------------------------


@pytest.fixture
def client(tmp_path: Path) -> Any:
    app = create_app(Settings(database=tmp_path / "x.db", workdir=tmp_path / "w"), start_jobs=False)
    with TestClient(app) as c:
        yield c


def test_index_has_security_and_cache_headers(client: TestClient) -> None:
    r = client.get("/")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    csp = r.headers["content-security-policy"]
    assert "default-src 'self'" in csp and "frame-ancestors 'none'" in csp
    assert "unsafe-inline" not in csp and "unsafe-eval" not in csp and "http" not in csp
    assert r.headers["x-content-type-options"] == "nosniff"
    assert r.headers["x-frame-options"] == "DENY"
    assert r.headers["referrer-policy"] == "no-referrer"
    assert r.headers["cache-control"] == "no-cache" and r.headers["etag"]
    assert "<!-- plotly-style-guards -->" not in r.text  # replaced by the guard elements
    # every module is preloaded at once (not one level of imports after another), and each
    # preload names a module the server serves
    preloads = re.findall(r'<link rel="modulepreload" href="([^"]+)">', r.text)
    assert "<!-- module-preloads -->" not in r.text
    plain = {p.split("?v=")[0] for p in preloads}
    assert {"/static/js/app.js", "/static/js/pages/now.js", "/static/js/now/timeline.js"} <= plain
    # each by its versioned URL (its bytes' hash), cached for a year; the import map sends the
    # modules' plain imports there, and the CSP allows that one inline script by its hash
    mapped = re.search(r'<script type="importmap">(.*?)</script>', r.text, re.S)
    assert mapped is not None and r.text.count("<script") == 2  # the map and app.js
    imports = json.loads(mapped.group(1))["imports"]
    assert sorted(imports.values()) == sorted(preloads) and set(imports) == plain
    digest = base64.b64encode(hashlib.sha256(mapped.group(1).encode()).digest()).decode()
    assert f"script-src 'self' 'sha256-{digest}';" in csp
    for url in preloads:
        got = client.get(url)
        assert got.status_code == 200 and "immutable" in got.headers["cache-control"], url
        body = client.get(url.split("?v=")[0])
        assert body.content == got.content and body.headers["cache-control"] == "no-cache"
        assert url.endswith("?v=" + hashlib.sha256(got.content).hexdigest()[:16]), url
    entry = re.search(r'<script type="module" src="([^"]+)">', r.text)
    assert entry is not None and entry.group(1) == imports["/static/js/app.js"]
    css = re.search(r'<link rel="stylesheet" href="(/static/css/app.css[^"]*)">', r.text)
    assert css is not None and "immutable" in client.get(css.group(1)).headers["cache-control"]
    # an old version's URL (a page loaded before an upgrade) is revalidated, never kept a year
    stale = client.get("/static/js/app.js?v=0000000000000000")
    assert stale.status_code == 200 and stale.headers["cache-control"] == "no-cache"
    again = client.get("/", headers={"If-None-Match": r.headers["etag"]})
    assert again.status_code == 304 and again.content == b""
    assert client.head("/").status_code == 200
    # no external origin anywhere in the page
    assert not re.search(r"(src|href)=\"(https?:)?//", r.text)


def test_static_files_plotly_and_schema(client: TestClient) -> None:
    js = client.get("/static/js/app.js")
    assert js.status_code == 200 and js.headers["content-type"].startswith("text/javascript")
    assert js.headers["cache-control"] == "no-cache"
    css = client.get("/static/css/app.css")
    assert css.headers["content-type"].startswith("text/css")
    plotly = client.get("/static/vendor/plotly.min.js", headers={"Accept-Encoding": "gzip"})
    assert plotly.status_code == 200 and plotly.headers["content-encoding"] == "gzip"
    assert "max-age" in plotly.headers["cache-control"] and b"window.Plotly" in plotly.content
    base_css = client.get("/static/vendor/plotly.css")
    assert ".js-plotly-plot .plotly" in base_css.text and ".modebar" in base_css.text
    for bad in (
        "/static/js/../../backend/main.py",
        "/static/js/%2e%2e/%2e%2e/backend/main.py",
        "/static/__init__.py",
        "/static/js/.hidden.js",
        "/static/README.md",
        "/static/js/nope.js",
    ):
        assert client.get(bad).status_code == 404, bad
    paths = client.get("/openapi.json").json()["paths"]
    assert all(p.startswith(V1) for p in paths), [p for p in paths if not p.startswith(V1)]


# --- in the browser -------------------------------------------------------------------------------


@pytest.mark.slow
def test_token_dialog_401_and_403(new_tab: Any, server: Server) -> None:
    tab: Tab = new_tab(token=None)
    page = tab.open("#/runs")
    # without a session or a token: the sign-in form, which offers a token for machines
    page.locator("#login-dialog").wait_for(state="visible")
    assert "Sign in to continue" in page.locator("#login-reason").inner_text()
    page.click("#login-token")
    dialog = page.locator("#token-dialog")
    dialog.wait_for(state="visible")
    assert "Sign in to continue" in page.locator("#token-reason").inner_text()
    page.fill("#token-input", "not-a-token")
    page.click("#token-ok")
    page.locator("#token-reason", has_text="refused").wait_for()  # the CSP forbids eval
    assert dialog.is_visible()
    tab.shot("token-dialog")
    page.fill("#token-input", server.read_token)
    page.click("#token-ok")
    page.wait_for_selector("#read-only-note")  # a read token: no launch form (GET /auth/me)
    assert not dialog.is_visible()
    stored = page.evaluate("sessionStorage.getItem('ccmpc.token')")
    assert stored == server.read_token
    page.reload()  # kept for the session: no second question
    page.wait_for_selector("#read-only-note")
    assert not dialog.is_visible() and page.locator("#launch-form").count() == 0
    # a write with a read token (the API, as a script would): 403 naming the scopes, nothing queued
    runs_before = server.get(f"{V1}/runs").json()["total"]
    status, text = page.evaluate(
        "async (t) => { const r = await fetch('/api/v1/runs', {method: 'POST', headers: "
        "{Authorization: `Bearer ${t}`, 'Content-Type': 'application/json'}, body: '{}'}); "
        "return [r.status, await r.text()]; }",
        server.read_token,
    )
    assert status == 403 and "read" in text and "write" in text, (status, text)
    tab.shot("runs-read-only")
    assert server.get(f"{V1}/runs").json()["total"] == runs_before
    # the note's button takes a write token, and the form appears
    page.click("#read-only-note button")
    page.fill("#token-input", server.write_token)
    page.click("#token-ok")
    page.wait_for_selector("#launch-form")


@pytest.mark.slow
def test_forecast_upload_errors_list_and_plot(new_tab: Any, server: Server) -> None:
    tab: Tab = new_tab()
    page = tab.open("#/forecasts")
    page.wait_for_selector("#upload-form")
    before = server.get(f"{V1}/forecasts").json()["total"]

    # a bad file: an unparseable number in line 6 (the header is line 1), column w2_mean
    lines = forecast_csv(seed=1).decode().splitlines()
    header = lines[0].split(",")
    col = header.index("w2_mean")
    cells = lines[5].split(",")
    cells[col] = "abc"
    lines[5] = ",".join(cells)
    bad = ("\n".join(lines) + "\n").encode()
    page.set_input_files(
        "#upload-file", files=[{"name": "bad.csv", "mimeType": "text/csv", "buffer": bad}]
    )
    page.click("#upload-submit")
    problem = page.locator("#upload-problems li.problem").first
    problem.wait_for()
    assert problem.get_attribute("data-row") == "6"
    assert problem.get_attribute("data-column") == "w2_mean"
    assert "row 6 · column w2_mean" in problem.locator(".where").inner_text()
    assert "abc" in problem.locator(".msg").inner_text()
    assert problem.locator(".snippet .mark").all_inner_texts() == ["w2_mean", "abc"]
    # next to the form: the same card, beside it
    assert page.locator(".upload-layout > #upload-form + #upload-problems").count() == 1
    assert server.get(f"{V1}/forecasts").json()["total"] == before  # nothing stored
    tab.shot("forecasts-error")

    # pasted text with an unknown inflow point in the header (row 1)
    page.check("#mode-paste")
    page.fill("#upload-text", forecast_csv(seed=2).decode().replace("w6_", "w9_"))
    page.click("#upload-submit")
    page.wait_for_selector("#upload-problems li.problem[data-row='1'][data-column='w9_mean']")
    assert server.get(f"{V1}/forecasts").json()["total"] == before

    # a good file
    page.check("#mode-file")
    good = forecast_csv(seed=3)
    page.set_input_files(
        "#upload-file", files=[{"name": "good.csv", "mimeType": "text/csv", "buffer": good}]
    )
    page.fill("#upload-name", "dashboard test")
    page.click("#upload-submit")
    ok = page.locator("#upload-result .alert-ok")
    ok.wait_for()
    fid = int(ok.get_attribute("data-forecast"))
    assert page.locator("#upload-problems").is_hidden()
    stored = server.get(f"{V1}/forecasts/{fid}").json()
    assert stored["source"] == "upload" and stored["name"] == "dashboard test"
    row = page.locator(f"#forecast-table tr[data-id='{fid}']")
    row.wait_for()
    assert "upload" in row.inner_text() and "288" in row.inner_text()
    wait_drawn(page, "chart-forecast")
    assert traces_in(page, "chart-forecast") == 12  # a band and a line per inflow point
    assert all("(m³/s)" in t for t in y_titles(page, "chart-forecast"))
    assert "time (UTC)" in x_titles(page, "chart-forecast")
    assert page.locator("#chart-forecast .legendtext", has_text="σ").count() >= 1
    tab.shot("forecasts")


def assert_launch_form_is_the_vocabulary(page: Any, server: Server) -> None:
    """The launch form as GET /vocabulary and the network's description say: the choices with
    their labels, every default and bound, and the network's default event selected."""
    vocab = server.get(f"{V1}/vocabulary").json()
    params = vocab["run_parameters"]
    network = server.get(f"{V1}/network").json()
    assert page.locator("#run-event").input_value() == network["default_event"]

    def options(select: str) -> list[tuple[str, str]]:
        return page.eval_on_selector(select, "s => [...s.options].map(o => [o.value, o.text])")

    assert options("#run-controller") == [[c["name"], c["label"]] for c in vocab["controllers"]]
    assert page.locator("#run-controller").input_value() == params["controller"]["default"]
    assert options("#run-outflow-limit") == [
        [o["name"], o["label"]] for o in vocab["outflow_limits"]
    ]
    assert page.locator("#run-outflow-limit").input_value() == params["outflow_limit"]["default"]
    assert [v for v, _ in options("#sweep-family")] == [f["name"] for f in vocab["families"]]
    for name in ("gamma", "bound", "scale", "offset", "horizon", "seed"):
        p, box = params[name], page.locator(f"#run-{name}")
        shown = box.input_value()
        assert (float(shown) if shown else None) == p["default"], name
        for attr, bound in (("min", "minimum"), ("max", "maximum")):
            want = p[bound] if p[bound] is not None else p[f"exclusive_{bound}"]
            got = box.get_attribute(attr)
            assert (float(got) if got is not None else None) == want, (name, attr)
        assert box.get_attribute("step") == ("1" if p["type"] == "integer" else "any"), name
    gamma = page.locator("#run-gamma")
    assert float(gamma.get_attribute("min")) == params["gamma"]["exclusive_minimum"] == 0
    assert float(gamma.get_attribute("data-exclusive-min")) == 0  # the API refuses 0 itself
    hint = page.locator(".field[data-field='gamma'] .hint").inner_text()
    assert hint.endswith(f"in (0, {params['gamma']['maximum']:g}]"), hint


@pytest.mark.slow
def test_launch_run_and_watch_its_progress(new_tab: Any, server: Server) -> None:
    tab: Tab = new_tab()
    page = tab.open("#/runs")
    page.wait_for_selector("#launch-form")
    assert_launch_form_is_the_vocabulary(page, server)
    page.select_option("#run-event", "oct2005")
    page.select_option("#run-controller", "ccmpc")
    page.fill("#run-gamma", "0.95")
    page.fill("#run-bound", "0.5")
    page.fill("#run-horizon", "12")
    page.click("#launch-submit")
    queued = page.locator("#launch-message [data-run]")
    queued.wait_for()
    run_id = int(queued.get_attribute("data-run"))
    bar = page.locator(f"#runs-table tr[data-id='{run_id}'] .progress")
    bar.wait_for()
    seen: list[tuple[str, float]] = []
    deadline = time.monotonic() + 120
    shot_running = False
    while time.monotonic() < deadline:
        status = bar.get_attribute("data-status")
        progress = float(bar.get_attribute("data-progress") or 0)
        if not seen or seen[-1] != (status, progress):
            seen.append((status, progress))
        if status == "running" and 0 < progress < 100 and not shot_running:
            tab.shot("runs-running")
            shot_running = True
        if status in ("done", "failed", "cancelled"):
            break
        page.wait_for_timeout(150)
    assert seen and seen[0][0] in ("queued", "running"), seen
    assert seen[-1] == ("done", 100.0), (seen, server.log_tail())
    values = [p for _, p in seen]
    assert values == sorted(values), seen  # the bar only moves forward
    assert bar.locator("progress").evaluate("p => [p.value, p.max]") == [100, 100]
    params = server.get(f"{V1}/runs/{run_id}").json()["params"]
    assert (params["gamma"], params["horizon"], params["controller"]) == (0.95, 12, "ccmpc")
    tab.shot("runs")


@pytest.mark.slow
def test_run_detail_traces_window_and_kpis(
    new_tab: Any, server: Server, two_runs: list[dict[str, Any]]
) -> None:
    run = two_runs[0]
    tab: Tab = new_tab(token="read")
    page = tab.open(f"#/runs/{run['id']}")
    charts = {
        "chart-volumes": 6,  # T1..T6
        "chart-settings": 4,  # V2, V3, V4, V6
        "chart-outflows": 8,  # planned and realized per orifice
        "chart-cso": 10,  # T1..T6, P7..P10
    }
    for div in [*charts, "chart-inflows"]:
        wait_drawn(page, div)
    for div, n in charts.items():
        assert traces_in(page, div) == n, div
    assert traces_in(page, "chart-inflows") >= 6
    assert all("(m³)" in t for t in y_titles(page, "chart-volumes"))
    assert y_titles(page, "chart-settings") == ["setting (0–1, fraction open)"]
    assert all("(m³/s)" in t for t in y_titles(page, "chart-outflows"))
    assert all("(m³/s)" in t for t in y_titles(page, "chart-cso"))
    assert all("(m³/s)" in t for t in y_titles(page, "chart-inflows"))
    assert x_titles(page, "chart-settings") == ["model time (UTC)"]
    # the maximum of each tank is drawn and labelled
    notes = page.locator("#chart-volumes .annotation-text").all_text_contents()
    assert notes.count("max") == 6, notes
    tab.shot("run-detail")

    # the window: day 1 to 2 is asked for again, at about the plot's width
    asked: list[str] = []
    page.on("request", lambda r: asked.append(r.url) if "/traces" in r.url else None)
    page.fill("#window-from", "1")
    page.fill("#window-to", "2")
    page.click("#window-apply")
    for div in [*charts, "chart-inflows"]:
        page.wait_for_selector(f"#{div}[data-window='86400,172800']")
    assert len(asked) == 5 and all("start=86400" in u and "end=172800" in u for u in asked)
    url = next(u for u in asked if "setting_V2" in u)
    found = re.search(r"max_points=(\d+)", url)
    assert found, url
    points = int(found.group(1))
    width = page.evaluate("document.getElementById('chart-settings').clientWidth")
    assert 200 <= points <= 4000 and abs(points - width) <= max(50, width * 0.1), (points, width)
    start_ms = page.evaluate("Date.parse('2005-10-19T00:00:00Z')")
    xs = page.evaluate("document.getElementById('chart-settings').data.flatMap(t => t.x)")
    assert min(xs) >= start_ms + 86400e3 and max(xs) <= start_ms + 172800e3
    assert "start=86400" in page.url and "end=172800" in page.url  # the window is linkable
    tab.shot("run-detail-day-1")

    # KPIs equal the API's
    kpis = server.get(f"{V1}/runs/{run['id']}").json()["kpis"]
    for label, v in kpis["cso"].items():
        cell = page.locator(f"#kpi-cso tr[data-row='{label}'] td.num").inner_text()
        assert cell == volume_text(v), (label, cell, v)
    totals = page.locator("#kpi-totals").inner_text()
    for key in ("river", "creek", "total", "wwtp"):
        assert volume_text(kpis[key]) in totals, key


RUN_CHARTS = {  # chart -> (the families it draws, its y-axis quantity)
    "chart-volumes": (("volume",), "volume"),
    "chart-settings": (("setting",), "setting"),
    "chart-outflows": (("planned", "realized"), "flow"),
    "chart-cso": (("cso",), "CSO flow"),
    "chart-inflows": (("w_mean", "w_std", "w_actual"), "inflow"),
}


def unit_text(unit: str) -> str:
    return unit.replace("m3", "m³")


@pytest.mark.slow
def test_run_charts_take_names_and_units_from_the_catalogue(
    new_tab: Any, server: Server, two_runs: list[dict[str, Any]]
) -> None:
    """The run page labels its charts with the units of the run's trace catalogue (GET
    /runs/{id} `traces`) and asks only for the names it lists: served as is, and served with
    other units and without the CSO family, the page follows."""
    run_id = two_runs[0]["id"]
    detail = server.get(f"{V1}/runs/{run_id}").json()
    fams = {f["family"]: f for f in detail["traces"]}
    assert set(fams) >= {k for keys, _ in RUN_CHARTS.values() for k in keys}
    tab: Tab = new_tab(token="read")
    page = tab.open(f"#/runs/{run_id}")
    for div, (keys, quantity) in RUN_CHARTS.items():
        wait_drawn(page, div)
        unit = fams[keys[-1]]["unit"]
        want = "setting (0–1, fraction open)" if unit == "1" else f"{quantity} ({unit_text(unit)})"
        assert set(y_titles(page, div)) == {want}, div
    head = page.locator("#kpi-cso thead th.num").text_content()
    assert head == f"CSO volume ({unit_text(detail['kpi_units']['cso'])})"

    other = {"m3": "ML", "m3/s": "L/s", "1": "%"}

    def altered(route: Any) -> None:
        response = route.fetch()
        body = response.json()
        body["traces"] = [
            {**f, "unit": other.get(f["unit"], f["unit"])}
            for f in body["traces"]
            if f["family"] != "cso"
        ]
        body["kpi_units"] = {**body["kpi_units"], "cso": "ML"}
        route.fulfill(response=response, json=body)

    tab = new_tab(token="read")
    tab.page.route(re.compile(rf"/api/v1/runs/{run_id}$"), altered)
    asked: list[str] = []
    tab.page.on("request", lambda r: asked.append(r.url) if "/traces?" in r.url else None)
    page = tab.open(f"#/runs/{run_id}")
    for div, (_, quantity) in RUN_CHARTS.items():
        if div == "chart-cso":
            continue
        wait_drawn(page, div)
        unit = {"setting": "%", "volume": "ML"}.get(quantity, "L/s")
        assert set(y_titles(page, div)) == {f"{quantity} ({unit})"}, div
    hover = page.evaluate("document.getElementById('chart-volumes').data[0].hovertemplate")
    assert " ML<extra>" in hover, hover
    assert page.locator("#chart-cso").count() == 0
    assert page.get_by_text("This run has no such traces.").count() == 1
    assert len(asked) == 4 and not any("cso_" in u for u in asked), asked
    assert page.locator("#kpi-cso thead th.num").text_content() == "CSO volume (ML)"
    tab.shot("run-detail-units")


@pytest.mark.slow
def test_compare_tables_equal_the_api(
    new_tab: Any, server: Server, two_runs: list[dict[str, Any]], tmp_path: Path
) -> None:
    ids = [r["id"] for r in two_runs]
    tab: Tab = new_tab(token="read")
    page = tab.open(f"#/compare?runs={ids[0]},{ids[1]}")
    page.wait_for_selector("table.table-cso")
    cso = page.locator("table.table-cso")
    rows = cso.locator("tbody th").all_inner_texts()
    assert rows == CSO_ROWS + PCT_ROWS
    heads = cso.locator("thead th").all_inner_texts()
    labels = [f"#{r['id']} {controller_label(r['controller'])}" for r in two_runs]
    assert heads[0] == "Tank & Pipes" and labels[0] in heads[1] and "(reference)" in heads[1]
    assert labels[1] in heads[2] and "(reference)" not in heads[2]
    kpis = [server.get(f"{V1}/runs/{i}").json()["kpis"] for i in ids]

    def api_value(k: dict[str, Any], row: str) -> float:
        return k["cso"][row] if row in k["cso"] else k[row.lower()]

    for row in CSO_ROWS:
        cells = cso.locator(f"tr[data-row='{row}'] td").all_inner_texts()
        for j, k in enumerate(kpis):
            v = api_value(k, row)
            assert cells[j] == volume_text(v), (row, j, cells[j], v)
            assert abs(cell_number(cells[j]) - v) <= 0.5
    ref, other = kpis
    for row, key in zip(PCT_ROWS, ("river", "creek", "total"), strict=True):
        cells = cso.locator(f"tr[data-row='{row}'] td").all_inner_texts()
        expected = (ref[key] - other[key]) / ref[key] * 100
        assert cells[0] == "" and cells[1] == pct_text(expected), (row, cells, expected)
    wwtp = page.locator("table.table-wwtp")
    assert wwtp.locator("tbody th").all_inner_texts() == ["WWTP Vol.", "Imp. %"]
    vol = wwtp.locator("tr[data-row='WWTP Vol.'] td").all_inner_texts()
    assert vol == [volume_text(ref["wwtp"]), volume_text(other["wwtp"])]
    imp = wwtp.locator("tr[data-row='Imp. %'] td").all_inner_texts()
    assert imp == ["", pct_text((other["wwtp"] - ref["wwtp"]) / ref["wwtp"] * 100)]

    # T2, T3, T4, T6 overlaid, one line per scenario, in the scenario's colour everywhere
    wait_drawn(page, "chart-compare-volumes")
    wait_drawn(page, "chart-compare-cso")
    assert page.locator("#chart-compare-cso .barlayer .trace").count() == 2
    assert traces_in(page, "chart-compare-volumes") == 8
    assert all("(m³)" in t for t in y_titles(page, "chart-compare-volumes"))
    titles = page.locator("#chart-compare-volumes .annotation-text").all_text_contents()
    assert [t.split(" ")[0] for t in titles if "·" in t] == ["T2", "T3", "T4", "T6"]
    line_colors = page.evaluate(
        "Object.fromEntries(document.getElementById('chart-compare-volumes').data"
        ".map(t => [t.name, t.line.color]))"
    )
    bar_colors = page.evaluate(
        "Object.fromEntries(document.getElementById('chart-compare-cso').data"
        ".map(t => [t.name, t.marker.color]))"
    )
    swatches = page.evaluate(
        "[...document.querySelectorAll('table.table-cso thead .swatch')]"
        ".map(s => getComputedStyle(s).backgroundColor)"
    )
    assert line_colors == bar_colors and len(set(line_colors.values())) == 2
    for j, label in enumerate(labels):
        assert swatches[j] == _rgb(line_colors[label]), (swatches, line_colors)
    tab.shot("compare")

    # CSV export: the API's CSV of both tables
    with page.expect_download() as dl:
        page.click("#export-csv")
    saved = tmp_path / "compare.csv"
    dl.value.save_as(str(saved))
    api_csv = server.get(f"{V1}/compare", params={"runs": f"{ids[0]},{ids[1]}", "format": "csv"})
    assert saved.read_text() == api_csv.text
    assert saved.read_text().splitlines()[0] == f"table,row,{labels[0]},{labels[1]}"


def _rgb(hex_color: str) -> str:
    h = hex_color.lstrip("#")
    return "rgb({}, {}, {})".format(*(int(h[i : i + 2], 16) for i in (0, 2, 4)))


@pytest.mark.slow
def test_make_a_plan_and_see_it_on_now(new_tab: Any, server: Server) -> None:
    fc = server.upload(forecast_csv(seed=11, level=0.6), name="plan-forecast.csv")
    tab: Tab = new_tab()
    page = tab.open("#/now")
    page.wait_for_selector("#plan-form")
    if server.get(f"{V1}/plans").json()["total"] == 0:
        assert "No plan has been made yet" in page.locator("main").inner_text()
    volumes = {"T1": 300, "T2": 500, "T3": 1200, "T4": 250, "T5": 200, "T6": 300}
    for tank, v in volumes.items():
        page.fill(f"input[name='volume-{tank}']", str(v))
    page.select_option("select[name='forecast_id']", str(fc["id"]))
    page.fill("input[name='time']", "2005-10-19T06:00")
    # a bad confidence level: the server's error next to the field
    page.fill("input[name='gamma']", "0")
    page.click("#plan-submit")
    err = page.locator(".field[data-field='gamma'] .field-error")
    err.wait_for()
    assert "greater than 0" in err.inner_text()
    page.fill("input[name='gamma']", "0.9")
    page.click("#plan-submit")
    made = page.locator("#plan-made")
    made.wait_for()
    plan = server.get(f"{V1}/plans/latest").json()
    assert made.get_attribute("data-plan-id") == str(plan["id"])
    page.wait_for_selector(f"#plan-summary[data-plan-id='{plan['id']}'] #plan-settings .setting")
    assert plan["forecast_id"] == fc["id"] and plan["time"].startswith("2005-10-19T06:00")
    assert {k: plan["volumes"][k][0] for k in volumes} == pytest.approx(volumes)
    cards = page.locator("#plan-settings .setting")
    assert cards.count() == 4
    shown = {
        card.get_attribute("data-orifice"): card.locator(".setting-value").inner_text()
        for card in cards.all()
    }
    assert shown == {o: f"{v:,.3f}" for o, v in plan["settings"].items()}
    assert set(shown) == {"V2", "V3", "V4", "V6"}
    created = plan["created_at"].replace("T", " ")[:16] + " UTC"
    assert page.locator("#plan-computed").inner_text() == created
    link = page.locator("#plan-forecast-link")
    assert link.get_attribute("href") == f"#/forecasts?id={fc['id']}"
    # the plan's volumes are drawn once, in the tanks' timelines (expectation and band each)
    for tank in volumes:
        page.wait_for_selector(f"#chart-now-{tank} .tl-expected[d^='M']", state="attached")
        drawn = page.eval_on_selector(f"#chart-now-{tank}", "d => d.series.plan.expected")
        assert drawn == pytest.approx(plan["volumes"][tank]), tank
        # over the plot's width (the service's clock, far from 2005, is not in its span)
        line = page.locator(f"#chart-now-{tank} .tl-expected").bounding_box()
        assert line is not None and line["width"] > 200, (tank, line)
    assert page.locator("#chart-plan-volumes, #chart-expected-cso").count() == 0
    table = page.locator("#expected-cso-table").inner_text()
    for tank, v in plan["expected_cso"].items():
        assert tank in table and volume_text(v) in table
    alerts = page.locator("#plan-alerts")
    if plan["total_expected_cso"] > 0.5:
        assert alerts.locator("[data-kind='cso']").count() == 1
    assert alerts.locator("[data-kind='stale']").count() == (1 if plan["stale"] else 0)
    tab.shot("now")

    # a newer forecast makes the plan stale, and the page says so
    server.upload(forecast_csv(seed=12, level=0.6), name="newer.csv")
    page.reload()
    stale = page.locator("#plan-alerts [data-kind='stale']")
    stale.wait_for()
    assert "newer forecast" in stale.inner_text()
    reasons = server.get(f"{V1}/plans/{plan['id']}").json()["stale_reasons"]
    assert reasons and [li.inner_text() for li in stale.locator("li").all()] == reasons
    assert all(alerts.inner_text().count(r) == 1 for r in reasons)  # not again among the notes
    tab.shot("now-stale")
