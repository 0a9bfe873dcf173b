"""Sweeps on a real dask.distributed cluster: a scheduler and two workers on 127.0.0.1."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pytest

from solver.plant import RunParams
from solver.studies import dask_executor, process_executor, run_members

pytestmark = pytest.mark.slow
DASK = str(Path(sys.executable).parent / "dask")


class Cluster:
    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.file = tmp / "scheduler.json"
        self.procs: list[subprocess.Popen[bytes]] = []
        self.workers: list[subprocess.Popen[bytes]] = []

    def _spawn(self, *args: str) -> subprocess.Popen[bytes]:
        log = (self.tmp / f"dask-{len(self.procs)}.log").open("wb")
        p = subprocess.Popen([DASK, *args], stdout=log, stderr=subprocess.STDOUT, cwd=self.tmp)
        self.procs.append(p)
        return p

    def start(self, n_workers: int = 2) -> str:
        self._spawn(
            "scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            "0",
            "--no-dashboard",
            "--scheduler-file",
            str(self.file),
        )
        deadline = time.monotonic() + 60
        while not self.file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        self.address = json.loads(self.file.read_text())["address"]
        for _ in range(n_workers):
            self.workers.append(
                self._spawn(
                    "worker",
                    self.address,
                    "--nthreads",
                    "1",
                    "--no-nanny",
                    "--no-dashboard",
                    "--host",
                    "127.0.0.1",
                    "--local-directory",
                    str(self.tmp / "dask-worker"),
                )
            )
        from distributed import Client

        with Client(self.address, timeout=30) as c:
            c.wait_for_workers(n_workers, timeout=60)
        return self.address

    def stop(self) -> None:
        for p in reversed(self.procs):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in self.procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    """One cluster for the file (its start and stop took 5-18 s a test): the test that kills a
    worker comes last, and the other worker is left to it."""
    c = Cluster(tmp_path_factory.mktemp("dask"))
    c.start()
    yield c
    c.stop()


def test_members_equal_the_local_executor(cluster: Cluster, sim_workdir: Path) -> None:
    base = RunParams(event="oct2005", horizon=12)
    members = [
        replace(base, controller="static"),
        replace(base, controller="bc"),
        replace(base, controller="mpc"),
        replace(base, controller="ccmpc", gamma=0.8),
    ]
    on_dask = run_members(members, sim_workdir, executor=dask_executor(cluster.address))
    local = run_members(members, sim_workdir, executor=process_executor(2))
    for d, loc in zip(on_dask, local, strict=True):
        assert d.ok and loc.ok, (d.error, loc.error)
        assert d.params == loc.params
        assert d.result.kpis.to_dict() == loc.result.kpis.to_dict()
        assert d.result.timings["steps"] == loc.result.timings["steps"]
    # different members really differ (the comparison above is not trivially true)
    assert on_dask[0].result.kpis.total != on_dask[2].result.kpis.total


def test_a_killed_worker_loses_no_member(
    cluster: Cluster, sim_workdir: Path, tmp_path: Path
) -> None:
    from distributed import Client

    # the killed worker leaves its SWMM files behind: keep them out of the shared work
    # directory (whose tests check that runs clean up), sharing only its forecast cache
    workdir = tmp_path / "work"
    workdir.mkdir()
    (sim_workdir / "cache").mkdir(exist_ok=True)
    (workdir / "cache").symlink_to(sim_workdir / "cache", target_is_directory=True)

    members = [RunParams(event="oct2005", controller="ccmpc", gamma=g) for g in (0.6, 0.7, 0.8)]
    out: dict[str, object] = {}

    def sweep() -> None:
        out["results"] = run_members(members, workdir, executor=dask_executor(cluster.address))

    t = threading.Thread(target=sweep)
    t.start()
    killed = None
    with Client(cluster.address, timeout=30) as c:
        deadline = time.monotonic() + 60
        while killed is None and time.monotonic() < deadline:
            for addr, keys in c.processing().items():
                if keys:
                    pid = c.run(os.getpid, workers=[addr])[addr]
                    time.sleep(1.0)  # well into the run
                    os.kill(pid, signal.SIGKILL)
                    killed = pid
                    break
            time.sleep(0.1)
    assert killed is not None, "no worker ever ran a task"
    t.join(240)
    results = out["results"]
    assert [r.params for r in results] == members  # every member once, in order
    assert all(r.ok for r in results), [r.error for r in results]
    totals = {r.params.gamma: r.result.kpis.total for r in results}
    assert len(set(totals.values())) >= 2
