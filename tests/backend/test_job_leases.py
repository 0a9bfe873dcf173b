"""Restart recovery with several instances: a starting runner re-queues only the jobs of
instances that are gone (lease expired, none, or an ended process of this host), never those
of a live instance; a running runner takes over an instance's jobs once its lease expires."""

from __future__ import annotations

import os
import subprocess
import sys
from datetime import timedelta
from pathlib import Path

from sqlalchemy.orm import Session, sessionmaker

from backend.jobs import JobRunner
from backend.jobs.leases import Leases, gone_locally, new_instance_id
from storage import repository as repo
from storage.db import make_engine, session_factory, upgrade
from storage.models import Run, RunStatus, utcnow
from storage.repository import leases as lease_repo


def _running(sessions: sessionmaker[Session], owner: str | None) -> int:
    with sessions.begin() as s:
        run = repo.create_run(s, kind="run", controller="static", params={}, event="oct2005")
        run.status, run.attempts, run.claimed_by = RunStatus.RUNNING, 1, owner
        return run.id


def _ended_pid() -> str:
    """The process id of a process that has ended (likely not reused within a test)."""
    code = "import os; print(os.getpid())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return out.stdout.strip()


def test_recovery_keeps_live_instances_jobs(db_url: str, tmp_path: Path) -> None:
    engine = make_engine(db_url)
    upgrade(engine)
    sessions = session_factory(engine)
    with sessions.begin() as s:
        lease_repo.take(s, "instance:live", "live", 60)
        lease_repo.take(s, "instance:dead", "dead", 1, now=utcnow() - timedelta(seconds=5))
    ended = _ended_pid()
    gone_here = new_instance_id().replace(f":{os.getpid()}:", f":{ended}:")
    assert gone_locally(gone_here)
    with sessions.begin() as s:  # its lease still runs, but its process has ended
        lease_repo.take(s, "instance:" + gone_here, gone_here, 60)
    jobs = {o: _running(sessions, o) for o in ("live", "dead", gone_here, None)}
    runner = JobRunner(db_url, sessions, workers=0, workdir=tmp_path, instance="me", lease_s=3)
    assert runner.recover() == {"requeued": 3, "failed": 0}
    with sessions() as s:
        status = {o: s.get(Run, i).status for o, i in jobs.items()}
    assert status == {"live": "running", "dead": "queued", gone_here: "queued", None: "queued"}
    # the live instance stops renewing: a running runner takes its job over once it expires
    with sessions.begin() as s:
        s.get(Run, jobs["live"]).claimed_by = "live"
        lease_repo.take(s, "instance:live", "live", 1, now=utcnow() - timedelta(seconds=2))
    assert runner.recover(starting=False) == {"requeued": 1, "failed": 0}
    engine.dispose()


def test_leases_elect_one_leader_and_hand_over_on_stop(db_url: str) -> None:
    engine = make_engine(db_url)
    upgrade(engine)
    sessions = session_factory(engine)
    a, b = Leases(sessions, "a", 3.0), Leases(sessions, "b", 3.0)
    assert a.renew() and a.held()
    assert not b.renew() and not b.held()
    a.stop()  # gives the leader lease up
    assert not a.held() and b.renew() and b.held()
    with sessions() as s:
        assert lease_repo.holder_of(s, "leader") == "b"
        assert lease_repo.live_instances(s, ["a", "b"]) == {"b"}
    engine.dispose()


def test_leader_lease_of_an_ended_local_process_is_taken_at_once(db_url: str) -> None:
    engine = make_engine(db_url)
    upgrade(engine)
    sessions = session_factory(engine)
    ended = _ended_pid()
    gone_here = new_instance_id().replace(f":{os.getpid()}:", f":{ended}:")
    other_host = "elsewhere.example:" + ended + ":abc123"
    with sessions.begin() as s:  # a killed service's lease: 60 s still to run
        lease_repo.take(s, "leader", other_host, 60)
    me = Leases(sessions, new_instance_id(), 3.0)
    assert not me.renew()  # another host's process cannot be checked: wait for the expiry
    with sessions.begin() as s:
        lease_repo.release(s, "leader", other_host)
        lease_repo.take(s, "leader", gone_here, 60)
    assert me.renew() and me.held()
    with sessions() as s:
        assert lease_repo.holder_of(s, "leader") == me.instance
    engine.dispose()
