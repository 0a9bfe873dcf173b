"""Display units on the dashboard: a service serving theta (SI) and a copy of it whose
description says ``display_units = "us"``. The US network's Now page shows its tank volumes in
ft3 (the factor of solver/swmm/units.py, as GET /networks/{name} sends it) with ft3 and cfs
labels, and sends what the operator types in ft3 back in m3; theta stays in m3."""

from __future__ import annotations

from collections.abc import Iterator
from importlib import resources
from pathlib import Path
from typing import Any

import pytest

from solver.swmm.units import UNITS
from tests.frontend.conftest import Server, dashboard_server

FT3 = UNITS["ft3"][1]  # m3 per ft3
MAX_M3 = 2000.0  # theta's P1 and P2 (FUNCTIONAL, area 1000, depth 2)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """``ccmpc serve`` with theta (the default) and ``thetaus``: theta displayed in US units."""
    root = tmp_path_factory.mktemp("display-units")
    text = (resources.files("solver.network.shipped") / "theta.toml").read_text(encoding="utf-8")
    us = Path(root / "thetaus.toml")
    us.write_text(
        text.replace('name = "theta"', 'name = "thetaus"\ndisplay_units = "us"', 1),
        encoding="utf-8",
    )
    config = root / "ccmpc.toml"
    config.write_text(f'networks = ["theta", {str(us)!r}]\n', encoding="utf-8")
    with dashboard_server(root, "dashboard", ("--config", str(config))) as (srv, _):
        yield srv


def maxima(page: Any) -> str:
    return str(page.locator("fieldset", has_text="Present tank volumes").inner_text())


def axis(page: Any) -> dict[str, Any]:
    """The Now page's timeline of P1 (light SVG): its value axis's title, top tick label and
    the maximum it draws (display units)."""
    page.wait_for_selector("#chart-now-P1 svg.timeline", state="attached")
    return dict(
        page.eval_on_selector(
            "#chart-now-P1",
            """(d) => ({ title: d.querySelector('.tl-ytitle').textContent,
                         top: [...d.querySelectorAll('.tl-yaxis text')].pop().textContent,
                         max: d.series.maxVolume })""",
        )
    )


def test_us_network_shows_ft3_and_sends_m3_and_si_stays_m3(new_tab: Any, server: Server) -> None:
    net = server.get("/api/v1/networks/thetaus").json()
    assert net["display"]["volume"] == {"unit": "ft3", "per_unit": pytest.approx(FT3)}
    tab = new_tab()
    page = tab.open("#/now")
    page.wait_for_selector("input[name='volume-P1']")
    si = maxima(page)
    assert "m³, max 2,000" in si and "ft³" not in si, si
    assert "volume (m³)" in str(page.locator("#now-tank-table thead").text_content())
    assert axis(page) == {"title": "m³", "top": "2,000", "max": pytest.approx(MAX_M3)}

    page.locator("#network-select").select_option("thetaus")
    page.wait_for_function(
        "() => (document.querySelector('#plan-form') || {}).dataset?.network === 'thetaus'"
    )
    shown = f"{round(MAX_M3 / FT3):,}"  # 70,629
    us = maxima(page)
    assert f"ft³, max {shown}" in us and "m³" not in us, us
    assert page.locator("input[name='volume-P1']").get_attribute("max") == str(MAX_M3 / FT3)
    table = str(page.locator("#now-tank-table thead").text_content())
    assert "volume (ft³)" in table and "trend (ft³/h)" in table, table
    assert f"max {shown} ft³" in str(page.locator("#now-map").text_content())
    # the timeline's value axis: ft³, ticks in thousands (0, 20k, 40k, 60k), the maximum in ft³
    page.wait_for_function(
        "() => document.querySelector('#chart-now-P1 .tl-ytitle').textContent === 'ft³'"
    )
    assert axis(page) == {"title": "ft³", "top": "60k", "max": pytest.approx(MAX_M3 / FT3)}

    # what the operator types in ft3 is sent in m3
    field = page.locator("input[name='volume-P1']")
    field.fill("10000")
    with page.expect_request(lambda r: r.url.endswith("/plans") and r.method == "POST") as req:
        page.locator("#plan-submit").click()
    body = req.value.post_data_json
    assert body["volumes"]["P1"] == pytest.approx(10000 * FT3)  # 283.17 m3

    # the runs page: the forecast offset b in cfs
    page = tab.open("#/runs")
    unit = page.locator("#run-offset").locator("xpath=..").inner_text()
    assert "cfs" in unit and "m³/s" not in unit, unit
