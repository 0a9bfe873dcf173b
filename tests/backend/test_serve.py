"""The real service: `ccmpc serve` as a process on 127.0.0.1, driven over HTTP.

The first test walks the operator's path (token, upload, plan, two closed-loop runs, results);
the second kills the server with SIGKILL while a run is in progress and starts it again on the
same database.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.backend.served import Served, ccmpc

pytestmark = pytest.mark.slow


@pytest.fixture
def server(tmp_path: Path, sim_workdir: Path) -> Iterator[Served]:
    srv = Served(tmp_path, sim_workdir, workers=2)
    srv.start()
    yield srv
    srv.stop()


def _token(tmp: Path, scope: str = "write") -> str:
    r = ccmpc(
        "token", "create", "--name", "ops", "--scope", scope, "--db", str(tmp / "svc.db"), cwd=tmp
    )
    assert r.returncode == 0, r.stderr
    token = r.stdout.strip()
    assert token.startswith("ccmpc_") and "not shown again" in r.stderr
    return token


def _wait(client: httpx.Client, job: int, timeout: float = 120) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        j = client.get(f"/api/v1/jobs/{job}").json()
        if j["status"] in ("done", "failed", "cancelled"):
            return j
        time.sleep(0.3)
    raise AssertionError(f"job {job} did not finish: {j}")


def test_operator_path_over_http(server: Served, tmp_path: Path) -> None:
    token = _token(tmp_path)
    exported = ccmpc(
        "forecast",
        "export",
        "--event",
        "oct2005",
        "--out",
        "oct2005.csv",
        "--workdir",
        str(server.workdir),
        cwd=tmp_path,
    )
    assert exported.returncode == 0, exported.stderr
    h = {"Authorization": f"Bearer {token}"}
    with httpx.Client(base_url=server.url, headers=h, timeout=30) as c:
        assert httpx.get(f"{server.url}/api/v1/runs").status_code == 401
        assert httpx.get(f"{server.url}/docs").status_code == 200
        with (tmp_path / "oct2005.csv").open("rb") as f:
            up = c.post("/api/v1/forecasts", files={"file": ("oct2005.csv", f, "text/csv")})
        assert up.status_code == 201, up.text
        fc = up.json()["id"]
        state = {"T1": 100, "T2": 200, "T3": 500, "T4": 100, "T5": 50, "T6": 100}
        plan = c.post("/api/v1/plans", json={"volumes": state, "time": "2005-10-20T06:00:00Z"})
        assert plan.status_code == 201, plan.text
        assert set(plan.json()["settings"]) == {"V2", "V3", "V4", "V6"}
        jobs = {
            ctrl: c.post("/api/v1/runs", json={"controller": ctrl, "forecast_id": fc}).json()["id"]
            for ctrl in ("ccmpc", "mpc")
        }
        for ctrl, job in jobs.items():
            assert _wait(c, job)["status"] == "done", ctrl
        runs = {ctrl: c.get(f"/api/v1/runs/{job}").json() for ctrl, job in jobs.items()}
        for run in runs.values():
            assert run["kpis"]["total"] > 0 and run["kpis"]["wwtp"] > 0
            tr = c.get(f"/api/v1/runs/{run['id']}/traces", params={"names": "V_T2"}).json()
            assert len(tr["series"]["V_T2"]["values"]) == 1151
        # CC-MPC sends no more overflow to the receiving waters than MPC on this event and forecast
        assert runs["ccmpc"]["kpis"]["total"] <= runs["mpc"]["kpis"]["total"]
        listed = c.get("/api/v1/runs", params={"event": "oct2005"}).json()
        assert listed["total"] == 2


def test_sigkill_during_a_run_then_restart(server: Served, tmp_path: Path) -> None:
    token = _token(tmp_path)
    reader = _token(tmp_path, "read")
    revoked = _token(tmp_path, "read")
    assert (
        ccmpc("token", "revoke", "3", "--db", str(tmp_path / "svc.db"), cwd=tmp_path).returncode
        == 0
    )
    h = {"Authorization": f"Bearer {token}"}
    with httpx.Client(base_url=server.url, headers=h, timeout=30) as c:
        first = c.post("/api/v1/runs", json={"controller": "static"}).json()["id"]
        assert _wait(c, first)["status"] == "done"
        up = c.post("/api/v1/forecasts", files={"file": ("f.csv", _small_csv(), "text/csv")})
        assert up.status_code == 201
        state = dict.fromkeys(("T1", "T2", "T3", "T4", "T5", "T6"), 50.0)
        plan = c.post("/api/v1/plans", json={"volumes": state}).json()
        victim = c.post("/api/v1/runs", json={"event": "oct2000", "controller": "ccmpc"}).json()
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            j = c.get(f"/api/v1/jobs/{victim['id']}").json()
            if j["status"] == "running" and j["progress"] > 0:
                break
            time.sleep(0.1)
        assert j["status"] == "running", j
    server.kill()
    server.start()  # same database
    with httpx.Client(base_url=server.url, headers=h, timeout=30) as c:
        job = c.get(f"/api/v1/jobs/{victim['id']}").json()
        assert job["status"] in ("queued", "running")  # resolved: re-queued, never stuck
        done = _wait(c, victim["id"], 180)
        assert done["status"] == "done", done
        assert done["attempts"] == 2
        run = c.get(f"/api/v1/runs/{victim['id']}").json()
        assert run["kpis"]["total"] > 0 and run["timings"]["steps"] > 1000
        # everything from before the crash is still there
        assert c.get(f"/api/v1/runs/{first}").json()["status"] == "done"
        assert c.get("/api/v1/forecasts").json()["total"] == 1
        assert c.get("/api/v1/runs").json()["total"] == 2
        fc = up.json()["id"]
        assert c.get(f"/api/v1/forecasts/{fc}/raw").content == _small_csv()
        assert c.get("/api/v1/plans/latest").json()["settings"] == plan["settings"]
    # tokens: the write token above, a read token and a revoked one, as they were
    assert (
        httpx.get(
            f"{server.url}/api/v1/runs", headers={"Authorization": f"Bearer {reader}"}
        ).status_code
        == 200
    )
    assert (
        httpx.get(
            f"{server.url}/api/v1/runs", headers={"Authorization": f"Bearer {revoked}"}
        ).status_code
        == 401
    )
    listed = ccmpc("token", "list", "--db", str(tmp_path / "svc.db"), cwd=tmp_path).stdout
    assert len([ln for ln in listed.splitlines() if " ops" in ln]) == 3


def _small_csv() -> bytes:
    from tests.backend.conftest import forecast_bytes

    return forecast_bytes(steps=30)


def test_serve_writes_only_its_database_by_default(tmp_path: Path) -> None:
    """Without --workdir a run's SWMM files go to a temporary directory, removed on stop:
    the folder holds the database and the log only (no `svc.db.work/`)."""
    srv = Served(tmp_path, None, workers=1)
    srv.start()
    try:
        token = _token(tmp_path)
        h = {"Authorization": f"Bearer {token}"}
        with httpx.Client(base_url=srv.url, headers=h, timeout=30) as c:
            job = c.post("/api/v1/runs", json={"controller": "static"}).json()["id"]
            assert _wait(c, job)["status"] == "done"
    finally:
        srv.stop()
    assert srv.proc is not None and srv.proc.returncode == 0, srv.log.read_text()
    log = srv.log.read_text()
    work = Path(log.split("work folder ", 1)[1].split(",", 1)[0])
    assert work.parent == Path(tempfile.gettempdir()) and not work.exists()
    assert f"Database: {tmp_path / 'svc.db'}" not in log  # the service says it once, below
    assert f"(database {tmp_path / 'svc.db'}" in log
    assert sorted(p.name for p in tmp_path.iterdir()) == ["serve.log", "svc.db"]
