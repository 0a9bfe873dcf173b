"""NetCDF-CF over REST: a station rain file -> run-off job (from the empty model, then warmed up
by observed rain) -> inflow forecast -> plan; an inflow file -> plan; a radar grid reduced to
Astlingen's gauges; bad files rejected with their problems and nothing stored."""

from __future__ import annotations

import time
from datetime import timedelta
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.config import IngestSource, PlanTrigger
from solver.formats import grid_file, station_file
from tests.backend.conftest import INFLOWS, REF, Api, _tokens, iso, make_settings

V1 = "/api/v1"
GAUGES = ("RG1", "RG2", "RG3", "RG4")
TANKS = dict.fromkeys(("T1", "T2", "T3", "T4", "T5", "T6"), 0.0)
NC = "application/x-netcdf"


def _rain(title: str) -> bytes:
    r = np.zeros((48, 4))
    r[12:24] = 8.0
    return station_file(
        "rain", REF, 300, GAUGES, r, attrs={"title": title}, forecast_reference_time=REF
    )


def _upload(api: Api, data: bytes, kind: str, name: str = "f.nc", media: str = NC) -> dict:
    r = api.post(f"{V1}/forecasts", files={"file": (name, data, media)}, params={"kind": kind})
    assert r.status_code == (202 if kind == "rain" else 201), r.text  # rain: a job queued
    return r.json()


def _inflow_of(api: Api, up: dict) -> dict:
    job = api.wait(up["job_id"])
    assert job["status"] == "done", job
    return api.get(f"{V1}/forecasts/{int(job['result_url'].rsplit('/', 1)[1])}").json()


def _total(api: Api, fc: dict) -> float:
    series = api.get(f"{V1}/forecasts/{fc['id']}/data").json()["series"]
    return float(sum(np.sum(series[w]["mean"]) for w in INFLOWS)) * 300.0


@pytest.mark.slow
def test_netcdf_rain_runoff_from_empty_and_warm_state_and_plan(live_api: Api) -> None:
    empty_up = _upload(live_api, _rain("first issue"), "rain", media="application/octet-stream")
    rain = live_api.get(f"{V1}/forecasts/{empty_up['id']}").json()
    assert rain["meta"]["format"] == "netcdf-cf" and rain["meta"]["layout"] == "netcdf-station"
    assert live_api.get(f"{V1}/forecasts/{empty_up['id']}/raw").content.startswith(b"CDF")
    empty = _inflow_of(live_api, empty_up)
    assert empty["meta"]["initial_state"] == "empty"
    # 4 h of 6 mm/h observed at every gauge, ending 2 h before the issue time
    obs = [
        {
            "time": iso(REF - timedelta(hours=6), 5 * k),
            "sensor": g,
            "quantity": "rain",
            "value": 6.0,
            "unit": "mm/h",
        }
        for k in range(48)
        for g in GAUGES
    ]
    r = live_api.post(f"{V1}/observations", json={"observations": obs})
    assert r.status_code == 200 and r.json()["stored"] == 192, r.text
    warm_up = _upload(live_api, _rain("second issue, same rain"), "rain", name="nowcast.nc")
    warm = _inflow_of(live_api, warm_up)
    assert warm["meta"]["initial_state"] == "warm-up from observed rain 24 h"
    assert warm["meta"]["warmup"]["coverage"] == {g: 4 / 24 for g in GAUGES}
    assert warm["meta"]["warmup"]["depth_mm"] == {g: pytest.approx(24.0) for g in GAUGES}
    assert _total(live_api, warm) > 1.02 * _total(live_api, empty)
    plan = live_api.post(f"{V1}/plans", json={"forecast_id": warm_up["id"], "volumes": TANKS})
    assert plan.status_code == 201 and plan.json()["forecast_id"] == warm["id"], plan.text


@pytest.mark.slow
def test_netcdf_inflow_upload_and_plan(live_api: Api) -> None:
    mean = np.random.default_rng(3).uniform(0.01, 0.3, (48, 6))
    up = _upload(live_api, station_file("inflow", REF, 300, INFLOWS, mean, 0.1 * mean), "inflow")
    data = live_api.get(f"{V1}/forecasts/{up['id']}/data").json()["series"]
    assert np.allclose(data["w3"]["mean"], mean[:, 2]) and np.allclose(
        data["w3"]["std"], 0.1 * mean[:, 2]
    )
    plan = live_api.post(f"{V1}/plans", json={"forecast_id": up["id"], "volumes": TANKS})
    assert plan.status_code == 201 and plan.json()["forecast_id"] == up["id"], plan.text


def test_a_radar_grid_is_reduced_to_the_gauges_over_rest(api: Api) -> None:
    x = y = np.linspace(-250, 10250, 22)  # 500 m cells over the model's map
    r = np.random.default_rng(4).uniform(0, 5, (24, 22, 22))
    up = _upload(api, grid_file(REF, 300, x, y, r), "rain", name="radar.nc")
    fc = api.get(f"{V1}/forecasts/{up['id']}").json()
    meta = fc["meta"]
    assert meta["layout"] == "netcdf-grid" and set(meta["weights"]) == set(GAUGES)
    series = api.get(f"{V1}/forecasts/{up['id']}/data").json()["series"]
    for g in GAUGES:
        expected = sum(w * r[:, j, i] for j, i, w in meta["weights"][g])
        assert np.allclose(series[g]["mean"], expected)


def test_bad_netcdf_files_are_rejected_with_their_problems(api: Api) -> None:
    bad = np.ones((6, 4))
    bad[3, 1] = np.nan
    r = api.post(
        f"{V1}/forecasts",
        files={"file": ("b.nc", station_file("rain", REF, 300, GAUGES, bad), NC)},
        params={"kind": "rain"},
    )
    assert r.status_code == 422, r.text
    text = r.text
    assert "missing value in 'rain' at time index 3, point index 1" in text
    assert "6 time steps; at least 24 are needed" in text  # every problem, not just the first
    r = api.post(
        f"{V1}/forecasts",
        files={"file": ("x.nc", b"CDF\x01garbage", NC)},
        params={"kind": "inflow"},
    )
    assert r.status_code == 422 and "cannot be read" in r.text
    assert api.count("forecasts") == 0 and api.count("runs") == 0


def test_scheduled_ingestion_of_netcdf_files(tmp_path: Path) -> None:
    inbox = tmp_path / "inbox"
    inbox.mkdir()
    sources = [
        IngestSource(
            name="nc-inflow",
            folder=inbox,
            glob="inflow*.nc",
            interval_s=0.3,
            plan=PlanTrigger(controller="mpc", horizon=12),
        ),
        IngestSource(name="nc-rain", folder=inbox, glob="rain*.nc", interval_s=0.3, kind="rain"),
    ]
    app = create_app(make_settings(tmp_path, workers=0, ingest=sources))
    with TestClient(app) as client:
        api = Api(client, *_tokens(app))
        mean = np.random.default_rng(5).uniform(0.01, 0.3, (30, 6))
        (inbox / "inflow-0600.nc").write_bytes(station_file("inflow", REF, 300, INFLOWS, mean))
        (inbox / "rain-0600.nc").write_bytes(_rain("ingested"))
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline:
            items = api.get(f"{V1}/ingestions").json()["items"]
            if len(items) >= 2:
                break
            time.sleep(0.1)
        by = {i["source"]: i for i in items}
        assert by["nc-inflow"]["status"] == "ok" and by["nc-inflow"]["plan_id"], by
        assert by["nc-rain"]["status"] == "ok" and "run-off job" in by["nc-rain"]["detail"], by
        fc = api.get(f"{V1}/forecasts/{by['nc-inflow']['forecast_id']}").json()
        assert fc["media_type"] == NC and fc["meta"]["format"] == "netcdf-cf"
