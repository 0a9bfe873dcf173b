"""Faults: a SWMM error in a job (a broken .inp, a missing one, a step that fails half
way), and the database file locked by another process, short and long.

The other faults of the issue are tested where their machinery lives: a worker killed with
SIGKILL in test_jobs.py (``test_cancel_a_running_job_and_a_killed_worker``), the server killed
with SIGKILL and restarted in test_serve.py (``test_sigkill_during_a_run_then_restart``).

SWMM errors go through the real job path (the runner claims the row, a spawned worker process
runs it): the job's ``network`` parameter may name a network description file instead of a
shipped network, so a description whose ``inp`` is broken or missing needs no hook in the
service. A step that fails half way is injected into the worker process from outside: a
``sitecustomize`` on ``PYTHONPATH`` (set only for this test; spawned workers inherit the
environment) wraps the simulation's step function to raise SWMM's kind of failure at step N.
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import select

from solver.network import load_network
from storage import repository as repo
from storage.models import Run, Trace
from tests.backend.conftest import Api, forecast_bytes

V1 = "/api/v1"


def _network_file(tmp: Path, inp: Path) -> Path:
    """The shipped astlingen description with its model replaced by ``inp``."""
    import solver.network.shipped

    text = (Path(solver.network.shipped.__file__).parent / "astlingen.toml").read_text()
    assert 'inp = "pystorms:zeta"' in text
    out = tmp / f"{inp.stem}.toml"
    out.write_text(text.replace('inp = "pystorms:zeta"', f'inp = "{inp.as_posix()}"'))
    return out


def _queue(api: Api, network: str, controller: str = "static") -> int:
    """A run job as POST /runs makes it, on ``network``, then wake the runner."""
    with api.app.state.sessions.begin() as s:
        run = repo.create_run(
            s,
            kind="run",
            controller=controller,
            event="oct2005",
            params={"event": "oct2005", "controller": controller, "network": network},
        )
        run_id = run.id
    api.app.state.runner.notify()
    return run_id


def _nothing_kept(api: Api, run_id: int) -> dict[str, Any]:
    run = api.get(f"{V1}/runs/{run_id}").json()
    assert run["status"] == "failed"
    assert run["kpis"] is None and run["timings"] is None and run["trace_names"] == []
    with api.app.state.sessions() as s:
        assert s.scalars(select(Trace).where(Trace.run_id == run_id)).all() == []
        assert s.get(Run, run_id).result is None
    return run


@pytest.mark.slow
def test_swmm_errors_fail_the_job_with_swmms_message(live_api: Api, tmp_path: Path) -> None:
    zeta = load_network("astlingen").inp_path
    broken = tmp_path / "broken.inp"
    text = Path(zeta).read_text()
    assert "FLOW_ROUTING         DYNWAVE" in text
    broken.write_text(text.replace("DYNWAVE", "WARPDRIVE", 1))
    bad = _queue(live_api, str(_network_file(tmp_path, broken)))
    gone = _queue(live_api, str(_network_file(tmp_path, tmp_path / "missing.inp")))
    assert live_api.wait(bad)["status"] == "failed"
    assert live_api.wait(gone)["status"] == "failed"

    failed = _nothing_kept(live_api, bad)
    assert failed["error"].startswith("SimulationError: SWMM failed on ")
    assert "ERROR 205: invalid keyword WARPDRIVE" in failed["error"]  # SWMM's own words
    missing = _nothing_kept(live_api, gone)
    assert "SWMM model not found" in missing["error"] and "missing.inp" in missing["error"]
    # the service keeps serving and running jobs
    assert live_api.client.get(f"{V1}/health").json()["status"] == "ok"
    ok = live_api.post(f"{V1}/runs", json={"controller": "static"}).json()
    assert live_api.wait(ok["id"])["status"] == "done"


SITECUSTOMIZE = '''
"""Test-only fault injection (tests/backend/test_reliability.py): SWMM step N fails."""
import os

_STEP = os.environ.get("CCMPC_TEST_FAIL_AT_STEP")
if _STEP:
    import solver.swmm as _swmm

    _real = _swmm.advance
    _count = [0]

    def _advance(sim):
        _count[0] += 1
        if _count[0] == int(_STEP):
            err = Exception(f"ERROR 9999: injected failure at routing step {_STEP}")
            raise _swmm.SwmmFailure(err) from err
        return _real(sim)

    _swmm.advance = _advance
'''


@pytest.mark.slow
def test_a_failing_swmm_step_keeps_nothing_half_written(
    live_api: Api, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    inject = tmp_path / "inject"
    inject.mkdir()
    (inject / "sitecustomize.py").write_text(textwrap.dedent(SITECUSTOMIZE))
    path = [str(inject), *filter(None, [os.environ.get("PYTHONPATH")])]
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(path))
    monkeypatch.setenv("CCMPC_TEST_FAIL_AT_STEP", "700")  # of 1151: well into the event
    job = live_api.post(f"{V1}/runs", json={"controller": "mpc"}).json()["id"]
    progress = []
    while (j := live_api.get(f"{V1}/jobs/{job}").json())["status"] in ("queued", "running"):
        progress.append(j["progress"])
        time.sleep(0.1)
    assert j["status"] == "failed"
    assert "SWMM failed on" in j["error"] and "injected failure at routing step 700" in j["error"]
    assert max(progress) > 0  # it had written progress when the step failed
    _nothing_kept(live_api, job)
    monkeypatch.delenv("CCMPC_TEST_FAIL_AT_STEP")
    again = live_api.post(f"{V1}/runs", json={"controller": "static"}).json()["id"]
    assert live_api.wait(again)["status"] == "done"


# --- the database locked by another process -------------------------------------------------------

LOCKER = """
import sqlite3, sys, time
con = sqlite3.connect(sys.argv[1], isolation_level=None, timeout=30)
con.execute("BEGIN EXCLUSIVE")
print("locked", flush=True)
time.sleep(float(sys.argv[2]))
con.execute("COMMIT")
print("released", flush=True)
"""


class Locker:
    """Another process holding ``BEGIN EXCLUSIVE`` on the database file for ``seconds``."""

    def __init__(self, db: Path, seconds: float) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-c", LOCKER, str(db), str(seconds)],
            stdout=subprocess.PIPE,
            text=True,
        )
        assert self.proc.stdout is not None
        assert self.proc.stdout.readline().strip() == "locked"

    def released(self, timeout: float = 30) -> bool:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline().strip()
        self.proc.wait(timeout)
        return line == "released"

    def holding(self) -> bool:
        return self.proc.poll() is None


def test_database_locked_briefly_requests_wait(api: Api) -> None:
    db = api.app.state.settings.database
    lock = Locker(db, 1.5)  # shorter than the 5 s busy timeout
    # reads go on (WAL: a writer does not block readers)
    assert api.get(f"{V1}/forecasts").status_code == 200
    assert lock.holding()
    up = api.post(f"{V1}/forecasts", files={"file": ("a.csv", forecast_bytes(seed=1))})
    assert up.status_code == 201, up.text  # it waited for the lock instead of failing
    assert lock.released()
    run = api.post(f"{V1}/runs", json={"controller": "static"})
    assert run.status_code == 202
    assert api.get(f"{V1}/forecasts/{up.json()['id']}").status_code == 200
    assert api.get(f"{V1}/jobs/{run.json()['id']}").status_code == 200


def test_database_locked_long_503_then_the_retry_succeeds(
    api: Api, caplog: pytest.LogCaptureFixture
) -> None:
    """A lock longer than the busy timeout: the write waits 5 s, then answers 503 with
    Retry-After and keeps nothing; the same write succeeds once the lock is gone. A write sent
    while the lock has less than 5 s left waits and succeeds. Every accepted write is there."""
    db = api.app.state.settings.database
    upload = {"file": ("b.csv", forecast_bytes(seed=2))}
    lock = Locker(db, 7.0)
    with caplog.at_level(logging.WARNING, logger="ccmpc.service"):
        busy = api.post(f"{V1}/forecasts", files=upload)  # 5 s into a 7 s lock
        assert busy.status_code == 503, busy.text
        assert busy.headers["retry-after"] == "2"
        assert busy.json()["detail"] == "the database is busy; retry shortly"
        assert api.get(f"{V1}/forecasts").json()["total"] == 0  # reads still answer
        late = api.post(f"{V1}/runs", json={"controller": "static"})  # 2 s of lock left
    assert lock.released()
    assert api.count("forecasts") == 0  # nothing of the refused upload
    accepted_runs = [late.json()["id"]] if late.status_code == 202 else []
    assert late.status_code in (202, 503), late.text
    again = api.post(f"{V1}/forecasts", files=upload)
    assert again.status_code == 201 and again.json()["duplicate"] is False
    retry = api.post(f"{V1}/runs", json={"controller": "static"})
    assert retry.status_code == 202
    accepted_runs.append(retry.json()["id"])
    # every accepted write is there, and the log names the cause but no token
    assert [f["id"] for f in api.get(f"{V1}/forecasts").json()["items"]] == [again.json()["id"]]
    assert sorted(r["id"] for r in api.get(f"{V1}/runs").json()["items"]) == accepted_runs
    assert any("database is locked" in r.getMessage() for r in caplog.records)
    secret = api.write["Authorization"].split()[1]
    assert all(secret not in r.getMessage() for r in caplog.records)


def test_an_upload_waiting_for_the_database_does_not_stall_others(api: Api) -> None:
    """The upload route is async: its parsing and commit run in a worker thread, so while it
    waits for a locked database (up to the busy timeout) the event loop answers everyone else.
    (Run on the loop, one waiting upload froze the whole service for up to 5 s.)"""
    import threading

    lock = Locker(api.app.state.settings.database, 2.0)
    result: dict[str, Any] = {}

    def upload() -> None:
        result["r"] = api.post(f"{V1}/forecasts", files={"file": ("c.csv", forecast_bytes())})

    writer = threading.Thread(target=upload)
    writer.start()
    time.sleep(0.3)  # the upload is waiting for the lock now
    answered_meanwhile = 0
    while writer.is_alive() and answered_meanwhile < 5:
        assert api.get(f"{V1}/forecasts").status_code == 200
        answered_meanwhile += writer.is_alive()
    writer.join(30)
    assert lock.released()
    assert result["r"].status_code == 201
    assert answered_meanwhile == 5
