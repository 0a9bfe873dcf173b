"""Every endpoint through the ASGI app, on a temporary database, without the job runner."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest

from tests.backend.conftest import REF, Api, forecast_bytes, iso


@pytest.fixture
def api(api_both: Api) -> Api:
    """Every test here on SQLite and on PostgreSQL."""
    return api_both


V1 = "/api/v1"
EMPTY = {"T1": 0, "T2": 0, "T3": 0, "T4": 0, "T5": 0, "T6": 0}


def upload(api: Api, data: bytes, name: str = "f.csv", **params: str) -> object:
    return api.post(f"{V1}/forecasts", files={"file": (name, data, "text/csv")}, params=params)


# --- tokens -----------------------------------------------------------------------------------


def test_writes_need_a_write_token(api: Api) -> None:
    data = forecast_bytes()
    none = api.client.post(f"{V1}/forecasts", files={"file": ("f.csv", data, "text/csv")})
    assert none.status_code == 401 and none.headers["www-authenticate"].startswith("Bearer")
    wrong = api.post(f"{V1}/forecasts", files={"file": ("f.csv", data)}, headers=api.read)
    assert wrong.status_code == 403 and "read scope" in wrong.json()["detail"]
    bogus = api.post(
        f"{V1}/forecasts", files={"file": ("f.csv", data)}, headers={"Authorization": "Bearer x"}
    )
    assert bogus.status_code == 401
    assert api.count("forecasts") == 0
    assert upload(api, data).status_code == 201


def test_reads_need_a_token_unless_open(api: Api) -> None:
    assert api.client.get(f"{V1}/runs").status_code == 401
    assert api.get(f"{V1}/runs").status_code == 200
    assert api.get(f"{V1}/runs", headers=api.write).status_code == 200  # write implies read
    api.app.state.settings.reads_open = True
    assert api.client.get(f"{V1}/runs").status_code == 200
    assert api.client.post(f"{V1}/runs", json={}).status_code == 401


def test_revoked_token_is_refused(api: Api) -> None:
    from sqlalchemy import select

    from backend.services.tokens import hash_token, revoke
    from storage.models import Token

    secret = api.read["Authorization"].split()[1]
    with api.app.state.sessions.begin() as s:
        tid = s.scalar(select(Token.id).where(Token.token_hash == hash_token(secret)))
        assert revoke(s, tid)
    assert api.get(f"{V1}/runs").status_code == 401


# --- health, network, events ------------------------------------------------------------------


def test_health_and_descriptions(api: Api) -> None:
    h = api.client.get(f"{V1}/health").json()
    assert h["database"] is True and h["workers"]["configured"] == 2
    assert api.client.get(f"{V1}/health/live").json() == {"status": "alive"}
    ready = api.client.get(f"{V1}/health/ready")
    assert ready.status_code == 503  # the runner is not started in this fixture
    net = api.get(f"{V1}/network").json()
    assert [t["name"] for t in net["tanks"]] == ["T1", "T2", "T3", "T4", "T5", "T6"]
    assert net["gauges"] == ["RG1", "RG2", "RG3", "RG4"] and len(net["inflows"]) == 6
    volume = next(f for f in net["traces"] if f["family"] == "volume")  # the trace catalogue
    assert volume["by_object"] == {t["name"]: f"V_{t['name']}" for t in net["tanks"]}
    assert volume["unit"] == "m3" and volume["pattern"] == "V_{tank}"
    events = {e["name"]: e for e in api.get(f"{V1}/events").json()}
    assert set(events) == {"aug2000", "oct2000", "oct2005", "aug2008"}
    assert events["oct2005"]["steps"] == 1151
    assert "/api/v1/runs" in api.client.get("/openapi.json").json()["paths"]
    assert api.client.get("/docs").status_code == 200


# --- forecasts ----------------------------------------------------------------------------------


def test_upload_csv_then_duplicate_then_json(api: Api) -> None:
    data = forecast_bytes(steps=30)
    r = upload(api, data, name="../../etc/passwd.csv")
    assert r.status_code == 201, r.text
    fc = r.json()
    assert fc["steps"] == 30 and fc["inflows"] == ["w1", "w2", "w3", "w4", "w5", "w6"]
    assert fc["reference_time"].startswith("2005-10-19T00:00:00")
    assert fc["name"] == "passwd.csv" and fc["duplicate"] is False
    again = upload(api, data)
    assert again.status_code == 200 and again.json()["duplicate"] and again.json()["id"] == fc["id"]
    assert api.count("forecasts") == 1
    raw = api.get(f"{V1}/forecasts/{fc['id']}/raw")
    assert raw.content == data and raw.headers["content-type"].startswith("text/csv")
    series = api.get(f"{V1}/forecasts/{fc['id']}/data").json()
    assert len(series["times"]) == 30 and series["unit"] == "m3/s"
    from solver.formats import parse_inflow

    parsed = parse_inflow(data, inflows=fc["inflows"], fmt="csv")
    np.testing.assert_allclose(series["series"]["w3"]["mean"], parsed.mean[:, 2])
    doc = {
        "reference_time": iso(REF, 60),
        "dt": 300,
        "inflows": {w: {"mean": [0.1] * 24, "std": [0.01] * 24} for w in fc["inflows"]},
    }
    r = api.post(
        f"{V1}/forecasts",
        content=json.dumps(doc),
        headers=api.write | {"Content-Type": "application/json"},
    )
    assert r.status_code == 201, r.text
    assert r.json()["media_type"] == "application/json"
    listing = api.get(f"{V1}/forecasts", params={"limit": 1}).json()
    assert listing["total"] == 2 and len(listing["items"]) == 1
    assert listing["items"][0]["id"] == r.json()["id"]  # newest first
    assert api.get(f"{V1}/forecasts", params={"offset": 1}).json()["items"][0]["id"] == fc["id"]
    assert api.get(f"{V1}/forecasts", params={"kind": "rain"}).json()["total"] == 0
    assert api.get(f"{V1}/forecasts/999").status_code == 404


def _bad(rows: list[str], header: str | None = None) -> bytes:
    good = forecast_bytes(steps=30).decode().splitlines()
    head = header if header is not None else good[0]
    return ("\n".join([head, *rows]) + "\n").encode()


def _rows(n: int = 30) -> list[str]:
    return forecast_bytes(steps=n).decode().splitlines()[1:]


def _set(rows: list[str], i: int, col: int, value: str) -> list[str]:
    out = list(rows)
    cells = out[i].split(",")
    cells[col] = value
    out[i] = ",".join(cells)
    return out


@pytest.mark.parametrize(
    ("case", "data", "where"),
    [
        ("unparseable number", _bad(_set(_rows(), 4, 3, "abc")), {"row": 6, "column": "w2_mean"}),
        ("NaN", _bad(_set(_rows(), 2, 1, "nan")), {"row": 4, "column": "w1_mean"}),
        ("negative", _bad(_set(_rows(), 7, 2, "-0.5")), {"row": 9, "column": "w1_std"}),
        (
            "not increasing",
            _bad(_rows()[:5] + [_rows()[3]] + _rows()[6:]),
            {"row": 7, "column": "time"},
        ),
        (
            "off the grid",
            _bad(_set(_rows(), 5, 0, iso(REF, 27))),
            {"row": 7, "column": "time"},
        ),
        (
            "unknown inflow point",
            _bad(_rows(), header=forecast_bytes().decode().splitlines()[0].replace("w6_", "w9_")),
            {"row": 1, "column": "w9_mean"},
        ),
        ("duplicate row", _bad(_rows()[:10] + [_rows()[9]] + _rows()[10:]), {"row": 12}),
        ("too short", _bad(_rows(10)), {}),
    ],
)
def test_each_validation_error_names_where_and_stores_nothing(
    api: Api, case: str, data: bytes, where: dict
) -> None:
    upload(api, forecast_bytes(steps=40, seed=5))  # something already stored
    before = {t: api.count(t) for t in ("forecasts", "runs")}
    r = upload(api, data)
    assert r.status_code == 422, (case, r.text)
    detail = r.json()["detail"]
    assert isinstance(detail, list) and detail and all(d["msg"] for d in detail)
    if where:
        assert any(all(d.get(k) == v for k, v in where.items()) for d in detail), (case, detail)
    else:
        assert any("24" in d["msg"] for d in detail), detail  # the horizon needed
    assert {t: api.count(t) for t in ("forecasts", "runs")} == before


def test_json_errors_name_the_field(api: Api) -> None:
    doc = {
        "reference_time": iso(REF),
        "dt": 300,
        "inflows": {w: {"mean": [0.1] * 24} for w in ("w1", "w2", "w3", "w4", "w5", "w6")},
    }
    doc["inflows"]["w3"]["mean"][5] = -1.0
    r = api.post(f"{V1}/forecasts", files={"file": ("f.json", json.dumps(doc), "application/json")})
    assert r.status_code == 422
    assert any("w3" in (d["field"] or "") for d in r.json()["detail"]), r.json()
    assert api.count("forecasts") == 0


def test_oversized_upload_is_413_and_stores_nothing(api: Api) -> None:
    api.app.state.settings.max_upload_bytes = 2000
    r = upload(api, forecast_bytes(steps=30))
    assert r.status_code == 413 and "2,000 bytes" in r.json()["detail"]
    r = api.post(
        f"{V1}/forecasts",
        content=forecast_bytes(steps=30),
        headers=api.write | {"Content-Type": "text/csv"},
    )
    assert r.status_code == 413
    assert api.count("forecasts") == 0


def test_rain_upload_queues_a_runoff_job(api: Api) -> None:
    lines = ["time,RG1,RG2,RG3,RG4"] + [
        f"{iso(REF, 5 * k)},{1.0 + k % 3},{2.0},{0.5},{0.0}" for k in range(24)
    ]
    r = upload(api, ("\n".join(lines) + "\n").encode(), kind="rain")
    assert r.status_code == 202, r.text
    body = r.json()
    assert body["kind"] == "rain" and body["job_id"] and body["inflows"][0] == "RG1"
    assert r.headers["location"] == f"/api/v1/jobs/{body['job_id']}"
    job = api.get(f"{V1}/jobs/{body['job_id']}").json()
    assert job["kind"] == "runoff" and job["status"] == "queued"
    bad = upload(api, b"time,RG1,RG7\n2005-10-19T00:00:00Z,1,2\n", kind="rain")
    assert bad.status_code == 422 and any("RG7" in d["msg"] for d in bad.json()["detail"])


# --- plans --------------------------------------------------------------------------------------


def test_plan_on_the_newest_forecast(api: Api) -> None:
    assert api.post(f"{V1}/plans", json={"volumes": EMPTY}).status_code == 422  # none stored
    fc = upload(api, forecast_bytes(steps=48, level=1.5)).json()
    vols = {"T1": 300, "T2": 500, "T3": 1500, "T4": 300, "T5": 300, "T6": 300}
    r = api.post(f"{V1}/plans", json={"volumes": vols, "time": iso(REF, 60)})
    assert r.status_code == 201, r.text
    plan = r.json()
    assert plan["forecast_id"] == fc["id"] and set(plan["settings"]) == {"V2", "V3", "V4", "V6"}
    assert all(0.0 <= s <= 1.0 for s in plan["settings"].values())
    assert plan["controller"] == "ccmpc" and plan["gamma"] == 0.9 and plan["horizon"] == 24
    assert len(plan["volumes"]["T2"]) == 25 and plan["volumes"]["T2"][0] == 500
    assert len(plan["forecast_mean"]["w1"]) == 24 and plan["stale"] is False
    from solver.model import truncated_quantile

    assert plan["quantile"] == pytest.approx(truncated_quantile(0.9))
    for k in (0, 5, 24):
        v, sd, up = (plan[f][("T3")][k] for f in ("volumes", "volume_std", "volume_upper"))
        assert up == pytest.approx(v + plan["quantile"] * sd)
    # row 12 (one hour in) is the first row of the window
    from solver.formats import parse_inflow

    parsed = parse_inflow(
        forecast_bytes(steps=48, level=1.5), inflows=plan["forecast_mean"], fmt="csv"
    )
    assert plan["forecast_mean"]["w2"][0] == pytest.approx(parsed.mean[12, 1])
    assert api.get(f"{V1}/plans/latest").json()["id"] == plan["id"]
    assert api.get(f"{V1}/plans/{plan['id']}").json()["settings"] == plan["settings"]
    assert api.get(f"{V1}/plans").json()["total"] == 1
    # a newer forecast makes the plan stale
    upload(api, forecast_bytes(steps=48, seed=9))
    assert api.get(f"{V1}/plans/{plan['id']}").json()["stale"] is True


#: a state and a storm beyond the 2-hour fine horizon where the tail changes the action: without
#: the tail T3 holds its water (V3 closed), with it T3 drains before its storm arrives
TAIL_STATE = {"T1": 525, "T2": 510, "T3": 800, "T4": 390, "T5": 310, "T6": 270}


def _late_storm(steps: int = 120) -> bytes:
    """10 h of forecast: light inflow for 2 h, then a storm (heaviest at T3 and T4)."""
    mean = np.tile([0.5, 0.7, 0.15, 0.3, 1.0, 1.0], (steps, 1))
    mean[24:] = [2.5, 1.6, 4.0, 3.9, 2.8, 2.6]
    from solver.formats import inflow_csv

    return inflow_csv(REF, 300.0, ("w1", "w2", "w3", "w4", "w5", "w6"), mean, 0.1 * mean)


def test_a_plan_on_a_long_forecast_is_simulates_first_action(api: Api, network: Any) -> None:
    """A forecast that reaches the end of the coarse tail (24 + 12 x 6 rows from the step): the
    plan's settings are the first action of ccmpc simulate's controller (make_controller as
    run_simulation builds it) for the same state and forecast rows, not those of the same
    formulation without the tail; a shorter one is planned without the tail and says so."""
    from solver.controllers import make_controller, plan_controller, state_vector
    from solver.forecast import ForecastWindow
    from solver.formats import parse_inflow

    data = _late_storm()
    fc = upload(api, data).json()
    r = api.post(f"{V1}/plans", json={"volumes": TAIL_STATE, "time": iso(REF)})
    assert r.status_code == 201, r.text
    plan = r.json()
    assert plan["forecast_id"] == fc["id"]
    used = plan["planned_with"]
    assert used["tail"] is True and used["formulation"] == "priority", used
    assert used["tail_steps"] == 12 and used["rows"] == 96 and used["needed_h"] == 8.0
    assert used["covered_h"] == 10.0  # the forecast's 120 rows from the plan's time
    assert not any("coarse tail" in w for w in plan["warnings"])
    assert len(plan["forecast_mean"]["w1"]) == 96 and len(plan["flows"]["V2"]) == 24
    parsed = parse_inflow(data, inflows=plan["forecast_mean"], fmt="csv")
    x = state_vector(network, TAIL_STATE)
    window = ForecastWindow(parsed.mean[:96], parsed.std[:96])
    sim = make_controller("ccmpc", network, horizon=24, gamma=0.9, outflow_limit="linear")
    action = sim.act(x, 0.0, window)
    assert action.solved and action.status == "ok", action.status
    assert plan["settings"] == pytest.approx(action.settings, abs=1e-9)
    # the no-tail controller (what plans used before) acts otherwise here
    no_tail = plan_controller(network, "ccmpc", 0.9, 24).act(x, 0.0, window)
    assert no_tail.settings["V3"] < 0.5 < plan["settings"]["V3"]
    # 3 h in, 84 rows are left: without the tail (no row is invented for it), and told
    r = api.post(f"{V1}/plans", json={"volumes": TAIL_STATE, "time": iso(REF, 180)})
    short = r.json()
    assert short["planned_with"]["tail"] is False and short["planned_with"]["rows"] == 24
    words = "the forecast covers 7 h, the tail needs 8 h: planned without the coarse tail"
    assert short["planned_with"]["reason"] == words and words in short["warnings"]
    assert len(short["forecast_mean"]["w1"]) == 24


STALE_REASONS = ("the forecast was issued ", "a newer forecast exists", "this plan was made ")


def _stale_warnings(plan: dict[str, Any]) -> list[str]:
    return [w for w in plan["warnings"] if w.startswith(STALE_REASONS)]


def _agree(api: Api) -> list[dict[str, Any]]:
    """Every plan, each checked both ways: stale if and only if a warning says why."""
    plans = api.get(f"{V1}/plans", params={"limit": 200}).json()["items"]
    for plan in plans:
        assert plan["stale"] == bool(_stale_warnings(plan)), plan["warnings"]
        assert plan["stale_reasons"] == _stale_warnings(plan)
        assert api.get(f"{V1}/plans/{plan['id']}").json()["stale"] == plan["stale"]
    return plans


def test_a_plan_on_an_old_forecast_is_stale_and_says_why(api: Api) -> None:
    """Not "stale: false" beside "the forecast was issued 95.0 h before this plan"."""
    upload(api, forecast_bytes(steps=1200))  # 100 h from REF
    r = api.post(f"{V1}/plans", json={"volumes": EMPTY, "time": iso(REF, 95 * 60)})
    assert r.status_code == 201, r.text
    plan = r.json()
    assert _stale_warnings(plan) == ["the forecast was issued 95.0 h before this plan"]
    assert plan["stale"] is True
    fresh = api.post(f"{V1}/plans", json={"volumes": EMPTY, "time": iso(REF, 30)}).json()
    assert fresh["stale"] is False and _stale_warnings(fresh) == []
    assert len(_agree(api)) == 2
    # the age is judged with the settings of the moment: a longer allowance, no longer stale
    api.app.state.settings.stale_after_s = 100 * 3600.0
    again = api.get(f"{V1}/plans/{plan['id']}").json()
    assert again["stale"] is False and _stale_warnings(again) == []
    _agree(api)


def test_newer_means_issued_later_not_stored_later(api: Api) -> None:
    """A forecast that arrives late with an older issue time (a higher id) does not make a plan
    on a newer one stale, nor is it the default forecast of a plan; one issued later does."""
    from datetime import timedelta

    current = upload(api, forecast_bytes(steps=48, ref=REF)).json()
    plan = api.post(f"{V1}/plans", json={"volumes": EMPTY}).json()
    assert plan["forecast_id"] == current["id"] and plan["stale"] is False
    late = upload(api, forecast_bytes(steps=48, ref=REF - timedelta(hours=6), seed=3)).json()
    assert late["id"] > current["id"]
    assert api.get(f"{V1}/plans/{plan['id']}").json()["stale"] is False
    # the default forecast of a new plan is the newest by issue time, and that plan is fresh
    second = api.post(f"{V1}/plans", json={"volumes": EMPTY}).json()
    assert second["forecast_id"] == current["id"] and second["stale"] is False
    # a plan on the late, older forecast is stale: a newer one exists
    on_late = api.post(f"{V1}/plans", json={"volumes": EMPTY, "forecast_id": late["id"]}).json()
    assert on_late["stale"] is True
    assert _stale_warnings(on_late) == [
        f"a newer forecast exists (forecast {current['id']}, issued 2005-10-19T00:00:00+00:00); "
        "make a new plan"
    ]
    # a forecast issued later makes the others stale, each saying so
    newer = upload(api, forecast_bytes(steps=48, ref=REF + timedelta(minutes=15), seed=4)).json()
    for p in (plan, second):
        got = api.get(f"{V1}/plans/{p['id']}").json()
        assert got["stale"] is True
        assert any(f"forecast {newer['id']}" in w for w in _stale_warnings(got))
    assert len(_agree(api)) == 3


def test_an_old_plan_is_stale_and_says_why(api: Api) -> None:
    from datetime import UTC, datetime, timedelta

    from storage.models import Run

    upload(api, forecast_bytes(steps=48))
    plan = api.post(f"{V1}/plans", json={"volumes": EMPTY}).json()
    assert plan["stale"] is False
    with api.app.state.sessions.begin() as s:
        run = s.get(Run, plan["id"])
        then = datetime.now(UTC) - timedelta(hours=3)
        # the plan's age is judged from the service clock's time it was made at (made_at)
        run.created_at = then
        run.result = {**run.result, "made_at": then.isoformat()}
    got = api.get(f"{V1}/plans/latest").json()
    assert got["stale"] is True and _stale_warnings(got) == ["this plan was made 3.0 h ago"]
    _agree(api)


def test_plan_from_depths_and_its_errors(api: Api) -> None:
    fc = upload(api, forecast_bytes(steps=30)).json()
    depths = {"T1": 0.5, "T2": 0.5, "T3": 0.5, "T4": 0.5, "T5": 0.5, "T6": 0.5}
    r = api.post(
        f"{V1}/plans",
        json={"forecast_id": fc["id"], "depths": depths, "controller": "mpc", "horizon": 12},
    )
    assert r.status_code == 201, r.text
    assert r.json()["controller"] == "mpc" and len(r.json()["flows"]["V2"]) == 12
    cases = [
        ({"forecast_id": fc["id"], "volumes": EMPTY | {"T9": 1}}, "volumes"),
        ({"forecast_id": fc["id"], "volumes": EMPTY | {"T2": -5}}, "volumes"),
        ({"forecast_id": fc["id"], "depths": {"T7": 1}}, "depths.T7"),
        ({"forecast_id": fc["id"]}, "volumes"),
        ({"forecast_id": fc["id"], "volumes": EMPTY, "time": iso(REF, -5)}, "time"),
        ({"forecast_id": fc["id"], "volumes": EMPTY, "time": iso(REF, 600)}, "time"),
        ({"forecast_id": fc["id"], "volumes": EMPTY, "gamma": 1.5}, "gamma"),
        ({"forecast_id": fc["id"], "volumes": EMPTY, "controller": "efd"}, "controller"),
    ]
    before = api.count("runs")
    for body, field in cases:
        r = api.post(f"{V1}/plans", json=body)
        assert r.status_code == 422, (body, r.text)
        assert any(field in (d.get("field") or "") for d in r.json()["detail"]), (body, r.json())
    assert api.post(f"{V1}/plans", json={"forecast_id": 99, "volumes": EMPTY}).status_code == 404
    assert api.count("runs") == before


# --- runs, jobs, sweeps -----------------------------------------------------------------------


def test_run_is_queued_as_a_job_and_can_be_cancelled(api: Api) -> None:
    r = api.post(f"{V1}/runs", json={"event": "oct2005", "controller": "mpc", "horizon": 12})
    assert r.status_code == 202, r.text
    job = r.json()
    assert r.headers["location"] == f"/api/v1/jobs/{job['id']}"
    assert job["status"] == "queued" and job["result_url"] == f"/api/v1/runs/{job['id']}"
    run = api.get(f"{V1}/runs/{job['id']}").json()
    assert run["params"]["horizon"] == 12 and run["kpis"] is None and run["trace_names"] == []
    assert run["kpi_units"] is None and run["traces"] == []  # no KPIs, no traces yet
    c = api.post(f"{V1}/jobs/{job['id']}/cancel")
    assert c.status_code == 200 and c.json()["status"] == "cancelled"
    assert api.post(f"{V1}/jobs/{job['id']}/cancel").status_code == 409
    assert api.get(f"{V1}/jobs", params={"status": "cancelled"}).json()["total"] == 1
    assert api.get(f"{V1}/runs", params={"controller": "ccmpc"}).json()["total"] == 0
    assert api.get(f"{V1}/runs", params={"event": "oct2005"}).json()["total"] == 1
    assert (
        api.get(f"{V1}/runs", params={"created_after": "2999-01-01T00:00:00Z"}).json()["total"] == 0
    )
    assert api.get(f"{V1}/jobs/12345").status_code == 404


def test_a_run_takes_its_uncertainty(api: Api) -> None:
    r = api.post(f"{V1}/runs", json={"controller": "ccmpc", "uncertainty": "learned"})
    assert r.status_code == 202, r.text
    assert api.get(f"{V1}/runs/{r.json()['id']}").json()["params"]["uncertainty"] == "learned"
    r = api.post(f"{V1}/runs", json={"controller": "ccmpc"})
    assert "uncertainty" not in api.get(f"{V1}/runs/{r.json()['id']}").json()["params"]


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"event": "jan1999"}, "event"),
        ({"uncertainty": "guessed"}, "uncertainty"),
        ({"controller": "pid"}, "controller"),
        ({"gamma": 0}, "gamma"),
        ({"horizon": 0}, "horizon"),
        ({"bound": -1}, "bound"),
        ({"colour": "red"}, "colour"),
        ({"controller": "mpc", "forecast_id": 77}, "forecast_id"),
    ],
)
def test_bad_run_requests_are_422_naming_the_field(api: Api, body: dict, field: str) -> None:
    r = api.post(f"{V1}/runs", json=body)
    assert r.status_code == 422, r.text
    assert any(field in (d.get("field") or "") for d in r.json()["detail"]), r.json()
    assert api.count("runs") == 0


def test_run_on_a_forecast_must_cover_the_event_start(api: Api) -> None:
    late = upload(api, forecast_bytes(steps=30, ref=REF.replace(hour=6))).json()
    r = api.post(f"{V1}/runs", json={"controller": "ccmpc", "forecast_id": late["id"]})
    assert r.status_code == 422 and "starting at or before" in r.json()["detail"][0]["msg"]
    ok = upload(api, forecast_bytes(steps=30, seed=3)).json()
    r = api.post(f"{V1}/runs", json={"controller": "ccmpc", "forecast_id": ok["id"]})
    assert r.status_code == 202
    assert api.get(f"{V1}/runs/{r.json()['id']}").json()["forecast_id"] == ok["id"]
    r = api.post(f"{V1}/runs", json={"controller": "bc", "forecast_id": ok["id"]})
    assert r.status_code == 422


def test_sweeps_create_one_job_per_distinct_member(api: Api) -> None:
    r = api.post(f"{V1}/sweeps", json={"family": "gamma", "event": "oct2005"})
    assert r.status_code == 202, r.text
    sweep = r.json()
    assert sweep["family"] == "gamma" and sweep["status"] == "queued"
    assert len(sweep["members"]) == 6  # MPC reference + 5 confidence levels
    paper = api.post(f"{V1}/sweeps", json={"family": "paper", "event": "oct2005"}).json()
    assert len(paper["members"]) == 22  # the shared reference and baseline run once
    grid = api.post(
        f"{V1}/sweeps",
        json={"family": "grid", "axes": {"controller": ["static", "bc"]}, "name": "rules"},
    ).json()
    # the reference (MPC with a perfect forecast) comes first, then the grid
    assert [m["status"] for m in grid["members"]] == ["queued"] * 3
    table = api.get(f"{V1}/sweeps/{grid['id']}/table").json()
    ids = table["run_ids"]["rules"]
    assert sorted(ids) == ["BC", "MPC (perfect)", "Static"]
    assert sorted(ids.values()) == sorted(m["id"] for m in grid["members"])
    cso = table["families"]["rules"]["tables"]["cso"]
    assert cso["columns"] and all(v is None for row in cso["rows"] for v in row["values"])
    assert (
        "Tank & Pipes" in api.get(f"{V1}/sweeps/{grid['id']}/table", params={"format": "md"}).text
    )
    cancelled = api.post(f"{V1}/sweeps/{grid['id']}/cancel").json()
    assert cancelled["status"] == "cancelled" and cancelled["counts"]["cancelled"] == 3
    labels = [
        r["label"] for r in api.get(f"{V1}/runs", params={"sweep_id": grid["id"]}).json()["items"]
    ]
    assert sorted(labels) == ["BC", "MPC (perfect)", "Static"]
    assert api.get(f"{V1}/sweeps").json()["total"] == 3
    bad = api.post(f"{V1}/sweeps", json={"family": "grid", "axes": {"gamma": [0.5, 2.0]}})
    assert bad.status_code == 422 and api.get(f"{V1}/sweeps").json()["total"] == 3
    assert api.post(f"{V1}/sweeps", json={"family": "grid"}).status_code == 422
    assert api.get(f"{V1}/sweeps/999").status_code == 404


def test_ingestions_list_and_unknown_source(api: Api) -> None:
    assert api.get(f"{V1}/ingestions").json()["total"] == 0
    r = api.post(f"{V1}/ingestions/nope/run")
    assert r.status_code == 404


def test_whoami_names_the_token_and_its_scope(api: Api) -> None:
    me = api.get(f"{V1}/auth/me").json()
    assert me == {
        "name": "test-reader",
        "kind": "token",
        "by": "token:test-reader",
        "scope": "read",
        "role": None,
        "token_id": me["token_id"],
        "csrf_token": None,
        "reads_open": False,
    }
    assert api.get(f"{V1}/auth/me", headers=api.write).json()["scope"] == "write"
    assert api.client.get(f"{V1}/auth/me").status_code == 401
    api.app.state.settings.reads_open = True
    anon = api.client.get(f"{V1}/auth/me").json()
    assert anon["name"] == "anonymous" and anon["token_id"] is None and anon["reads_open"]
    assert anon["kind"] == "anonymous" and anon["by"] == "anonymous"
