"""The trace catalogue and the units and time axes of the API, on runs that really ran.

Two closed loops on oct2005 (the base case, a rule; MPC with a short horizon, which also
predicts) are simulated once per module and stored through the worker's own
``store_result`` into each test's database, so the names checked are the ones a real run
stores, not the catalogue's own list.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from backend.api.serializers import iso_times, kpi_units
from backend.jobs.worker import store_result
from solver.evaluation import FAMILIES, TraceNames
from solver.network import Network
from solver.plant import RunParams, SimulationResult, run
from storage import repository as repo
from storage.models import RunStatus
from tests.backend.conftest import Api


@pytest.fixture
def api(api_both: Api) -> Api:
    """Every test here on SQLite and on PostgreSQL."""
    return api_both


V1 = "/api/v1"
REQUESTS: dict[str, dict[str, Any]] = {
    "bc": {"event": "oct2005", "controller": "bc"},
    "mpc": {"event": "oct2005", "controller": "mpc", "horizon": 4},
}


@pytest.fixture(scope="module")
def results(sim_workdir: Path) -> dict[str, SimulationResult]:
    return {key: run(RunParams(**req), sim_workdir / "traces-api") for key, req in REQUESTS.items()}


def store(api: Api, key: str, result: SimulationResult) -> int:
    """Queue the run through the API, then store ``result`` as the job runner does."""
    r = api.post(f"{V1}/runs", json=REQUESTS[key])
    assert r.status_code == 202, r.text
    run_id = int(r.json()["id"])
    with api.app.state.sessions.begin() as s:
        repo.set_status(s, repo.get_run(s, run_id), RunStatus.RUNNING)
    assert store_result(api.app.state.sessions, run_id, None, result, [])
    return run_id


@pytest.fixture
def stored(api: Api, results: dict[str, SimulationResult]) -> dict[str, int]:
    return {key: store(api, key, res) for key, res in results.items()}


def has(family: dict[str, Any], controller: str) -> bool:
    return family["controllers"] is None or controller in family["controllers"]


# --- the catalogue -------------------------------------------------------------------------------


def test_network_catalogue_lists_exactly_the_names_a_stored_run_has(
    api: Api, stored: dict[str, int], network: Network
) -> None:
    catalogue = api.get(f"{V1}/network").json()["traces"]
    assert [f["family"] for f in catalogue] == list(FAMILIES)
    for controller, run_id in stored.items():
        names = api.get(f"{V1}/runs/{run_id}").json()["trace_names"]
        listed = [n for f in catalogue if has(f, controller) for n in f["names"]]
        assert sorted(listed) == sorted(names), controller
        assert len(listed) == len(set(listed))  # no name in two families
    bc = set(api.get(f"{V1}/runs/{stored['bc']}").json()["trace_names"])
    predicting = [f for f in catalogue if f["controllers"] is not None]
    assert {f["family"] for f in predicting} == {"pred_volume", "pred_upper", "pred_cso"}
    assert all("mpc" in f["controllers"] and "bc" not in f["controllers"] for f in predicting)
    assert not bc & {n for f in predicting for n in f["names"]}
    fam = {f["family"]: f for f in catalogue}
    tanks = [t.name for t in network.tanks]
    orifices = [t.orifice.name for t in network.controlled]
    assert list(fam["volume"]["by_object"]) == tanks
    assert list(fam["setting"]["by_object"]) == orifices
    assert list(fam["cso"]["by_object"]) == [label for _, label, _ in network.structures()]
    assert list(fam["w_mean"]["by_object"]) == [w.name for w in network.inflows]
    assert fam["time"]["by_object"] is None and fam["time"]["names"] == ["time"]
    for f in catalogue:  # by_object and names say the same, in the same order
        if f["by_object"] is not None:
            assert list(f["by_object"].values()) == f["names"], f["family"]
    units = {k: f["unit"] for k, f in fam.items()}
    assert units["volume"] == units["pred_volume"] == "m3"
    assert units["planned"] == units["cso"] == units["w_mean"] == "m3/s"
    assert units["time"] == units["solve_time"] == "s" and units["setting"] == "1"


def test_run_detail_lists_its_own_families(api: Api, stored: dict[str, int]) -> None:
    catalogue = {f["family"]: f for f in api.get(f"{V1}/network").json()["traces"]}
    for controller, run_id in stored.items():
        detail = api.get(f"{V1}/runs/{run_id}").json()
        own = detail["traces"]
        assert [f["family"] for f in own] == [k for k, f in catalogue.items() if has(f, controller)]
        assert sorted(n for f in own for n in f["names"]) == detail["trace_names"]
        for f in own:  # the network's entry, as this run has all of its names
            assert f == catalogue[f["family"]]
    listed = api.get(f"{V1}/runs").json()["items"]
    assert listed and all(r["traces"] is None for r in listed)  # the list stays light


def test_run_detail_leaves_out_names_a_run_lacks(api: Api, network: Network) -> None:
    """A run stored with only some traces (and one the catalogue does not know) lists only
    those; a family it has none of is absent."""
    r = api.post(f"{V1}/runs", json=REQUESTS["bc"])
    run_id = int(r.json()["id"])
    values = np.arange(5.0)
    with api.app.state.sessions.begin() as s:
        row = repo.get_run(s, run_id)
        repo.save_result(
            s,
            row,
            kpis={},
            timings={"steps": 5},
            traces={"V_T2": values, "setting_V2": values, "mystery": values},
        )
    own = api.get(f"{V1}/runs/{run_id}").json()["traces"]
    assert [(f["family"], f["names"], f["by_object"]) for f in own] == [
        ("volume", ["V_T2"], {"T2": "V_T2"}),
        ("setting", ["setting_V2"], {"V2": "setting_V2"}),
    ]
    series = api.get(f"{V1}/runs/{run_id}/traces").json()["series"]
    assert series["mystery"]["unit"] is None and series["V_T2"]["unit"] == "m3"


def test_trace_names_know_their_family_exactly(network: Network) -> None:
    names = TraceNames(network)
    assert names.family_of("realized_mean_V2") is FAMILIES["realized_mean"]
    assert names.family_of("realized_V2") is FAMILIES["realized"]
    assert names.family_of("pred_V_T1") is FAMILIES["pred_volume"]
    assert names.family_of("V_T9") is None and names.unit("V_T9") is None
    assert names.unit("cso_P7") == "m3/s" and names.unit("time") == "s"
    assert names.catalogue(have=[]) == []


# --- units and time axes -------------------------------------------------------------------------


def test_each_series_has_its_unit_and_iso_times_equal_start_plus_seconds(
    api: Api, stored: dict[str, int], network: Network
) -> None:
    run_id = stored["mpc"]
    catalogue = TraceNames(network)
    names = "V_T1,setting_V2,planned_V2,cso_P7,w_mean_w1,time,solved,pred_V_T2"
    for params in (
        {"names": names, "start": 86400, "end": 90000, "max_points": 100_000},
        {"names": names, "max_points": 50},  # downsampled: the points are not evenly spaced
    ):
        out = api.get(f"{V1}/runs/{run_id}/traces", params=params).json()
        start = datetime(2005, 10, 19, tzinfo=UTC)  # oct2005
        assert out["start_time"] == "2005-10-19T00:00:00Z"
        assert set(out["series"]) == set(names.split(","))
        for name, s in out["series"].items():
            assert s["unit"] == catalogue.unit(name), name
            assert len(s["times"]) == len(s["t"]) == len(s["values"]), name
            assert all(x.endswith("Z") for x in s["times"]), name
            got = [datetime.fromisoformat(x) for x in s["times"]]
            assert got == [start + timedelta(seconds=t) for t in s["t"]], name
    assert out["downsampled"] and len(out["series"]["V_T1"]["t"]) <= 50
    win = api.get(
        f"{V1}/runs/{run_id}/traces",
        params={"names": "V_T1", "start": 86400, "end": 87000, "max_points": 100_000},
    ).json()["series"]["V_T1"]
    assert win["t"] == [86400.0, 86700.0, 87000.0]
    assert win["times"] == ["2005-10-20T00:00:00Z", "2005-10-20T00:05:00Z", "2005-10-20T00:10:00Z"]
    assert [f["unit"] for f in api.get(f"{V1}/network").json()["traces"]] == [
        f.unit for f in FAMILIES.values()
    ]


def test_kpis_name_their_units(api: Api, stored: dict[str, int]) -> None:
    for controller, run_id in stored.items():
        detail = api.get(f"{V1}/runs/{run_id}").json()
        kpis, units = detail["kpis"], detail["kpi_units"]
        assert set(units) == set(kpis), controller  # every KPI has a unit
        for key in ("cso", "river", "creek", "total", "wwtp", "weighted_cost", "other_flooding"):
            assert units[key] == "m3", key
        continuity = units["continuity"]
        assert set(continuity) == set(kpis["continuity"]) and len(continuity) > 3
        assert continuity["continuity_error_pct"] == "%"
        assert {u for k, u in continuity.items() if not k.endswith("_pct")} == {"m3"}
    page = api.get(f"{V1}/runs").json()["items"]
    assert all(r["kpi_units"] == kpi_units(r["kpis"]) for r in page)


def test_kpi_units_give_no_unit_to_a_kpi_they_do_not_know() -> None:
    units = kpi_units({"total": 1.0, "novel": 2.0, "novel_pct": 3.0, "cso": {"T1": 1.0}})
    assert units == {"total": "m3", "novel_pct": "%", "cso": "m3"}
    assert kpi_units(None) is None


def test_iso_times_are_utc_text_of_start_plus_t() -> None:
    naive = datetime(2005, 10, 19)
    aware = datetime(2005, 10, 19, 2, tzinfo=timezone(timedelta(hours=2)))
    assert iso_times(naive, [[0.0, 300.0], [300.0, 86400.0]]) == [
        ["2005-10-19T00:00:00Z", "2005-10-19T00:05:00Z"],
        ["2005-10-19T00:05:00Z", "2005-10-20T00:00:00Z"],
    ]
    assert iso_times(aware, [[0.5]]) == [["2005-10-19T00:00:00.500Z"]]  # a fraction: ms
    assert iso_times(naive, [[]]) == [[]] and iso_times(naive, []) == []


def test_trace_windows_are_gzip_compressed_for_clients_that_accept_it(
    api: Api, stored: dict[str, int]
) -> None:
    """Per-point ISO times double a window's JSON; gzip takes most of it back, and a client
    that does not ask for it gets the plain JSON."""
    import json

    url = f"{V1}/runs/{stored['mpc']}/traces"
    params = {"names": "V_T1,V_T2,setting_V2,cso_P7", "max_points": 100_000}
    packed = api.client.get(url, params=params, headers={**api.read, "Accept-Encoding": "gzip"})
    assert packed.headers["content-encoding"] == "gzip"
    plain = api.client.get(url, params=params, headers={**api.read, "Accept-Encoding": "identity"})
    assert "content-encoding" not in plain.headers
    raw = plain.content
    assert json.loads(raw) == packed.json()
    assert packed.num_bytes_downloaded < len(raw) / 4  # what the wire carries
