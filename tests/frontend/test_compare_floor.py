"""The Compare page's "to floor" column: each run's total CSO less the event's floor, as
GET /api/v1/limits answers it."""

from __future__ import annotations

from typing import Any

from tests.frontend.conftest import Server, Tab


def test_compare_shows_each_runs_distance_to_the_floor(
    new_tab: Any, server: Server, two_runs: list[dict[str, Any]]
) -> None:
    ids = [r["id"] for r in two_runs]
    tab: Tab = new_tab(token="read")
    page = tab.open(f"#/compare?runs={ids[0]},{ids[1]}")
    page.wait_for_selector("#compare-floor-table", timeout=120_000)
    event = two_runs[0]["event"]
    floor = server.get("/api/v1/limits", params={"event": event}).json()["floor"]
    cells = page.locator("#compare-floor-table td[data-col='to-floor']").all_inner_texts()
    totals = [server.get(f"/api/v1/runs/{i}").json()["kpis"]["total"] for i in ids]
    assert len(cells) == 2
    for cell, total in zip(cells, totals, strict=True):
        assert abs(float(cell.replace(",", "")) - (total - floor)) <= 0.5, (cell, total, floor)
