"""Jobs in real worker processes: runs to completion, progress, cancel, a killed worker, the
run-off job, and the runner's restart rules."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import select

from backend.jobs import JobRunner
from backend.jobs.worker import execute
from backend.services.exports import event_forecast_file
from storage import repository as repo
from storage.db import make_engine, session_factory, upgrade
from storage.models import Run, Trace
from tests.backend.conftest import REF, Api, iso

V1 = "/api/v1"
pytestmark = pytest.mark.slow


def _wait_status(api: Api, job_id: int, wanted: str, timeout: float = 60.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = api.get(f"{V1}/jobs/{job_id}").json()
        if job["status"] == wanted:
            return job
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} never became {wanted}: {job}")


def _niceness(pid: int) -> int:
    return os.getpriority(os.PRIO_PROCESS, pid)


def test_uploaded_forecast_run_equals_the_synthetic_run(live_api: Api, network, sim_workdir):
    """An event's synthetic forecast uploaded as a file steers CC-MPC exactly as the built-in
    one does; progress is visible while it runs; KPIs, traces and tables come back over REST."""
    data = event_forecast_file(network, "oct2005", sim_workdir, "csv", bound=0.5)
    fc = live_api.post(f"{V1}/forecasts", files={"file": ("oct2005.csv", data)}).json()
    a = live_api.post(f"{V1}/runs", json={"controller": "ccmpc", "forecast_id": fc["id"]}).json()
    b = live_api.post(f"{V1}/runs", json={"controller": "ccmpc"}).json()
    seen = set()
    while True:
        job = live_api.get(f"{V1}/jobs/{a['id']}").json()
        if job["status"] == "running" and 0 < job["progress"] < 100:
            seen.add(round(job["sim_time"]))
        if job["status"] in ("done", "failed"):
            break
        time.sleep(0.1)
    assert job["status"] == "done", job
    assert seen, "no intermediate progress was visible"
    assert live_api.wait(b["id"])["status"] == "done"
    ra = live_api.get(f"{V1}/runs/{a['id']}").json()
    rb = live_api.get(f"{V1}/runs/{b['id']}").json()
    assert ra["kpis"]["total"] == pytest.approx(rb["kpis"]["total"], rel=1e-9)
    assert ra["kpis"]["cso"] == pytest.approx(rb["kpis"]["cso"], rel=1e-9)
    assert ra["kpis"]["wwtp"] == pytest.approx(rb["kpis"]["wwtp"], rel=1e-9)
    assert ra["timings"]["steps"] == 1151 and "V_T1" in ra["trace_names"]
    assert ra["attempts"] == 1 and ra["progress"] == 100.0

    full = live_api.get(
        f"{V1}/runs/{a['id']}/traces", params={"names": "V_T1,cso_T1", "max_points": 100000}
    ).json()
    assert full["downsampled"] is False and len(full["series"]["V_T1"]["values"]) == 1151
    small = live_api.get(
        f"{V1}/runs/{a['id']}/traces", params={"names": "V_T1", "max_points": 100}
    ).json()
    vt1, vs = np.array(full["series"]["V_T1"]["values"]), small["series"]["V_T1"]
    assert small["downsampled"] and len(vs["values"]) <= 100
    assert max(vs["values"]) == vt1.max() and min(vs["values"]) == vt1.min()  # peaks kept
    win = live_api.get(
        f"{V1}/runs/{a['id']}/traces",
        params={"names": "V_T1", "start": 86400, "end": 172800, "max_points": 100000},
    ).json()
    t = win["series"]["V_T1"]["t"]
    assert t[0] == 86400 and t[-1] == 172800 and len(t) == 289
    assert live_api.get(f"{V1}/runs/{a['id']}/traces", params={"names": "nope"}).status_code == 422

    cmp = live_api.get(f"{V1}/compare", params={"runs": f"{b['id']},{a['id']}"}).json()
    total = next(r for r in cmp["tables"]["cso"]["rows"] if r["label"] == "Total")
    assert total["values"] == pytest.approx([rb["kpis"]["total"], ra["kpis"]["total"]])


def test_cancel_a_running_job_and_a_killed_worker(live_api: Api) -> None:
    long = live_api.post(f"{V1}/runs", json={"event": "aug2000", "controller": "ccmpc"}).json()
    other = live_api.post(f"{V1}/runs", json={"event": "aug2000", "controller": "mpc"}).json()
    _wait_status(live_api, long["id"], "running")
    _wait_status(live_api, other["id"], "running")
    r = live_api.post(f"{V1}/jobs/{long['id']}/cancel")
    assert r.status_code == 200 and r.json()["cancel_requested"] is True
    assert _wait_status(live_api, long["id"], "cancelled", 20)["error"] == "cancelled while running"

    runner = live_api.app.state.runner
    pid = runner._active[other["id"]].process.pid
    # the worker runs at worker_nice (10) above the service's niceness: reads come first
    deadline = time.monotonic() + 10
    while _niceness(pid) == os.getpriority(os.PRIO_PROCESS, 0) and time.monotonic() < deadline:
        time.sleep(0.05)  # the child lowers its priority as it starts
    assert _niceness(pid) == min(19, os.getpriority(os.PRIO_PROCESS, 0) + 10)
    os.kill(pid, signal.SIGKILL)
    failed = _wait_status(live_api, other["id"], "failed", 20)
    assert failed["error"] == "worker process was killed by SIGKILL"
    with live_api.app.state.sessions() as s:
        ids = [long["id"], other["id"]]
        assert s.scalars(select(Trace).where(Trace.run_id.in_(ids))).all() == []
    # the service keeps serving and running jobs
    assert live_api.client.get(f"{V1}/health").json()["status"] == "ok"
    ok = live_api.post(f"{V1}/runs", json={"controller": "static"}).json()
    assert live_api.wait(ok["id"])["status"] == "done"
    # each attempt's files (the SWMM copies a killed worker left behind too) are removed
    jobs = Path(live_api.app.state.settings.work_path) / "jobs"
    deadline = time.monotonic() + 30  # removed as each job ends; a loaded machine is slower
    while any(jobs.iterdir()) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert list(jobs.iterdir()) == []


def test_rain_forecast_becomes_an_inflow_forecast(live_api: Api) -> None:
    rows = ["time,RG1,RG2,RG3,RG4"]
    for k in range(48):
        r = 8.0 if 12 <= k < 24 else 0.0
        rows.append(f"{iso(REF, 5 * k)},{r},{r},{r},{r}")
    up = live_api.post(
        f"{V1}/forecasts",
        files={"file": ("rain.csv", "\n".join(rows) + "\n", "text/csv")},
        params={"kind": "rain"},
    ).json()
    job = live_api.wait(up["job_id"])
    assert job["status"] == "done", job
    fc_id = int(job["result_url"].rsplit("/", 1)[1])
    inflow = live_api.get(f"{V1}/forecasts/{fc_id}").json()
    assert inflow["kind"] == "inflow" and inflow["parent_id"] == up["id"]
    assert inflow["source"] == "rain" and inflow["steps"] == 48
    data = live_api.get(f"{V1}/forecasts/{fc_id}/data").json()
    w2 = np.array(data["series"]["w2"]["mean"])
    assert w2[30] > 3 * w2[5] > 0  # the rain shows up as run-off after it starts
    assert live_api.get(f"{V1}/forecasts/{up['id']}").json()["kind"] == "rain"
    plan = live_api.post(
        f"{V1}/plans",
        json={
            "forecast_id": up["id"],
            "volumes": dict.fromkeys(("T1", "T2", "T3", "T4", "T5", "T6"), 0.0),
        },
    )
    assert plan.status_code == 201 and plan.json()["forecast_id"] == fc_id


# --- the runner's rules, without the HTTP layer -------------------------------------------------


@pytest.fixture
def db(db_url: str):
    """SQLite and PostgreSQL (tests/conftest.py ``db_url``)."""
    engine = make_engine(db_url)
    upgrade(engine)
    yield db_url, session_factory(engine)
    engine.dispose()


def _job(sessions, status: str, attempts: int, **kw) -> int:
    with sessions.begin() as s:
        run = repo.create_run(
            s, kind="run", controller="static", params={"event": "oct2005"}, event="oct2005"
        )
        run.status, run.attempts = status, attempts
        for k, v in kw.items():
            setattr(run, k, v)
        return run.id


def test_recover_requeues_once_then_fails_with_a_reason(db, tmp_path: Path) -> None:
    url, sessions = db
    first = _job(sessions, "running", 1)
    second = _job(sessions, "running", 2)
    done = _job(sessions, "done", 1)
    wanted_cancel = _job(sessions, "running", 1, cancel_requested=True)
    runner = JobRunner(url, sessions, workers=0, workdir=tmp_path / "w", max_attempts=2)
    assert runner.recover() == {"requeued": 1, "failed": 1}
    with sessions() as s:
        rows = {r.id: r for r in s.scalars(select(Run))}
    assert rows[first].status == "queued" and "re-queued" in rows[first].error
    assert rows[second].status == "failed"
    assert "interrupted" in rows[second].error and "attempt 2 of 2" in rows[second].error
    assert rows[done].status == "done"
    assert rows[wanted_cancel].status == "cancelled"


def test_a_stale_worker_writes_nothing(db, tmp_path: Path) -> None:
    """A worker of an earlier attempt (its job re-queued and claimed again) keeps nothing."""
    url, sessions = db
    job = _job(sessions, "running", 2, params={"event": "nope"})
    execute(url, job, str(tmp_path / "w"), attempt=1)  # fails (unknown event), but not its job
    with sessions() as s:
        run = s.get(Run, job)
        assert run.status == "running" and run.error is None
    execute(url, job, str(tmp_path / "w"), attempt=2)
    with sessions() as s:
        run = s.get(Run, job)
        assert run.status == "failed" and "unknown event 'nope'" in run.error


def test_claims_are_atomic(db, tmp_path: Path) -> None:
    url, sessions = db
    job = _job(sessions, "queued", 0)
    a = JobRunner(url, sessions, workers=1, workdir=tmp_path / "w")
    b = JobRunner(url, sessions, workers=1, workdir=tmp_path / "w")
    assert a._claim(job) == 1
    assert b._claim(job) is None
