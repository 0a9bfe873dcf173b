"""Observations over REST: JSON and CSV batches stored in SI with their arrival time,
bad batches rejected whole with every problem, idempotent re-sends, revisions, the scopes."""

from __future__ import annotations

import json
from datetime import UTC, datetime, timedelta
from typing import Any

import pytest

from backend.services.tokens import create_token
from storage.models import Observation
from tests.backend.conftest import Api


@pytest.fixture
def api(api_both: Api) -> Api:
    """Every test here on SQLite and on PostgreSQL."""
    return api_both


V1 = "/api/v1"
URL = f"{V1}/observations"
T0 = datetime(2005, 10, 19, 6, 0, tzinfo=UTC)


def _iso(minutes: int) -> str:
    return (T0 + timedelta(minutes=minutes)).isoformat().replace("+00:00", "Z")


def _token(api: Api, scope: str) -> dict[str, str]:
    with api.app.state.sessions.begin() as s:
        _, secret = create_token(s, f"test-{scope}", scope)
    return {"Authorization": f"Bearer {secret}"}


def _rows(api: Api) -> list[Observation]:
    with api.app.state.sessions() as s:
        from sqlalchemy import select

        return list(s.scalars(select(Observation).order_by(Observation.id)))


def _post_json(
    api: Api, doc: dict[str, Any], headers: dict[str, str] | None = None, **params: str
) -> Any:
    return api.client.post(
        URL,
        content=json.dumps(doc),
        params=params,
        headers={**(api.write if headers is None else headers), "Content-Type": "application/json"},
    )


def _obs(
    minutes: int, sensor: str, quantity: str, value: float, unit: str | None = None
) -> dict[str, Any]:
    out: dict[str, Any] = {
        "time": _iso(minutes),
        "sensor": sensor,
        "quantity": quantity,
        "value": value,
    }
    if unit is not None:
        out["unit"] = unit
    return out


def test_json_batch_is_stored_in_si_units_with_its_arrival_time(api: Api) -> None:
    before = datetime.now(UTC)
    doc = {
        "source": "scada-1",
        "observations": [
            _obs(0, "T1", "depth", 120, "cm"),
            _obs(0, "T2", "volume", 250_000, "l"),
            _obs(0, "V2", "flow", 35, "l/s"),
            _obs(0, "RG1", "rain", 4.5, "mm/h"),
            _obs(5, "T1", "depth", 1.3),  # no unit: the SI unit
        ],
    }
    r = _post_json(api, doc)
    assert r.status_code == 200, r.text
    assert r.json() == {
        "stored": 5,
        "unchanged": 0,
        "revised": 0,
        "network": "astlingen",
        "source": "scada-1",
        "sent_by": "test-writer",
    }
    rows = {(o.sensor, o.quantity, o.time): o for o in _rows(api)}
    assert rows[("T1", "depth", T0)].value == pytest.approx(1.2)
    assert (rows[("T1", "depth", T0)].unit, rows[("T1", "depth", T0)].sent_unit) == ("m", "cm")
    assert rows[("T1", "depth", T0)].sent_value == 120
    assert rows[("T2", "volume", T0)].value == pytest.approx(250.0)
    assert rows[("V2", "flow", T0)].value == pytest.approx(0.035)
    assert rows[("RG1", "rain", T0)].value == pytest.approx(4.5)
    assert rows[("T1", "depth", T0 + timedelta(minutes=5))].unit == "m"
    for o in rows.values():
        assert before <= o.arrived_at <= datetime.now(UTC)
        assert o.source == "scada-1" and o.network == "astlingen" and o.revised == 0
        assert o.sent_by == "test-writer"


def test_values_read_back_in_si_units_beside_the_value_and_unit_sent(api: Api) -> None:
    """55 cm reads back as 0.55 m (not "0.55 cm"), 350000 l as 350 m3, each with what was
    sent; the same in the list and in the newest per sensor."""
    doc = {
        "observations": [
            _obs(0, "T1", "depth", 55, "cm"),
            _obs(0, "T2", "volume", 350_000, "l"),
            _obs(0, "V2", "flow", 35, "L/S"),  # any case: the accepted spelling is kept
            _obs(0, "T3", "depth", 1.5),  # no unit: sent in the SI unit
        ]
    }
    assert _post_json(api, doc).status_code == 200
    listed = {i["sensor"]: i for i in api.get(URL).json()["items"]}
    got = {k: (i["value"], i["unit"], i["sent_value"], i["sent_unit"]) for k, i in listed.items()}
    assert got == {
        "T1": (pytest.approx(0.55), "m", 55.0, "cm"),
        "T2": (pytest.approx(350.0), "m3", 350_000.0, "l"),
        "V2": (pytest.approx(0.035), "m3/s", 35.0, "l/s"),
        "T3": (1.5, "m", 1.5, "m"),
    }
    latest = api.get(f"{URL}/latest", params={"now": _iso(5)}).json()["items"]
    t1 = next(i for i in latest if i["sensor"] == "T1")
    assert (t1["value"], t1["unit"], t1["sent_value"], t1["sent_unit"]) == (
        pytest.approx(0.55),
        "m",
        55.0,
        "cm",
    )
    doc["observations"][0]["value"] = 56  # a revision keeps its own sent value and unit
    assert _post_json(api, doc).json()["revised"] == 1
    t1 = next(i for i in api.get(URL).json()["items"] if i["sensor"] == "T1")
    assert (t1["value"], t1["unit"], t1["sent_value"], t1["sent_unit"]) == (
        pytest.approx(0.56),
        "m",
        56.0,
        "cm",
    )


def test_csv_batch_with_bom_semicolons_and_any_header_case(api: Api) -> None:
    body = (
        "\ufeffTIME;Sensor;quantity;Value;UNIT\r\n"
        f"{_iso(10)};t3;depth;2500;mm\r\n"
        f"{_iso(0)};T3;depth;1.5;m\r\n"  # out of order: accepted
        f"{_iso(5)};T4;volume;100;\r\n"
    ).encode()
    r = api.client.post(URL, content=body, headers={**api.write, "Content-Type": "text/csv"})
    assert r.status_code == 200, r.text
    assert r.json()["stored"] == 3 and r.json()["source"] == "test-writer"
    listed = api.get(URL, params={"sensor": "T3"}).json()
    assert listed["total"] == 2
    assert [i["time"] for i in listed["items"]] == [_iso(10), _iso(0)]  # newest first
    assert [i["value"] for i in listed["items"]] == [pytest.approx(2.5), 1.5]


def test_multipart_upload(api: Api) -> None:
    body = f"time,sensor,quantity,value,unit\n{_iso(0)},T5,depth,0.5,m\n".encode()
    r = api.client.post(URL, files={"file": ("levels.csv", body, "text/csv")}, headers=api.write)
    assert r.status_code == 200, r.text
    assert r.json()["stored"] == 1


def test_a_netcdf_file_is_not_an_observation_batch(api: Api) -> None:
    """A file that reads as NetCDF (a forecast's format) is 422 naming the batch's formats,
    not a server error; nothing is stored."""
    body = f"time,sensor,quantity,value,unit\n{_iso(0)},T5,depth,0.5,m\n".encode()
    r = api.client.post(URL, files={"file": ("levels.nc", body, "text/csv")}, headers=api.write)
    assert r.status_code == 422, r.text
    assert "CSV, JSON or PI-XML" in r.json()["detail"][0]["msg"]
    assert "netcdf" in r.json()["detail"][0]["msg"]
    assert api.count("observations") == 0


def test_a_batch_with_bad_rows_is_rejected_whole_with_every_problem(api: Api) -> None:
    assert _post_json(api, {"observations": [_obs(0, "T1", "depth", 1.0)]}).status_code == 200
    before = len(_rows(api))
    doc = {
        "observations": [
            _obs(5, "T1", "depth", 1.0),  # fine
            _obs(5, "T99", "depth", 1.0),  # unknown tank
            _obs(5, "T2", "depth", -0.1),  # negative
            _obs(5, "T3", "depth", 5.3),  # above the full 5 m by more than 5 %
            {"time": "yesterday", "sensor": "T4", "quantity": "depth", "value": 1.0},
            _obs(5, "T5", "depth", 1.0, "fathom"),  # unknown unit
            _obs(5, "T6", "level", 1.0),  # unknown quantity
            _obs(5, "T6", "volume", 700.0),  # above T6's 600 m3 by more than 5 %
        ]
    }
    r = _post_json(api, doc)
    assert r.status_code == 422, r.text
    got = {(p["row"], p["field"]) for p in r.json()["detail"]}
    assert got == {
        (2, "sensor"),
        (3, "value"),
        (4, "value"),
        (5, "time"),
        (6, "unit"),
        (7, "quantity"),
        (8, "value"),
    }
    msgs = " | ".join(p["msg"] for p in r.json()["detail"])
    assert "T99" in msgs and "fathom" in msgs and "tolerance of 5%" in msgs
    assert len(_rows(api)) == before
    # the same in CSV: the problems name the file's lines and columns
    body = (
        "time,sensor,quantity,value,unit\n"
        f"{_iso(5)},T1,depth,1.0,m\n"
        f"{_iso(5)},T99,depth,1.0,m\n"
        f"{_iso(5)},T2,depth,-0.1,m\n"
        f"{_iso(5)},T3,depth,530,cm\n"
        f"soon,T4,depth,1.0,m\n"
        f"{_iso(5)},T5,depth,1.0,fathom\n"
    ).encode()
    r = api.client.post(URL, content=body, headers={**api.write, "Content-Type": "text/csv"})
    assert r.status_code == 422
    got = {(p["row"], p["column"]) for p in r.json()["detail"]}
    assert got == {(3, "sensor"), (4, "value"), (5, "value"), (6, "time"), (7, "unit")}
    assert len(_rows(api)) == before


def test_within_the_tolerance_above_full_is_accepted(api: Api) -> None:
    r = _post_json(api, {"observations": [_obs(0, "T3", "depth", 5.2)]})  # 4 % above 5 m
    assert r.status_code == 200, r.text


def test_conflicting_duplicates_inside_a_batch(api: Api) -> None:
    same = [_obs(0, "T1", "depth", 1.0), _obs(0, "T1", "depth", 100, "cm")]
    r = _post_json(api, {"observations": same})
    assert r.status_code == 200 and r.json()["stored"] == 1  # the same value twice: one row
    clash = [_obs(5, "T1", "depth", 1.0), _obs(5, "T1", "depth", 1.1)]
    r = _post_json(api, {"observations": clash})
    assert r.status_code == 422
    assert [(p["row"], p["field"]) for p in r.json()["detail"]] == [(2, "value")]
    assert "row 1" in r.json()["detail"][0]["msg"]


def test_resending_is_idempotent_and_a_changed_value_is_a_revision(api: Api) -> None:
    doc = {"observations": [_obs(m, "T2", "depth", 0.1 * m) for m in range(0, 30, 5)]}
    assert _post_json(api, doc).json()["stored"] == 6
    first = {o.time: o.arrived_at for o in _rows(api)}
    again = _post_json(api, doc).json()
    assert (again["stored"], again["unchanged"], again["revised"]) == (0, 6, 0)
    assert {o.time: o.arrived_at for o in _rows(api)} == first  # not even the arrival time
    doc["observations"][2]["value"] = 2.0
    doc["observations"].append(_obs(-5, "T2", "depth", 0.0))  # older than the rest: fine
    out = _post_json(api, doc).json()
    assert (out["stored"], out["unchanged"], out["revised"]) == (1, 5, 1)
    rows = {o.time: o for o in _rows(api)}
    assert len(rows) == 7
    changed = rows[T0 + timedelta(minutes=10)]
    assert changed.value == 2.0 and changed.revised == 1
    assert changed.arrived_at > first[T0 + timedelta(minutes=10)]


def test_scopes_observe_posts_but_cannot_read_and_read_cannot_post(api: Api) -> None:
    observe = _token(api, "observe")
    ok = _post_json(api, {"observations": [_obs(0, "T1", "depth", 1.0)]}, observe)
    assert ok.status_code == 200 and ok.json()["source"] == "test-observe"
    assert api.client.get(URL, headers=observe).status_code == 403
    assert api.client.get(f"{URL}/latest", headers=observe).status_code == 403
    refused = _post_json(api, {"observations": [_obs(5, "T1", "depth", 1.0)]}, api.read)
    assert refused.status_code == 403
    assert _post_json(api, {"observations": []}, {}).status_code == 401
    operate = _token(api, "operate")
    assert (
        _post_json(api, {"observations": [_obs(5, "T1", "depth", 1.0)]}, operate).status_code == 403
    )
    assert len(_rows(api)) == 1


def test_a_batch_label_never_replaces_the_sender(api: Api) -> None:
    """Issue 31: a batch's "source" is a free-text label; the token that sent it is stored
    apart, so an observe token cannot pass its rows off as another sender's."""
    observe = _token(api, "observe")
    label = '<img src=x onerror="alert(1)"> test-writer'
    doc = {"source": label, "observations": [_obs(0, "T1", "depth", 1.0)]}
    out = _post_json(api, doc, observe).json()
    assert out["source"] == label and out["sent_by"] == "test-observe"
    doc["observations"][0]["value"] = 2.0  # revised by the other token, with no label
    del doc["source"]
    out = _post_json(api, doc).json()
    assert out["revised"] == 1 and out["source"] == out["sent_by"] == "test-writer"
    [item] = api.get(URL).json()["items"]
    assert item["source"] == "test-writer" and item["sent_by"] == "test-writer"
    # each revision keeps its own label and sender
    revs = api.get(f"{URL}/{item['id']}/revisions").json()["revisions"]
    assert [(r["source"], r["sent_by"]) for r in revs] == [
        (label, "test-observe"),
        ("test-writer", "test-writer"),
    ]
    doc["observations"].append(_obs(5, "T1", "depth", 1.0))
    doc["source"] = "test-writer"  # the other's name as a label: still this sender
    assert _post_json(api, doc, observe).json()["sent_by"] == "test-observe"
    newest = api.get(URL).json()["items"][0]
    assert newest["source"] == "test-writer" and newest["sent_by"] == "test-observe"


def test_latest_per_sensor_with_ages_and_list_filters(api: Api) -> None:
    doc = {
        "observations": [
            _obs(0, "T1", "depth", 1.0),
            _obs(10, "T1", "depth", 1.5),
            _obs(5, "T2", "volume", 80),
            _obs(20, "T1", "depth", 2.0),  # after `now` below: not the latest at that time
            _obs(0, "RG1", "rain", 3.0),
        ]
    }
    assert _post_json(api, doc).status_code == 200
    now = T0 + timedelta(minutes=15)
    r = api.get(f"{URL}/latest", params={"now": now.isoformat()})
    assert r.status_code == 200, r.text
    items = {(i["sensor"], i["quantity"]): i for i in r.json()["items"]}
    assert set(items) == {("T1", "depth"), ("T2", "volume"), ("RG1", "rain")}
    assert items[("T1", "depth")]["value"] == 1.5 and items[("T1", "depth")]["age_s"] == 300
    assert items[("T2", "volume")]["age_s"] == 600
    only = api.get(f"{URL}/latest", params={"now": now.isoformat(), "quantity": "rain"}).json()
    assert [i["sensor"] for i in only["items"]] == ["RG1"]
    page = api.get(
        URL,
        params={"quantity": "depth", "since": _iso(5), "until": _iso(20), "limit": 1, "offset": 1},
    ).json()
    assert page["total"] == 2 and [i["time"] for i in page["items"]] == [_iso(10)]
    assert api.get(URL, params={"network": "nowhere"}).status_code == 422


def test_another_network_by_query(tmp_path) -> None:
    from fastapi.testclient import TestClient

    from backend.app import create_app
    from tests.backend.conftest import _tokens, make_settings

    app = create_app(make_settings(tmp_path, networks=["astlingen", "theta"]), start_jobs=False)
    with TestClient(app) as client:
        api = Api(client, *_tokens(app))
        doc = {"observations": [_obs(0, "P1", "depth", 1.0), _obs(0, "8", "flow", 0.2)]}
        assert _post_json(api, doc).status_code == 422  # not astlingen's sensors
        r = _post_json(api, doc, network="theta")
        assert r.status_code == 200 and r.json()["network"] == "theta"
        assert api.get(URL, params={"network": "theta"}).json()["total"] == 2
        assert api.get(URL, params={"network": "astlingen"}).json()["total"] == 0


def test_an_observation_batch_may_be_as_large_as_an_upload(api: Api) -> None:
    """Past the 1 MB JSON limit of other requests, up to max_upload_bytes (5 MB)."""
    obs = [_obs(m, "T1", "depth", 1.0) for m in range(0, 5 * 13000, 5)]
    doc = {"observations": obs}
    assert len(json.dumps(doc)) > 1_100_000
    r = _post_json(api, doc)
    assert r.status_code == 200, r.text[:300]
    assert r.json()["stored"] == 13000
