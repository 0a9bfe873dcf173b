"""Every format (CSV, JSON, PI-XML deterministic, PI-XML ensemble,
NetCDF station, NetCDF radar grid) uploaded over REST and taken in by scheduled folder
ingestion, and a plan made from each (a rain forecast's after its run-off job)."""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.config import IngestSource
from solver.formats import grid_file, station_file, writers
from tests.backend.conftest import INFLOWS, REF, Api, _tokens, make_settings
from tests.backend.test_pixml_api import DATA, MAPPING

V1 = "/api/v1"
GAUGES = ("RG1", "RG2", "RG3", "RG4")
TANKS = dict.fromkeys(("T1", "T2", "T3", "T4", "T5", "T6"), 100.0)


@dataclass(frozen=True)
class Fmt:
    name: str
    kind: str  # inflow | rain
    suffix: str
    media: str
    rest: bytes  # uploaded over REST
    ingested: bytes  # the same forecast, other bytes (else it is the stored one again)
    layout: str  # the stored forecast's meta.layout (or meta.format)


def _formats() -> list[Fmt]:
    rng = np.random.default_rng(16)
    mean = rng.uniform(0.05, 0.4, (36, 6))
    std = 0.1 * mean
    rain = np.zeros((36, 4))
    rain[:12] = rng.uniform(2, 8, (12, 4))
    x = y = np.linspace(-250, 10250, 22)  # 500 m cells over the model's map
    radar = rng.uniform(0, 5, (36, 22, 22))
    pi_det = (DATA / "pi_inflow_fews.xml").read_bytes()
    pi_ens = (DATA / "pi_rain_ensemble.xml").read_bytes()

    def nc_station(title: str) -> bytes:
        return station_file("rain", REF, 300, GAUGES, rain, attrs={"title": title})

    def nc_grid(title: str) -> bytes:
        return grid_file(REF, 300, x, y, radar, attrs={"title": title})

    csv = writers.inflow_csv(REF, 300, INFLOWS, mean, std)
    js = writers.inflow_json(REF, 300, INFLOWS, mean, std)
    return [
        Fmt("csv", "inflow", "csv", "text/csv", csv, csv + b"\n", "wide"),
        Fmt("json", "inflow", "json", "application/json", js, js + b" ", "json"),
        Fmt(
            "pi-det",
            "inflow",
            "xml",
            "application/xml",
            pi_det,
            pi_det + b"<!-- again -->\n",
            "pi-xml",
        ),
        Fmt(
            "pi-ens",
            "rain",
            "xml",
            "application/xml",
            pi_ens,
            pi_ens + b"<!-- again -->\n",
            "pi-xml",
        ),
        Fmt(
            "nc-station",
            "rain",
            "nc",
            "application/x-netcdf",
            nc_station("rest"),
            nc_station("ingested"),
            "netcdf-station",
        ),
        Fmt(
            "nc-grid",
            "rain",
            "nc",
            "application/x-netcdf",
            nc_grid("rest"),
            nc_grid("ingested"),
            "netcdf-grid",
        ),
    ]


FORMATS = _formats()


@pytest.fixture
def e2e(tmp_path: Path, sim_workdir: Path) -> Iterator[Api]:
    sources = []
    for f in FORMATS:
        (tmp_path / f.name).mkdir()
        sources.append(
            IngestSource(
                name=f.name,
                folder=tmp_path / f.name,
                glob=f"*.{f.suffix}",
                kind=f.kind,
                interval_s=0.5,
                mapping=MAPPING,
            )
        )
    settings = make_settings(tmp_path, workers=2, poll_s=0.2, ingest=sources, mapping=MAPPING)
    settings.workdir = sim_workdir
    with TestClient(create_app(settings)) as client:
        yield Api(client, *_tokens(client.app))


def _plan(api: Api, f: Fmt, forecast_id: int, job_id: int | None) -> dict[str, Any]:
    """The plan from a stored forecast (a rain forecast: once its run-off job is done)."""
    inflow_id = forecast_id
    if f.kind == "rain":
        assert job_id is not None, f.name
        job = api.wait(job_id)
        assert job["status"] == "done", (f.name, job)
        inflow_id = int(job["result_url"].rsplit("/", 1)[1])
    r = api.post(f"{V1}/plans", json={"forecast_id": forecast_id, "volumes": TANKS, "horizon": 12})
    assert r.status_code == 201, (f.name, r.text)
    plan = r.json()
    assert plan["forecast_id"] == inflow_id and set(plan["settings"]), f.name
    return plan


def _stored(api: Api, f: Fmt, forecast_id: int) -> dict[str, Any]:
    fc = api.get(f"{V1}/forecasts/{forecast_id}").json()
    assert fc["kind"] == f.kind, f.name
    assert f.layout in (fc["meta"].get("layout"), fc["meta"].get("format")), (f.name, fc["meta"])
    return fc


@pytest.mark.slow
def test_every_format_over_rest_and_ingestion_gives_a_plan(e2e: Api, tmp_path: Path) -> None:
    rest: dict[str, dict[str, Any]] = {}
    for f in FORMATS:
        r = e2e.post(
            f"{V1}/forecasts",
            files={"file": (f"{f.name}.{f.suffix}", f.rest, f.media)},
            params={"kind": f.kind},
        )
        assert r.status_code == (202 if f.kind == "rain" else 201), (f.name, r.text)
        rest[f.name] = r.json()
    for f in FORMATS:  # the scheduled sources pick these up within half a second
        (tmp_path / f.name / f"{f.name}.{f.suffix}").write_bytes(f.ingested)
    by: dict[str, dict[str, Any]] = {}
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(by) < len(FORMATS):
        items = e2e.get(f"{V1}/ingestions", params={"limit": 100}).json()["items"]
        by = {i["source"]: i for i in items}
        time.sleep(0.2)
    plans = {}
    for f in FORMATS:
        up = rest[f.name]
        _stored(e2e, f, up["id"])
        plans[f"{f.name} over REST"] = _plan(e2e, f, up["id"], up.get("job_id"))
        got = by[f.name]
        assert got["status"] == "ok" and got["forecast_id"] != up["id"], (f.name, got)
        fc = _stored(e2e, f, got["forecast_id"])
        assert fc["meta"]["ingest_source"] == f.name
        queued = re.search(r"run-off job (\d+) queued", got["detail"])
        job_id = int(queued.group(1)) if queued else None
        plans[f"{f.name} ingested"] = _plan(e2e, f, fc["id"], job_id)
    assert len(plans) == 2 * len(FORMATS) == len({p["id"] for p in plans.values()})
