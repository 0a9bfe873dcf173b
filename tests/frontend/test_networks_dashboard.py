"""The dashboard on a service serving two networks (astlingen and theta): the header's network
selector lists GET /networks' names, the header names the chosen network, and the Now page
shows its tanks."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from tests.frontend.conftest import Server, dashboard_server


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """``ccmpc serve`` with ``networks = ["astlingen", "theta"]`` (astlingen the default)."""
    root = tmp_path_factory.mktemp("two-networks")
    config = root / "ccmpc.toml"
    config.write_text('networks = ["astlingen", "theta"]\n', encoding="utf-8")
    with dashboard_server(root, "dashboard", ("--config", str(config))) as (srv, _):
        yield srv


def tank_fields(page: Any) -> list[str]:
    page.wait_for_selector("input[name^='volume-']")
    return page.eval_on_selector_all(
        "input[name^='volume-']", "els => els.map((e) => e.name.slice('volume-'.length))"
    )


def test_choosing_theta_shows_its_tanks_on_the_now_page(new_tab: Any, server: Server) -> None:
    names = [n["name"] for n in server.get("/api/v1/networks").json()]
    assert names == ["astlingen", "theta"]
    tab = new_tab()
    page = tab.open("#/now")
    assert tank_fields(page) == ["T1", "T2", "T3", "T4", "T5", "T6"]  # the default network
    brand = page.locator(".brand")
    page.wait_for_function("() => document.getElementById('brand-network').textContent")
    assert brand.inner_text().split() == ["astlingen", "CC-MPC"]  # the header names the network
    select = page.locator("#network-select")
    select.wait_for(state="visible")
    options = select.locator("option").evaluate_all("els => els.map((e) => e.value)")
    assert options == names and select.input_value() == "astlingen"
    select.select_option("theta")
    page.wait_for_function(
        "() => !document.querySelector(\"input[name='volume-T1']\")"
        " && !!document.querySelector(\"input[name='volume-P1']\")"
    )
    assert tank_fields(page) == ["P1", "P2"]
    assert brand.inner_text().split() == ["theta", "CC-MPC"]
    maxima = page.locator("fieldset", has_text="Present tank volumes").inner_text()
    assert "max 2,000" in maxima or "max 2000" in maxima, maxima
    # the choice holds when the page is opened again in this tab
    page.reload()
    assert tank_fields(page) == ["P1", "P2"]
    assert page.locator("#network-select").input_value() == "theta"
    tab.shot("now-theta")
    assert tab.errors == []
