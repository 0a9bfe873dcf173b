"""The service's sweeps on a dask.distributed cluster (scheduler and two workers on 127.0.0.1):
members equal the local executor's."""

from __future__ import annotations

from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from solver.plant import RunParams
from solver.studies import run_members, serial_executor
from tests.backend.conftest import Api, _tokens, make_settings
from tests.solver.test_dask import Cluster

pytestmark = pytest.mark.slow


def test_a_sweep_runs_on_the_cluster(tmp_path: Path, sim_workdir: Path) -> None:
    cluster = Cluster(tmp_path / "dask")
    (tmp_path / "dask").mkdir()
    cluster.start()
    try:
        settings = make_settings(tmp_path, workers=1, poll_s=0.2, executor=cluster.address)
        app = create_app(settings)
        with TestClient(app) as client:
            api = Api(client, *_tokens(app))
            sweep = api.post(
                "/api/v1/sweeps",
                json={"family": "grid", "axes": {"controller": ["static", "bc"]}, "horizon": 12},
            ).json()
            jobs = [api.wait(m["id"], 240) for m in sweep["members"]]
            assert [j["status"] for j in jobs] == ["done"] * 3, jobs
            runs = [api.get(f"/api/v1/runs/{j['id']}").json() for j in jobs]
            assert all(len(r["trace_names"]) > 50 for r in runs)
            table = api.get(f"/api/v1/sweeps/{sweep['id']}/table").json()
            assert table["families"]
        members = [RunParams.from_dict(r["params"]) for r in runs]
        local = run_members(members, sim_workdir, executor=serial_executor)
        for r, loc in zip(runs, local, strict=True):
            assert r["kpis"]["total"] == loc.result.kpis.total
            assert r["kpis"]["wwtp"] == loc.result.kpis.wwtp
    finally:
        cluster.stop()
