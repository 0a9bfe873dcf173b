"""The Now page on a service without live operations (the dashboard's default server): it says
there is no control step, still draws the network's schematic (no levels yet) and keeps the
latest plan (the form that makes one needs the write scope)."""

from __future__ import annotations

from typing import Any

from tests.frontend.conftest import Server


def test_now_without_operations(new_tab: Any, server: Server) -> None:
    tab = new_tab("read")
    page = tab.open("#/now")
    page.wait_for_selector("#ops-none")
    assert "No control step yet" in page.locator("#ops-none").inner_text()
    # which safe rule, by its real name and settings (issue 27: always "base case")
    rule = server.get("/api/v1/operations/current").json()["safe_rule"]
    assert rule["title"].startswith("base case: V2 = 0.2366")  # astlingen's, unchanged
    assert f"The safe rule ({rule['title']}) is shown." in page.locator("#ops-none").inner_text()
    assert f"safe rule: {rule['title']}" in page.locator("#ops-safe-rule").inner_text()
    tanks = server.get("/api/v1/network").json()["tanks"]
    groups = page.locator("#now-schematic g.sch-tank")
    assert groups.count() == len(tanks)
    assert {g.get_attribute("data-source") for g in groups.all()} <= {"none", "observed"}
    assert page.locator("#now-headline [data-kind='no-plan']").count() == 1
    # the safe rule is what is in force, per outlet
    assert page.locator("#ops-settings tbody tr").count() == len(
        server.get("/api/v1/operations/current").json()["settings"]
    )
    # a read token: the plan form is replaced by what it would need
    page.wait_for_selector("#plan-read-only")
    assert page.locator("#plan-form").count() == 0
    assert page.locator("#now-alarms button.ack").count() == 0
