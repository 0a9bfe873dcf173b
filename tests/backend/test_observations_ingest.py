"""Observation batches from a watched folder (``kind = "observations"``), and ingest sources of
another served network than the default one."""

from __future__ import annotations

import time
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError

from backend.app import create_app
from backend.config import IngestSource, PlanTrigger
from solver.formats import inflow_csv
from tests.backend.conftest import Api, _tokens, make_settings

V1 = "/api/v1"


def _api(settings) -> Iterator[Api]:
    app = create_app(settings)
    with TestClient(app) as client:
        yield Api(client, *_tokens(app))


def _wait(api: Api, n: int, timeout: float = 15.0, **params: str) -> list[dict]:
    deadline = time.monotonic() + timeout
    items: list[dict] = []
    while time.monotonic() < deadline:
        items = api.get(f"{V1}/ingestions", params=params).json()["items"]
        if len(items) >= n:
            return items
        time.sleep(0.1)
    raise AssertionError(f"expected {n} ingestion outcomes, got {items}")


LEVELS = (
    b"time,sensor,quantity,value,unit\n"
    b"2005-10-19T06:05:00Z,T1,depth,120,cm\n"
    b"2005-10-19T06:00:00Z,T1,depth,1.1,m\n"
    b"2005-10-19T06:00:00Z,V2,flow,40,l/s\n"
)


def test_a_folder_of_observation_batches(tmp_path: Path) -> None:
    inbox = tmp_path / "levels"
    inbox.mkdir()
    src = IngestSource(
        name="scada", folder=inbox, glob="*.csv", interval_s=0.3, kind="observations"
    )
    for api in _api(make_settings(tmp_path, workers=0, ingest=[src])):
        (inbox / "a.csv").write_bytes(LEVELS)
        first = _wait(api, 1)[0]
        assert first["status"] == "ok" and first["forecast_id"] is None
        assert first["detail"] == "observations of astlingen: 3 stored, 0 unchanged, 0 revised"
        listed = api.get(f"{V1}/observations", params={"sensor": "T1"}).json()
        assert [i["value"] for i in listed["items"]] == [pytest.approx(1.2), 1.1]
        assert {i["source"] for i in listed["items"]} == {"scada"}
        # the same rows in another file: nothing new; a revision; a bad batch: nothing stored
        (inbox / "b.csv").write_bytes(LEVELS)
        assert _wait(api, 1, status="unchanged")[0]["detail"].endswith(
            "0 stored, 3 unchanged, 0 revised"
        )
        (inbox / "c.csv").write_bytes(LEVELS.replace(b",1.1,m", b",1.0,m"))
        revised = _wait(api, 3)[0]
        assert revised["status"] == "ok" and revised["detail"].endswith("1 revised")
        (inbox / "d.csv").write_bytes(
            b"time,sensor,quantity,value,unit\n"
            b"2005-10-19T06:10:00Z,T1,depth,1.3,m\n"
            b"2005-10-19T06:10:00Z,T7,depth,1.3,m\n"
            b"2005-10-19T06:10:00Z,T2,depth,-1,m\n"
        )
        bad = _wait(api, 1, status="rejected")[0]
        assert Path(bad["location"]).name == "d.csv"
        assert [(p["row"], p["column"]) for p in bad["problems"]] == [(3, "sensor"), (4, "value")]
        assert api.get(f"{V1}/observations").json()["total"] == 3
        time.sleep(0.8)  # files stored or unchanged are not read again (a rejected one is)
        count = {
            st: api.get(f"{V1}/ingestions", params={"status": st}).json()["total"]
            for st in ("ok", "unchanged")
        }
        assert count == {"ok": 2, "unchanged": 1}
        assert api.get(f"{V1}/observations").json()["total"] == 3


def test_sources_of_another_served_network(tmp_path: Path) -> None:
    levels, fcs = tmp_path / "levels", tmp_path / "forecasts"
    levels.mkdir()
    fcs.mkdir()
    sources = [
        IngestSource(
            name="theta-levels", folder=levels, interval_s=0.3, kind="observations", network="theta"
        ),
        IngestSource(name="theta-forecasts", folder=fcs, interval_s=0.3, network="theta"),
    ]
    settings = make_settings(tmp_path, workers=0, ingest=sources, networks=["astlingen", "theta"])
    # the files are in place before the scheduler starts: a pass never sees one half-written
    (levels / "p.csv").write_bytes(
        b"time,sensor,quantity,value,unit\n2005-10-19T06:00:00Z,P1,depth,0.5,m\n"
    )
    mean = np.full((12, 2), 0.3)
    ref = datetime(2005, 10, 19, 6, tzinfo=UTC)
    (fcs / "f.csv").write_bytes(inflow_csv(ref, 300.0, ("w1", "w2"), mean, 0.1 * mean))
    for api in _api(settings):
        _wait(api, 2)
        by_source = {i["source"]: i for i in api.get(f"{V1}/ingestions").json()["items"]}
        assert by_source["theta-levels"]["status"] == "ok", by_source
        assert by_source["theta-levels"]["detail"].startswith("observations of theta: 1 stored")
        assert by_source["theta-forecasts"]["status"] == "ok", by_source
        fc = api.get(f"{V1}/forecasts/{by_source['theta-forecasts']['forecast_id']}").json()
        assert fc["network"] == "theta" and fc["inflows"] == ["w1", "w2"]
        assert api.get(f"{V1}/observations", params={"network": "theta"}).json()["total"] == 1
        assert api.get(f"{V1}/observations", params={"network": "astlingen"}).json()["total"] == 0


def test_a_source_naming_a_network_not_served_stops_the_start(tmp_path: Path) -> None:
    src = IngestSource(name="x", folder=tmp_path, kind="observations", network="theta")
    app = create_app(make_settings(tmp_path, workers=0, ingest=[src]))
    match = "ingest source 'x': unknown network 'theta'"
    with pytest.raises(ValueError, match=match), TestClient(app):
        pass


def test_observation_sources_make_no_plan() -> None:
    with pytest.raises(ValidationError, match="observations make no plan"):
        IngestSource(name="x", folder=Path("."), kind="observations", plan=PlanTrigger())
    with pytest.raises(ValidationError):
        IngestSource(name="x", folder=Path("."), kind="levels")


def test_ingest_once_reads_an_observation_batch_from_the_command_line(tmp_path: Path) -> None:
    import subprocess
    import sys

    batch = tmp_path / "levels.csv"
    batch.write_bytes(LEVELS)
    db = str(tmp_path / "cli.db")
    cmd = [
        sys.executable,
        "-m",
        "backend.cli",
        "ingest",
        "--once",
        str(batch),
        "--kind",
        "observations",
        "--db",
        db,
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("ok") and "3 stored, 0 unchanged" in r.stdout
    again = subprocess.run(
        cmd, capture_output=True, text=True, timeout=120, check=False, cwd=tmp_path
    )
    assert again.returncode == 0 and again.stdout.startswith("unchanged"), again.stdout


def test_an_ingested_batch_is_bounded_by_the_service_clock(tmp_path: Path) -> None:
    """On a replay clock at 2005-10-19T06:00: a file with a row 301 s ahead is rejected whole,
    naming the row and column; before the clock is set, the wall clock bounds (2005 passes)."""
    inbox = tmp_path / "levels"
    inbox.mkdir()
    src = IngestSource(name="scada", folder=inbox, interval_s=60, kind="observations")
    settings = make_settings(
        tmp_path, ingest=[src], operations={"enabled": False, "clock": "replay"}
    )
    app = create_app(settings, start_jobs=False)
    with TestClient(app):
        ingestor = app.state.ingestor
        app.state.clock.set(datetime(2005, 10, 19, 6, 0, tzinfo=UTC), 1e-9)
        (inbox / "a.csv").write_bytes(
            LEVELS + b"2005-10-19T06:05:01Z,T2,depth,1.0,m\n"  # line 5: 301 s ahead
        )
        [out] = ingestor.run_source("scada")
        assert out.status == "rejected"
        assert [(p["row"], p["column"]) for p in out.problems] == [(5, "time")]
        assert "max_future_s = 300 s ahead" in out.problems[0]["msg"]
        (inbox / "a.csv").write_bytes(LEVELS)  # up to 06:05:00: within 300 s
        [out] = ingestor.run_source("scada")
        assert out.status == "ok", out.detail
