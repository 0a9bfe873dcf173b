"""Each new control step reaches the Now page through the event stream (GET
/api/v1/operations/events), not through its polling, against a real ``ccmpc serve`` with the
operations loop on a replay clock; and the stream asks for the read permission of
/operations/current: a read token or a person's session, nothing less."""

from __future__ import annotations

import json
import subprocess
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.frontend.conftest import Server, ccmpc_command
from tests.frontend.ops_server import OpsServer, ops_server, step_time

T0 = datetime(2005, 10, 19, 6, 0, tzinfo=UTC)
EVENTS = "/api/v1/operations/events"
PASSWORD = "a long enough password"


@pytest.fixture(scope="module")
def ops(tmp_path_factory: pytest.TempPathFactory) -> Iterator[OpsServer]:
    root = tmp_path_factory.mktemp("now-events")
    with ops_server(root, "astlingen") as o:
        o.forecast(step_time(T0, -2), level=0.05)
        o.step_at(T0, {t["name"]: 0.5 for t in o.tanks})
        added = subprocess.run(
            [*ccmpc_command(), "user", "add", "vera", "--role", "read", "--password-stdin"]
            + ["--db", str(root / "ccmpc.db")],
            input=PASSWORD + "\n",
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert added.returncode == 0, added.stderr
        yield o


@pytest.fixture(scope="module")
def server(ops: OpsServer) -> Server:
    """new_tab's server: the operations one."""
    return ops.srv


def first_event(client: httpx.Client, **kw: Any) -> tuple[int, dict[str, Any] | None, str]:
    """The stream's status, its first step event (None if refused) and its media type."""
    with client.stream("GET", EVENTS, params={"network": "astlingen"}, **kw) as r:
        if r.status_code != 200:
            r.read()
            return r.status_code, None, r.headers.get("content-type", "")
        kind = ""
        for line in r.iter_lines():
            if line.startswith("event:"):
                kind = line[6:].strip()
            if line.startswith("data:") and kind == "step":
                return 200, json.loads(line[5:]), r.headers["content-type"]
    raise AssertionError("the stream ended without a step event")


def test_a_new_step_reaches_the_page_through_the_event_stream(new_tab: Any, ops: OpsServer):
    tab = new_tab("read")
    # polling every 10 minutes: within this test only the stream can bring the step
    page = tab.open("#/now?poll=600000")
    page.wait_for_selector("#now-updated[data-stream='open']", state="attached")
    shown = ops.current()["step_id"]
    page.wait_for_selector(f"#now-updated[data-step-id='{shown}']", state="attached")
    renders = int(page.get_attribute("#now-updated", "data-renders") or "0")
    cur = ops.step_at(step_time(T0, 1), {t["name"]: 0.6 for t in ops.tanks})
    assert cur["step_id"] != shown
    # the event's settings are on the page at once, marked as pushed ...
    page.wait_for_selector(
        f"#now-updated[data-pushed='{cur['step_id']}']", state="attached", timeout=5_000
    )
    shown_settings = {
        row.get_attribute("data-outlet"): float(
            row.locator("td.num").inner_text().replace("%", "").replace(",", "")
        )
        for row in page.locator("#ops-settings tbody tr").all()
    }
    assert shown_settings == {
        o: pytest.approx(100 * v, abs=0.051) for o, v in cur["settings"].items()
    }
    # ... and the refresh they start brings the rest of the picture
    page.wait_for_function(
        f"() => Number(document.querySelector('#now-updated').dataset.renders) > {renders}",
        timeout=10_000,
    )
    page.wait_for_selector(
        f"#now-updated[data-step-id='{cur['step_id']}']", state="attached", timeout=10_000
    )
    assert "event stream" in page.locator("#now-updated").inner_text()
    fills = {
        g.get_attribute("data-tank"): float(g.get_attribute("data-fill"))
        for g in page.locator("#now-schematic g.sch-tank").all()
    }
    assert all(v == pytest.approx(60.0, abs=0.05) for v in fills.values()), fills


def test_the_event_stream_needs_the_read_permission(ops: OpsServer, tmp_path: Path) -> None:
    srv = ops.srv
    newest = ops.current()
    with httpx.Client(base_url=srv.base, timeout=30) as c:
        status, _, _ = first_event(c)
        assert status == 401  # no token, no session
        status, _, _ = first_event(c, headers=srv.headers("ccmpc_not-a-token"))
        assert status == 401
        status, _, _ = first_event(c, headers=srv.headers(ops.observe_token))
        assert status == 403  # observe has no read
        status, event, media = first_event(c, headers=srv.headers(srv.read_token))
        assert status == 200 and media.startswith("text/event-stream")
        assert event is not None and event["step_id"] == newest["step_id"]
        assert event["time"] == newest["time"] and event["settings"] == newest["settings"]
    # a person's session (the cookie a browser sends by itself) reads it too
    with httpx.Client(base_url=srv.base, timeout=30) as c:
        r = c.post("/api/v1/auth/login", json={"name": "vera", "password": PASSWORD})
        assert r.status_code == 200, r.text
        status, event, _ = first_event(c)
        assert status == 200 and event is not None
        assert event["step_id"] == newest["step_id"]
        # ... but not from another site
        status, _, _ = first_event(c, headers={"Sec-Fetch-Site": "cross-site"})
        assert status == 403
