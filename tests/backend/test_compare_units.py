"""GET /compare on a network whose description says ``display_units = "us"``: the Markdown in
ft3 (the titles say so), JSON and CSV in SI as stored; an SI network's Markdown in m3."""

from __future__ import annotations

from collections.abc import Iterator
from importlib import resources
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from solver.swmm import UNITS
from storage import repository as repo
from tests.backend.conftest import Api, _tokens, make_settings

V1 = "/api/v1"
FT3 = UNITS["ft3"][1]


@pytest.fixture
def api(tmp_path: Path) -> Iterator[Api]:
    text = (resources.files("solver.network.shipped") / "theta.toml").read_text(encoding="utf-8")
    us = tmp_path / "thetaus.toml"
    us.write_text(text.replace('name = "theta"', 'name = "thetaus"\ndisplay_units = "us"', 1))
    app = create_app(make_settings(tmp_path, networks=["theta", str(us)]), start_jobs=False)
    with TestClient(app) as client:
        yield Api(client, *_tokens(app))


def _run(api: Api, network: str, cso: float) -> int:
    with api.app.state.sessions.begin() as s:
        run = repo.create_run(
            s, kind="run", controller="static", params={}, event="model", network=network
        )
        run.status = "running"
        kpis = {"cso": {"P1": cso, "P2": 0.0}, "river": 0.0, "creek": 0.0, "total": cso}
        repo.save_result(s, run, kpis=kpis | {"wwtp": 2 * cso}, timings={}, traces={})
        return int(run.id)


def test_compare_markdown_in_the_display_units_json_and_csv_in_si(api: Api) -> None:
    us = _run(api, "thetaus", 10_000 * FT3)  # 283.17 m3
    si = _run(api, "theta", 10_000 * FT3)
    md = api.get(f"{V1}/compare", params={"runs": str(us), "format": "md"}).text
    assert "(ft3)" in md and "(m3)" not in md and "10,000" in md, md
    csv = api.get(f"{V1}/compare", params={"runs": str(us), "format": "csv"}).text
    row = next(line for line in csv.splitlines() if line.startswith("cso,P1,"))
    assert float(row.split(",")[2]) == pytest.approx(10_000 * FT3)
    body = api.get(f"{V1}/compare", params={"runs": str(us)}).json()
    [p1] = [r for r in body["tables"]["cso"]["rows"] if r["label"] == "P1"]
    assert p1["values"][0] == pytest.approx(10_000 * FT3)
    md_si = api.get(f"{V1}/compare", params={"runs": str(si), "format": "md"}).text
    assert "(m3)" in md_si and "ft3" not in md_si and "283" in md_si, md_si
