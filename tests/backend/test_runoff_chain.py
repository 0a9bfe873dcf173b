"""The chain of run-off states (backend/runoff/chain.py): each rain-to-inflow conversion saves
SWMM's state at the next expected issue time; the next starts from it (plus a warm-up of the
rain since), and says so in the stored forecast's meta."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session, sessionmaker

from backend.app import create_app
from backend.config import IngestSource, Settings
from backend.config.runoff import RunoffOverride
from backend.runoff import chain as runoff_chain
from backend.runoff.state import initial_state
from solver.formats import station_file
from solver.network import load_network
from solver.plant import RainForecast, rain_to_inflow
from storage.db import make_engine, session_factory, sqlite_url, upgrade
from storage.repository import observations as obs_repo
from tests.backend.conftest import INFLOWS, REF, Api, _tokens, make_settings
from tests.backend.test_runoff_state import Ob

V1 = "/api/v1"
GAUGES = ("RG1", "RG2", "RG3", "RG4")


def _params(tmp_path: Path, **kw: object) -> dict[str, object]:
    return {
        "chain": True,
        "state_dir": str(tmp_path / "states"),
        "state_max_age_s": 6 * 3600.0,
        **kw,
    }


def _state(folder: Path, name: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_bytes(b"swmm state")
    return folder / name


def test_the_newest_state_at_or_before_the_issue_time_is_taken(tmp_path: Path) -> None:
    store = runoff_chain.network_dir(tmp_path / "states", "astlingen")
    _state(store, "20051019T010000Z_rain3.hsf")
    _state(store, "20051019T020000Z_rain4.hsf")
    _state(store, "20051019T030000Z_rain5.hsf")  # after the issue time: not yet
    _state(store, "notes.txt")
    _state(runoff_chain.network_dir(tmp_path / "states", "theta"), "20051019T021500Z_rain9.hsf")
    issue = datetime(2005, 10, 19, 2, 30, tzinfo=UTC)
    got = runoff_chain.newest(_params(tmp_path), "astlingen", issue)
    assert got is not None and got.forecast_id == 4 and got.time == issue - timedelta(minutes=30)
    assert got.describe() == "hotstart from forecast #4's state at 2005-10-19T02:00:00Z"
    assert runoff_chain.newest(_params(tmp_path, chain=False), "astlingen", issue) is None
    too_old = _params(tmp_path, state_max_age_s=600.0)
    assert runoff_chain.newest(too_old, "astlingen", issue) is None
    live = _state(tmp_path / "live", "20051019T020000Z_scada.hsf")  # same time: the live wins
    got = runoff_chain.newest(
        _params(tmp_path, hotstart=str(tmp_path / "live")), "astlingen", issue
    )
    assert got is not None and got.path == live and got.source == "folder"


def test_a_save_target_is_on_the_grid_within_the_forecast(tmp_path: Path) -> None:
    params = _params(tmp_path, save_after_s=3500.0)
    t = runoff_chain.save_target(params, "astlingen", REF, 4 * 3600.0, 300.0, 12)
    assert t is not None and t.offset_s == 3600.0 and t.path.name == "20051019T010000Z_rain12.hsf"
    short = runoff_chain.save_target(params, "astlingen", REF, 1200.0, 300.0, 12)
    assert short is not None and short.offset_s == 1200.0  # a short forecast: its end
    assert (
        runoff_chain.save_target(_params(tmp_path, chain=False), "astlingen", REF, 1e4, 300.0, 1)
        is None
    )
    assert runoff_chain.keep(short) == {"state_saved": None}  # SWMM wrote nothing


@pytest.fixture
def sessions(tmp_path: Path) -> Iterator[sessionmaker[Session]]:
    engine = make_engine(sqlite_url(tmp_path / "state.db"))
    upgrade(engine)
    yield session_factory(engine)
    engine.dispose()


def test_a_saved_state_then_observed_rain_to_the_issue_time(
    sessions: sessionmaker[Session], tmp_path: Path
) -> None:
    state = _state(
        runoff_chain.network_dir(tmp_path / "states", "astlingen"), "20051019T050000Z_rain7.hsf"
    )
    issue = datetime(2005, 10, 19, 6, tzinfo=UTC)
    with sessions.begin() as s:
        rows = [Ob("RG1", "rain", issue - timedelta(minutes=5 * k + 5), 3.0) for k in range(6)]
        obs_repo.add_observations(s, "astlingen", rows, "test", issue)
    with sessions() as s:
        init, meta = initial_state(s, "astlingen", ("RG1", "RG2"), issue, 300.0, _params(tmp_path))
    assert init.hotstart == state and init.warmup is not None and init.warmup.shape == (12, 2)
    assert init.label == (
        "hotstart from forecast #7's state at 2005-10-19T05:00:00Z + warm-up from observed rain 1 h"
    )
    assert init.warmup[6:, 0].tolist() == [3.0] * 6 and init.warmup[:6].sum() == 0
    assert meta["hotstart"]["rain_forecast_id"] == 7 and meta["warmup"]["steps"] == 12


def test_settings_give_the_job_params_and_a_source_its_own(tmp_path: Path) -> None:
    settings = Settings(database=tmp_path / "svc.db", runoff={"warmup_s": 7200})
    p = settings.runoff_params()
    assert p["warmup_s"] == 7200.0 and p["chain"] is True and p["hotstart"] is None
    assert p["state_dir"] == str((tmp_path / "svc-runoff-states").resolve())
    src = IngestSource(
        name="radar",
        folder=tmp_path,
        interval_s=900,
        runoff=RunoffOverride(warmup_s=0, hotstart=tmp_path / "live"),
    )
    q = settings.runoff_params(src)
    assert q["warmup_s"] == 0.0 and q["save_after_s"] == 900.0
    assert q["hotstart"] == str((tmp_path / "live").resolve())
    with pytest.raises(ValueError, match="warmup_s"):
        Settings(database=tmp_path / "svc.db", runoff={"warmup_s": -1})


# --- over the service: a chain of three conversions ------------------------------------------


@pytest.fixture
def chain_api(tmp_path: Path, sim_workdir: Path) -> Iterator[Api]:
    settings = make_settings(tmp_path, workers=1, poll_s=0.2)
    settings.workdir = sim_workdir
    with TestClient(create_app(settings)) as client:
        yield Api(client, *_tokens(client.app))


def _rain(issue: datetime, steps: int = 24) -> bytes:
    r = np.zeros((steps, 4))
    r[:12] = 8.0  # an hour of 8 mm/h, then dry
    return station_file("rain", issue, 300, GAUGES, r, forecast_reference_time=issue)


def _convert(api: Api, issue: datetime) -> dict:
    r = api.post(
        f"{V1}/forecasts",
        files={"file": ("r.nc", _rain(issue), "application/x-netcdf")},
        params={"kind": "rain"},
    )
    assert r.status_code == 202, r.text
    job = api.wait(r.json()["job_id"])
    assert job["status"] == "done", job
    fc = api.get(f"{V1}/forecasts/{int(job['result_url'].rsplit('/', 1)[1])}").json()
    fc["rain_id"] = r.json()["id"]
    series = api.get(f"{V1}/forecasts/{fc['id']}/data").json()["series"]
    fc["volume"] = float(sum(np.sum(series[w]["mean"]) for w in INFLOWS)) * 300.0
    return fc


@pytest.mark.slow
def test_each_conversion_starts_from_the_state_the_previous_one_saved(
    chain_api: Api, tmp_path: Path
) -> None:
    first = _convert(chain_api, REF)
    assert first["meta"]["initial_state"] == "empty"
    assert first["meta"]["state_saved"]["time"] == (REF + timedelta(hours=1)).isoformat()
    second = _convert(chain_api, REF + timedelta(hours=1))
    assert second["meta"]["initial_state"] == (
        f"hotstart from forecast #{first['rain_id']}'s state at 2005-10-19T01:00:00Z"
    )
    assert second["meta"]["hotstart"]["rain_forecast_id"] == first["rain_id"]
    third = _convert(chain_api, REF + timedelta(hours=1, minutes=30))  # off the schedule
    assert third["meta"]["initial_state"] == (
        f"hotstart from forecast #{first['rain_id']}'s state at 2005-10-19T01:00:00Z + warm-up "
        "from earlier rain forecasts 0.5 h"
    )
    # the same rain at the same time from the chain's state carries more inflow than from the
    # empty model (measured: 17 672 vs 13 176 m3 over the 2 h, 1.34 times)
    empty = _empty_volume(REF + timedelta(hours=1), tmp_path)
    assert second["volume"] > 1.2 * empty
    assert third["volume"] > 1.2 * _empty_volume(REF + timedelta(hours=1, minutes=30), tmp_path)


def _empty_volume(issue: datetime, tmp_path: Path) -> float:
    """The inflow volume (m3) of :func:`_rain` issued at ``issue`` from the empty model."""
    r = np.zeros((24, 4))
    r[:12] = 8.0
    rain = RainForecast(
        gauges=GAUGES, intensity=r[None], std=None, dt=300.0, start=issue.replace(tzinfo=None)
    )
    fc = rain_to_inflow(load_network("astlingen"), rain, tmp_path / "swmm")
    return float(fc.mean.sum()) * 300.0
