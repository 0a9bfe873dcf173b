"""The service on several networks: settings, GET /networks, uploads, plans and runs
per network, and a forecast of one network refused for another."""

from __future__ import annotations

from collections.abc import Iterator
from datetime import UTC
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.services.networks import NetworksError
from solver.formats import inflow_csv
from solver.network import load_network
from tests.backend.conftest import Api, _tokens, forecast_bytes, make_settings

THETA = load_network("theta")
THETA_TOML = resources.files("solver.network.shipped") / "theta.toml"
THETA_START = THETA.event("model").start.replace(tzinfo=UTC)


def theta_forecast(steps: int = 48, level: float = 0.05, seed: int = 0) -> bytes:
    rng = np.random.default_rng(seed)
    names = [w.name for w in THETA.inflows]
    mean = level * (1.0 + rng.random((steps, len(names))))
    return inflow_csv(THETA_START, THETA.dt, names, mean, 0.1 * mean)


def upload(api: Api, data: bytes, network: str | None = None) -> object:
    params = {} if network is None else {"network": network}
    return api.post("/api/v1/forecasts", params=params, files={"file": ("f.csv", data, "text/csv")})


@pytest.fixture
def multi(tmp_path: Path) -> Iterator[Api]:
    app = create_app(make_settings(tmp_path, networks=["astlingen", "theta"]), start_jobs=False)
    with TestClient(app) as client:
        yield Api(client, *_tokens(app))


def test_networks_are_listed_with_their_topology(multi: Api) -> None:
    nets = multi.get("/api/v1/networks").json()
    assert [(n["name"], n["default"]) for n in nets] == [("astlingen", True), ("theta", False)]
    theta = multi.get("/api/v1/networks/theta").json()
    assert [t["name"] for t in theta["tanks"]] == ["P1", "P2"]
    assert all(t["max_volume"] > 0 for t in theta["tanks"])
    assert [e["name"] for e in theta["events"]] == ["model"]
    assert {o["tank"] for o in theta["outlets"]} == {"P1", "P2"}
    assert theta["receiving_waters"] and theta["structures"]
    outlets = {(e["from"], e["to"]) for e in theta["topology"]["edges"] if e["kind"] == "outlet"}
    # every tank drains to another tank or to the treatment plant's outfall
    tanks = {t["name"] for t in theta["tanks"]}
    assert {a for a, _ in outlets} == tanks
    assert all(b in tanks | {theta["wwtp_outfall"]} for _, b in outlets)
    # the old endpoint is the default network, in the same shape
    old = multi.get("/api/v1/network").json()
    assert old["name"] == "astlingen" and old["default"] is True
    assert set(old) == set(nets[0])
    assert [e["name"] for e in multi.get("/api/v1/events?network=theta").json()] == ["model"]


def test_unknown_network_is_named(multi: Api) -> None:
    r = multi.get("/api/v1/networks/nowhere")
    assert r.status_code == 404 and "nowhere" in r.json()["detail"]
    r = upload(multi, theta_forecast(), "nowhere")
    assert r.status_code == 422
    assert r.json()["detail"][0]["field"] == "network" and "nowhere" in r.text
    r = multi.post("/api/v1/runs", json={"network": "nowhere", "controller": "mpc"})
    assert r.status_code == 422 and r.json()["detail"][0]["field"] == "network"
    assert multi.count("forecasts") == 0 and multi.count("runs") == 0


def test_upload_is_validated_against_its_network(multi: Api) -> None:
    # an Astlingen file (w1..w6) is not a theta forecast, and a theta file is not Astlingen's
    assert upload(multi, forecast_bytes(), "theta").status_code == 422
    assert upload(multi, theta_forecast()).status_code == 422  # default: astlingen
    r = upload(multi, theta_forecast(), "theta")
    assert r.status_code == 201, r.text
    assert r.json()["network"] == "theta"
    listed = multi.get("/api/v1/forecasts?network=theta").json()
    assert listed["total"] == 1
    assert multi.get("/api/v1/forecasts?network=astlingen").json()["total"] == 0


def test_forecast_of_one_network_is_refused_for_another(multi: Api) -> None:
    theta_id = upload(multi, theta_forecast(), "theta").json()["id"]
    ast_id = upload(multi, forecast_bytes()).json()["id"]
    r = multi.post("/api/v1/plans", json={"forecast_id": theta_id, "volumes": {}})
    assert r.status_code == 422 and r.json()["detail"][0]["field"] == "forecast_id"
    assert "theta" in r.text
    r = multi.post(
        "/api/v1/runs", json={"network": "theta", "controller": "ccmpc", "forecast_id": ast_id}
    )
    assert r.status_code == 422 and r.json()["detail"][0]["field"] == "forecast_id"
    assert "astlingen" in r.text
    # the newest forecast a plan defaults to is its network's
    r = multi.post("/api/v1/plans", json={"network": "theta", "volumes": {"P1": 0, "P2": 0}})
    assert r.status_code == 201, r.text
    assert r.json()["forecast_id"] == theta_id and r.json()["network"] == "theta"
    assert set(r.json()["settings"]) == {t.orifice.name for t in THETA.controlled}
    # the default network's latest plan is not theta's
    r = multi.get("/api/v1/plans/latest")
    assert r.status_code == 200 and r.json() is None
    assert multi.get("/api/v1/plans/latest?network=theta").json()["network"] == "theta"


def test_a_sweep_on_theta_queues_theta_runs(multi: Api) -> None:
    r = multi.post("/api/v1/sweeps", json={"family": "gamma", "network": "theta"})
    assert r.status_code == 202, r.text
    body = r.json()
    assert body["network"] == "theta" and body["members"]
    assert {m["network"] for m in body["members"]} == {"theta"}
    runs = multi.get("/api/v1/runs?network=theta").json()
    assert runs["total"] == len(body["members"])
    assert {r["event"] for r in runs["items"]} == {"model"}


def test_an_invalid_network_stops_the_start_with_its_problems(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\n', encoding="utf-8")
    app = create_app(
        make_settings(tmp_path, networks=["astlingen", str(bad), "nowhere"]), start_jobs=False
    )
    with pytest.raises(NetworksError) as err, TestClient(app):
        pass
    assert str(bad) in str(err.value) and "'nowhere'" in str(err.value)


def test_settings_refuse_an_empty_or_repeated_network(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="at least 1"):
        make_settings(tmp_path, networks=[])
    with pytest.raises(ValueError, match="more than once"):
        make_settings(tmp_path, networks=["theta", "theta"])


def test_theta_end_to_end_closed_loop_run(tmp_path: Path, sim_workdir: Path) -> None:
    """Upload a theta forecast, plan on it, run a closed-loop CC-MPC job steered by it, read
    its KPIs."""
    settings = make_settings(tmp_path, networks=["theta"], workers=1, poll_s=0.2)
    settings.workdir = sim_workdir
    app = create_app(settings)
    with TestClient(app) as client:
        api = Api(client, *_tokens(app))
        steps = int(THETA.event("model").duration_s // THETA.dt)
        fc = upload(api, theta_forecast(steps=steps))  # theta is this service's default
        assert fc.status_code == 201, fc.text
        fc_id = fc.json()["id"]
        plan = api.post("/api/v1/plans", json={"volumes": {"P1": 100.0, "P2": 50.0}})
        assert plan.status_code == 201, plan.text
        assert plan.json()["network"] == "theta" and plan.json()["forecast_id"] == fc_id
        r = api.post("/api/v1/runs", json={"controller": "ccmpc", "forecast_id": fc_id})
        assert r.status_code == 202, r.text
        job = api.wait(r.json()["id"], timeout=300)
        assert job["status"] == "done", job
        run = api.get(f"/api/v1/runs/{job['id']}").json()
        assert run["network"] == "theta" and run["event"] == "model"
        kpis = run["kpis"]
        assert kpis["total"] >= 0 and kpis["wwtp"] > 0  # m3
        assert set(kpis["cso"]) == {label for _, label, _ in THETA.structures()}
        assert set(kpis["by_receiving"]) <= set(THETA.receiving_waters)
        assert {"V_P1", "V_P2"} <= set(run["trace_names"])
        assert run["params"]["network"] == "theta"


def test_a_network_from_a_description_file_is_served_and_run(
    tmp_path: Path, sim_workdir: Path
) -> None:
    """A description given by path: served under its own name; its jobs load it from the file."""
    text = Path(str(THETA_TOML)).read_text(encoding="utf-8")
    mine = tmp_path / "mine.toml"
    mine.write_text(text.replace('name = "theta"', 'name = "mine"', 1), encoding="utf-8")
    settings = make_settings(tmp_path, networks=["astlingen", str(mine)], workers=1, poll_s=0.2)
    settings.workdir = sim_workdir
    app = create_app(settings)
    with TestClient(app) as client:
        api = Api(client, *_tokens(app))
        assert [n["name"] for n in api.get("/api/v1/networks").json()] == ["astlingen", "mine"]
        r = api.post("/api/v1/runs", json={"network": "mine", "controller": "mpc"})
        assert r.status_code == 202, r.text
        job = api.wait(r.json()["id"], timeout=300)
        assert job["status"] == "done", job
        run = api.get(f"/api/v1/runs/{job['id']}").json()
        assert run["network"] == "mine" and run["params"]["network"] == str(mine)
        assert run["kpis"]["wwtp"] > 0 and set(run["kpis"]["cso"]) == {"P1", "P2"}


def test_networks_loaded_once_are_the_ones_served(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``ccmpc serve`` loads (and checks) the networks before it listens and hands them to the
    app: the lifespan loads nothing again."""
    from backend.services.networks import Networks

    loaded = Networks.load(["astlingen", "theta"])
    calls: list[object] = []
    real = Networks.load.__func__  # type: ignore[attr-defined]

    def counting(cls: type[Networks], entries: object) -> Networks:
        calls.append(entries)
        return real(cls, entries)

    monkeypatch.setattr(Networks, "load", classmethod(counting))
    settings = make_settings(tmp_path, networks=["astlingen", "theta"])
    app = create_app(settings, start_jobs=False, networks=loaded)
    with TestClient(app):
        assert app.state.networks is loaded
    assert calls == []
    with TestClient(create_app(settings, start_jobs=False)):
        pass
    assert len(calls) == 1  # without them the app loads them itself
