"""The Now page as a situational picture, in Chromium against a real ``ccmpc serve`` with the
operations loop on a replay clock and observations and a forecast posted over HTTP: the
schematic shows every tank with the posted fill, a tank crossing the fill limit changes colour
and raises an alarm on the page, acknowledging (operate token) moves it out of the active list,
the time to overflow equals the API's, and a new step shows without a reload. On astlingen and
on theta (the operations network of a service that serves both; theta's service sets
``[alarms] fill_pct = 85``, which the page takes from ``/operations/current``). The timelines
are light SVG (no Plotly on the page until a timeline's "Interactive" is pressed), updated in
place by a new step. Each test sets up its own clock state (its steps after the service's
newest: an observation may be at most ``max_future_s`` ahead of the service clock), so any one
of them runs alone (``pytest -k``) or in any order."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import UTC, datetime
from typing import Any

import pytest

from tests.frontend.conftest import Server
from tests.frontend.ops_server import OpsServer, ops_server, step_time

T0 = datetime(2005, 10, 19, 6, 0, tzinfo=UTC)
LOW = 0.5
BASE = 0.3  # test_now_situation's start: far enough below the limits for any step's plan
HIGH = 0.95  # above the fill_high limit (90 %; theta's service: 85 %)
FILL_PCT = {"astlingen": None, "theta": 85.0}  # [alarms] fill_pct of each service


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
    with ops_server(root, request.param, FILL_PCT[request.param]) as o:
        o.forecast(step_time(T0, -2), level=0.05 if request.param == "astlingen" else 0.1)
        o.step_at(T0, {t["name"]: LOW for t in o.tanks})
        yield o


@pytest.fixture(scope="module")
def server(ops: OpsServer) -> Server:
    """new_tab's server: the operations one."""
    return ops.srv


def next_step(ops: OpsServer, k: int = 1) -> datetime:
    """The time ``k`` steps after the service's newest step (the module's tests share one
    service and its clock, which only moves on)."""
    return step_time(datetime.fromisoformat(ops.current()["time"]), k)


PLOTLY = "/static/vendor/plotly.min.js"


def timeline(page: Any, tank: str) -> dict[str, Any]:
    """What the tank's SVG timeline shows: its series (display units), maximum and fill limit,
    marker count, the axis title and tick labels, whether the now and limit lines are drawn, and
    how often it was drawn."""
    return dict(
        page.eval_on_selector(
            f"#chart-now-{tank}",
            """(d) => ({
                svg: d.querySelectorAll('svg.timeline').length,
                maxVolume: d.series.maxVolume, limit: d.series.limit, observed: d.series.observed.y,
                limitLine: d.querySelector('.tl-limit').getAttribute('visibility'),
                planned: d.series.plan ? d.series.plan.expected : null,
                markers: d.querySelectorAll('.tl-markers circle').length,
                path: d.querySelector('.tl-observed').getAttribute('d'),
                title: d.querySelector('.tl-ytitle').textContent,
                yticks: [...d.querySelectorAll('.tl-yaxis text')].map((t) => t.textContent),
                xticks: [...d.querySelectorAll('.tl-xaxis g')].map((g) => g.dataset.time),
                now: d.querySelector('.tl-now').getAttribute('visibility'),
                drawn: Number(d.dataset.drawn), kept: Boolean(d.querySelector('svg').__kept),
            })""",
        )
    )


def fills_on_page(page: Any) -> dict[str, float]:
    return {
        g.get_attribute("data-tank"): float(g.get_attribute("data-fill"))
        for g in page.locator("#now-schematic g.sch-tank").all()
    }


def on_network(tab: Any, name: str) -> Any:
    """The tab with ``name`` chosen in the header (kept in sessionStorage, as the selector does)."""
    tab.page.context.add_init_script(
        "sessionStorage.getItem('ccmpc.network') || "
        f"sessionStorage.setItem('ccmpc.network', {name!r});"
    )
    return tab


def test_now_situation(new_tab: Any, ops: OpsServer, tmp_path: Any) -> None:
    names = [t["name"] for t in ops.tanks]
    start = next_step(ops)
    ops.step_at(start, {n: BASE for n in names})  # every tank at BASE, whatever ran before
    tab = on_network(new_tab(ops.operate_token), ops.network)
    asked: list[str] = []
    tab.page.on("request", lambda r: asked.append(r.url) if PLOTLY in r.url else None)
    page = tab.open("#/now?poll=700")
    page.wait_for_selector("#now-schematic g.sch-tank")
    page.wait_for_selector("#now-updated[data-step-id]:not([data-step-id=''])", state="attached")
    # every tank, with the fill of the posted observation
    assert sorted(fills_on_page(page)) == sorted(names)
    assert all(v == pytest.approx(100 * BASE, abs=0.05) for v in fills_on_page(page).values())
    states = {
        g.get_attribute("data-tank"): g.get_attribute("data-state")
        for g in page.locator("#now-schematic g.sch-tank").all()
    }
    hot = names[0]
    assert states[hot] == "normal"
    colour_before = page.eval_on_selector(
        f"#now-schematic g[data-tank='{hot}'] .sch-level", "e => getComputedStyle(e).fill"
    )
    assert (
        page.locator("#now-headline [data-kind='ok']")
        .inner_text()
        .startswith("No overflow expected")
    )
    # the timelines: light SVG, no Plotly asked for
    for n in names:
        page.wait_for_selector(f"#chart-now-{n} svg.timeline", state="attached")
    assert asked == [] and page.evaluate("typeof window.Plotly") == "undefined"
    before = timeline(page, hot)
    top = next(t["max_volume"] for t in ops.tanks if t["name"] == hot)
    assert before["svg"] == 1 and before["maxVolume"] == pytest.approx(top)
    limit_pct = ops.current()["fill_limit_pct"]  # the service's (theta's: 85 %), no alarm's yet
    assert before["limit"] == pytest.approx(top * limit_pct / 100)
    assert before["limitLine"] == "visible"
    assert before["markers"] == len(before["observed"]) > 0 and before["path"].startswith("M")
    assert before["observed"][-1] == pytest.approx(BASE * top)
    assert before["planned"] and before["now"] == "visible" and before["title"] == "m³"
    assert before["yticks"][0] == "0" and len(before["yticks"]) >= 3 and len(before["xticks"]) >= 2
    page.eval_on_selector(f"#chart-now-{hot} svg", "(s) => { s.__kept = true; }")
    first_step = page.get_attribute("#now-updated", "data-step-id")
    renders = int(page.get_attribute("#now-updated", "data-renders") or 0)

    # a new step: the first tank crosses the fill limit; the page follows without a reload
    page.evaluate("() => { window.__noReload = true; }")
    t1 = step_time(start, 1)
    cur = ops.step_at(t1, {n: (HIGH if n == hot else BASE) for n in names})
    page.wait_for_selector(f"#now-updated[data-step-id='{cur['step_id']}']", state="attached")
    assert page.evaluate("() => window.__noReload") is True
    assert cur["step_id"] != int(first_step or 0)
    assert int(page.get_attribute("#now-updated", "data-renders") or 0) > renders
    # the same SVG, updated in place: one more observation, one more marker
    after = timeline(page, hot)
    assert after["kept"] and after["svg"] == 1 and after["drawn"] > before["drawn"]
    assert after["markers"] == before["markers"] + 1 == len(after["observed"])
    assert after["observed"][-1] == pytest.approx(HIGH * top)
    # the readout at the now line: the observation's volume, in m³
    page.locator(f"#chart-now-{hot}").scroll_into_view_if_needed()
    line = page.locator(f"#chart-now-{hot} .tl-now").bounding_box()
    page.mouse.move(line["x"] + line["width"] / 2, line["y"] + line["height"] / 2)
    readout = page.locator(f"#chart-now-{hot} .tl-readout").inner_text()
    assert readout.startswith(t1.strftime("%H:%M UTC")), readout
    assert f"observed {fmt(HIGH * top, 0)}" in readout and readout.endswith("m³"), readout
    assert page.evaluate("typeof window.Plotly") == "undefined"
    page.wait_for_selector(
        f"#now-schematic g[data-tank='{hot}']:not([data-state='normal'])", state="attached"
    )
    assert float(page.get_attribute(f"#now-schematic g[data-tank='{hot}']", "data-fill")) == (
        pytest.approx(100 * HIGH, abs=0.05)
    )
    colour_after = page.eval_on_selector(
        f"#now-schematic g[data-tank='{hot}'] .sch-level", "e => getComputedStyle(e).fill"
    )
    assert colour_after != colour_before
    raised = [a for a in ops.alarms("raised") if a["key"] == f"fill_high:{hot}"]
    assert len(raised) == 1  # (one alarm per condition until it clears)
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
        first = min(
            near,
            key=lambda n: (
                ttf[n]["expected"] if ttf[n]["expected"] is not None else 1e9 + ttf[n]["upper"]
            ),
        )
        if ttf[first]["expected"] is not None:
            assert f"tank {first} at " in head and minutes(ttf[first]["expected"]) in head
    else:  # the tank is at its fill limit: never the green "No overflow expected"
        assert "No overflow expected" not in head
        limit = ops.current()["fill_limit_pct"]
        assert f"tank {hot} at 95 % - at or above the {limit:g} % fill limit" in head

    page.set_viewport_size({"width": 1440, "height": 900})
    page.evaluate("() => window.scrollTo(0, 0)")
    page.screenshot(path=str(tmp_path / f"now-{ops.network}-1440x900.png"), full_page=True)
    # acknowledge (operate token): out of the active list, into the acknowledged one
    item.locator("button.ack").click()
    page.locator(f"#alarms-acknowledged li[data-key='fill_high:{hot}']").wait_for()
    assert page.locator(f"#alarms-active li[data-key='fill_high:{hot}']").count() == 0
    [acked] = [a for a in ops.alarms() if a["id"] == raised[0]["id"]]
    assert acked["state"] == "acknowledged" and acked["acknowledged_by"] == "token:operator-anna"
    page.set_viewport_size({"width": 800, "height": 1100})
    page.wait_for_timeout(300)
    page.evaluate("() => window.scrollTo(0, 0)")
    page.screenshot(path=str(tmp_path / f"now-{ops.network}-800x1100.png"), full_page=True)
    assert page.evaluate("() => document.documentElement.scrollWidth <= window.innerWidth + 1")


def test_read_token_sees_no_acknowledge(new_tab: Any, ops: OpsServer) -> None:
    tab = on_network(new_tab("read"), ops.network)
    page = tab.open("#/now?poll=700")
    page.wait_for_selector("#now-schematic g.sch-tank")
    page.locator("#alarms-active").wait_for()
    assert page.locator("#now-alarms button.ack").count() == 0
    settings = ops.current()["settings"]
    assert page.locator("#ops-settings tbody tr").count() == len(settings)


def near_max(ops: OpsServer, cur: dict[str, Any]) -> dict[str, str]:
    """What the headline must say per tank from the API's numbers: "danger" (the plan's
    expected volume reaches the maximum), "warning" (the gamma-quantile does, the fill now is at
    or above the service's fill limit, or the gamma-quantile's peak over the horizon is), or
    nothing."""
    limit = cur["fill_limit_pct"]
    assert limit == (FILL_PCT[ops.network] or 90.0)
    plan = ops.srv.get(f"/api/v1/plans/{cur['plan_id']}").json()
    fills = {
        o["sensor"]: o["value"]
        for o in ops.srv.get("/api/v1/observations/latest", params={"network": ops.network}).json()[
            "items"
        ]
        if o["quantity"] == "volume"
    }
    out: dict[str, str] = {}
    for t in ops.tanks:
        n, top = t["name"], t["max_volume"]
        reach = cur["time_to_overflow"][n]
        peak = 100 * max(plan["volume_upper"][n]) / top
        if reach["expected"] is not None or plan["expected_cso"].get(n, 0) > 0.5:
            out[n] = "danger"
        elif reach["upper"] is not None or 100 * fills[n] / top >= limit or peak >= limit:
            out[n] = "warning"
    return out


def fmt(v: float, digits: int) -> str:
    """format.js num(): en-US separators, no "-0"."""
    return f"{round(v, digits) + 0.0:,.{digits}f}"


def schematic_shows_the_plan(page: Any, ops: OpsServer, cur: dict[str, Any]) -> None:
    """Each controlled outlet's setting in force and planned flow, each structure's expected
    spill (the step's plan), on the schematic; a plan without CSO says so in words."""
    plan = ops.srv.get(f"/api/v1/plans/{cur['plan_id']}").json()
    svg = page.locator("#now-schematic")
    for outlet, setting in cur["settings"].items():
        label = svg.locator(f"text[data-outlet='{outlet}']").text_content() or ""
        assert label == f"{outlet} · {fmt(100 * setting, 0)} % open", label
        rate = svg.locator(f"text[data-flow='{outlet}']").text_content()
        assert rate == f"{fmt(plan['planned_flow'][outlet], 3)} m³/s", (outlet, rate)
    for st in ops.description["structures"]:
        if st["label"] in plan["expected_cso"]:
            text = svg.locator(f"text[data-structure='{st['label']}']").text_content() or ""
            assert f"{fmt(plan['expected_cso'][st['label']], 0)} m³" in text, (st, text)
    page.wait_for_selector(f"#plan-summary[data-plan-id='{plan['id']}']", state="attached")
    no_cso = page.locator("#plan-alerts [data-kind='no-cso']").count()
    assert no_cso == (1 if plan["total_expected_cso"] <= 0.5 else 0)


def test_headline_is_never_green_at_the_fill_limit(new_tab: Any, ops: OpsServer) -> None:
    names = [t["name"] for t in ops.tanks]
    start = next_step(ops)
    tab = on_network(new_tab("read"), ops.network)
    page = tab.open("#/now?poll=500")
    assert page.title() == f"Now · {ops.network} · CC-MPC"
    for k, fills in (
        (0, {n: 0.99 if n == names[-1] else LOW for n in names}),
        (1, {n: 0.91 if n == names[0] else LOW for n in names}),
        (2, {n: 0.2 for n in names}),
        (3, {n: 0.87 if n == names[0] else 0.2 for n in names}),  # between theta's 85 and 90
    ):
        cur = ops.step_at(step_time(start, k), fills)
        page.wait_for_selector(f"#now-updated[data-step-id='{cur['step_id']}']", state="attached")
        expected = near_max(ops, cur)
        head = page.locator("#now-headline")
        lines = {
            li.get_attribute("data-tank"): (li.get_attribute("data-level"), li.inner_text())
            for li in head.locator("li").all()
        }
        assert {n: lv for n, (lv, _) in lines.items()} == expected, (k, lines, expected)
        for n, (_, text) in lines.items():
            pct = round(100 * fills[n])
            assert text.startswith(f"tank {n} at {pct} % - "), text
            if cur["time_to_overflow"][n]["expected"] is not None:
                assert (
                    f"overflow expected in {minutes(cur['time_to_overflow'][n]['expected'])}"
                    in text
                    or "overflow now" in text
                )
        first, reach, limit = names[0], cur["time_to_overflow"][names[0]], cur["fill_limit_pct"]
        if k == 3:  # 87 %: over theta's limit, under astlingen's
            assert reach["upper"] is None, reach  # so the line is the fill's, if any
            text = lines.get(first, ("", ""))[1]
            if 100 * fills[first] >= limit:
                assert f"at or above the {limit:g} % fill limit" in text
            else:
                assert "fill limit" not in text
        schematic_shows_the_plan(page, ops, cur)
        green = head.locator("[data-kind='ok']").count() == 1
        assert green == (not expected), (k, head.inner_text())
        if any(100 * f >= cur["fill_limit_pct"] for f in fills.values()):
            assert "No overflow expected" not in head.inner_text()


def boxes(page: Any) -> list[dict[str, Any]]:
    return page.evaluate("""() => [...document.querySelectorAll('main .chart, #now-schematic')]
        .map((e) => { const r = e.getBoundingClientRect();
                      return {id: e.id, x: r.x, y: r.y, w: r.width, h: r.height}; })""")


def overlapping(bs: list[dict[str, Any]]) -> list[tuple[str, str]]:
    out = []
    for i, a in enumerate(bs):
        for b in bs[i + 1 :]:
            if (
                a["x"] < b["x"] + b["w"] - 0.5
                and b["x"] < a["x"] + a["w"] - 0.5
                and a["y"] < b["y"] + b["h"] - 0.5
                and b["y"] < a["y"] + a["h"] - 0.5
            ):
                out.append((a["id"], b["id"]))
    return out


def test_one_plan_request_per_refresh_and_no_overlap(new_tab: Any, ops: OpsServer) -> None:
    tab = on_network(new_tab("write"), ops.network)
    page = tab.page
    seen: list[tuple[str, int]] = []
    page.on("response", lambda r: seen.append((r.url, r.status)))
    tab.open("#/now?poll=400")
    page.wait_for_selector("#plan-form")
    renders = int(page.get_attribute("#now-updated", "data-renders") or 0)
    # from the end of one refresh (the next starts a poll later) to the end of the third after
    page.wait_for_selector(f"#now-updated[data-renders='{renders + 1}']", state="attached")
    seen.clear()
    page.wait_for_selector(f"#now-updated[data-renders='{renders + 4}']", state="attached")
    plans = [u for u, _ in seen if "/api/v1/plans" in u]
    assert len(plans) == 3 and all("/api/v1/plans/latest" in u for u in plans), plans
    assert [u for u, code in seen if code >= 400] == []
    # the old plan section's charts are gone: the plan's volumes are in the timelines
    assert page.locator("#chart-plan-volumes, #chart-expected-cso").count() == 0
    assert page.locator("#plan-summary #expected-cso-table").count() == 1
    for w, h in ((1440, 900), (800, 1100)):
        page.set_viewport_size({"width": w, "height": h})
        page.wait_for_timeout(400)
        bs = boxes(page)
        assert len(bs) == len(ops.tanks) + 1, bs
        assert overlapping(bs) == [], (w, bs)
        assert all(b["x"] >= 0 and b["x"] + b["w"] <= w + 1 for b in bs), (w, bs)
        assert page.evaluate("() => document.documentElement.scrollWidth <= window.innerWidth + 1")
        # each timeline laid out again at its box's width (no SVG wider than its box)
        widths = page.eval_on_selector_all(
            ".now-chart",
            "ds => ds.map((d) => [Number(d.querySelector('svg').getAttribute('width')),"
            " d.clientWidth])",
        )
        assert all(svg == box for svg, box in widths), (w, widths)


def test_screenshots_of_now(new_tab: Any, ops: OpsServer, tmp_path: Any) -> None:
    """Now at 1440x900 and 800x1100 with a tank over its fill limit (for the closing note),
    its timeline opened in Plotly ("Interactive": Plotly loaded then, the same series drawn)."""
    names = [t["name"] for t in ops.tanks]
    tab = on_network(new_tab(ops.operate_token), ops.network)
    page = tab.open("#/now?poll=700")
    cur = ops.step_at(next_step(ops), {n: (0.97 if n == names[0] else 0.6) for n in names})
    page.wait_for_selector(f"#now-updated[data-step-id='{cur['step_id']}']", state="attached")
    for name in names:
        page.wait_for_selector(f"#chart-now-{name}[data-drawn]", state="attached")
    assert page.evaluate("typeof window.Plotly") == "undefined"
    box = f"#chart-now-{names[0]}"
    page.click(f"{box} .tl-toggle")
    page.wait_for_selector(f"{box}[data-interactive] .tl-plotly .main-svg", state="attached")
    assert page.get_attribute(f"{box} .tl-toggle", "aria-pressed") == "true"
    assert page.locator(f"{box} svg.timeline").is_hidden()
    drawn = page.eval_on_selector(
        box,
        "d => ({plotly: Object.fromEntries(d.querySelector('.tl-plotly').data"
        ".map((t) => [t.name, t.y])), series: d.series})",
    )
    assert drawn["plotly"]["observed"] == drawn["series"]["observed"]["y"]
    assert drawn["plotly"]["planned E"] == drawn["series"]["plan"]["expected"]
    for w, h in ((1440, 900), (800, 1100)):
        page.set_viewport_size({"width": w, "height": h})
        page.wait_for_timeout(500)
        page.evaluate("() => window.scrollTo(0, 0)")
        for full in (False, True):
            path = tmp_path / f"now-{ops.network}-{w}x{h}{'-full' if full else ''}.png"
            page.screenshot(path=str(path), full_page=full)
            assert path.stat().st_size > 10_000
    assert (
        page.locator(f"#now-schematic g[data-tank='{names[0]}']").get_attribute("data-state")
        != "normal"
    )
    # and back to the light SVG
    page.click(f"{box} .tl-toggle")
    page.wait_for_selector(f"{box} svg.timeline", state="visible")
    assert page.locator(f"{box} .tl-plotly").count() == 0


def test_plan_form_follows_the_header_network(new_tab: Any, ops: OpsServer) -> None:
    """The page (and its plan form) shows the network chosen in the header, the service's
    default (astlingen) when none is; when the operations loop runs another one (theta), the page
    says so and switches to it on a click. A plan made in the form, or posted to the API, shows
    without a reload."""
    tab = new_tab("write")
    page = tab.open("#/now?poll=500")
    page.wait_for_selector("#plan-form")
    shown = {g.get_attribute("data-tank") for g in page.locator("#now-schematic g.sch-tank").all()}
    default = ops.srv.get("/api/v1/network").json()
    assert shown == {t["name"] for t in default["tanks"]}
    assert page.get_attribute("#plan-form", "data-network") == default["name"]
    note = page.locator("#now-ops-note")
    if ops.network == default["name"]:
        assert note.count() == 0
    else:
        assert f"The operations loop runs network {ops.network}" in note.inner_text()
        page.click("#now-ops-switch")
        page.wait_for_selector(f"#plan-form[data-network='{ops.network}']")
        assert page.locator("#now-ops-note").count() == 0
        assert page.locator("#network-select").input_value() == ops.network
    names = [t["name"] for t in ops.tanks]
    fields = page.eval_on_selector_all("input[name^='volume-']", "els => els.map((e) => e.name)")
    assert fields == [f"volume-{n}" for n in names]
    page.evaluate("() => { window.__noReload = true; }")
    page.fill("input[name='time']", step_time(T0, 5).strftime("%Y-%m-%dT%H:%M"))
    page.click("#plan-submit")
    made = page.locator("#plan-made")
    made.wait_for()
    pid = made.get_attribute("data-plan-id")
    latest = ops.srv.get("/api/v1/plans/latest", params={"network": ops.network}).json()
    assert str(latest["id"]) == pid and latest["network"] == ops.network
    page.wait_for_selector(f"#plan-summary[data-plan-id='{pid}']", state="attached")
    # a plan from elsewhere (the API) arrives: the page follows by itself
    r = ops.srv.post(
        "/api/v1/plans",
        json={"network": ops.network, "controller": "mpc", "volumes": {n: 0 for n in names}},
    )
    assert r.status_code == 201, r.text
    new = r.json()["id"]
    page.wait_for_selector(f"#now-updated[data-plan-id='{new}']", state="attached")
    page.wait_for_selector(f"#plan-summary[data-plan-id='{new}']", state="attached")
    assert page.evaluate("() => window.__noReload") is True
