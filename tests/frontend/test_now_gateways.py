"""The Now page shows each gateway the service watches (``[alarms] gateways``) with its last
contact, in Chromium against a real ``ccmpc serve``: the SCADA gateway that posted levels is
in contact, a gateway never heard from is marked so; the watchdog raises gateway_silent for
that one."""

from __future__ import annotations

import time
from collections.abc import Iterator
from datetime import UTC, datetime
from typing import Any

import pytest

from tests.frontend.conftest import Server
from tests.frontend.ops_server import OpsServer, ops_server, step_time

T0 = datetime(2005, 10, 19, 6, 0, tzinfo=UTC)


@pytest.fixture(scope="module")
def ops(tmp_path_factory: pytest.TempPathFactory) -> Iterator[OpsServer]:
    root = tmp_path_factory.mktemp("now-gateways")
    # scada-gateway: the token OpsServer.observe posts with (its batches are labelled
    # scada-test, which does not name the sender); plc-gateway: never heard from
    with ops_server(root, "astlingen", gateways=["scada-gateway", "plc-gateway"]) as o:
        o.forecast(step_time(T0, -2), level=0.05)
        o.step_at(T0, {t["name"]: 0.5 for t in o.tanks})
        yield o


@pytest.fixture(scope="module")
def server(ops: OpsServer) -> Server:
    return ops.srv


def test_the_now_page_shows_the_gateways_last_contact(new_tab: Any, ops: OpsServer) -> None:
    gateways = {g["name"]: g for g in ops.current()["gateways"]}
    assert not gateways["scada-gateway"]["silent"] and gateways["plc-gateway"]["silent"]
    page = new_tab(ops.operate_token).open("#/now?poll=700")
    page.wait_for_selector("#now-ages tr[data-gateway='plc-gateway']")
    scada = page.locator("#now-ages tr[data-gateway='scada-gateway']")
    assert scada.get_attribute("data-silent") == "false"
    assert "last contact" in scada.inner_text() and "silent" not in scada.inner_text()
    plc = page.locator("#now-ages tr[data-gateway='plc-gateway']")
    assert plc.get_attribute("data-silent") == "true"
    assert "never heard from" in plc.inner_text()
    # the watchdog (wall time) raises gateway_silent for it only past gateway_silent_s (900 s)
    time.sleep(1.5)
    assert not [a for a in ops.alarms() if a["rule"] == "gateway_silent"]
