"""The job runner: queued jobs from the database, each in its own worker process.

Jobs are rows of ``runs`` (kinds ``run`` and ``runoff``) written and committed before they run,
so the database is the queue and survives a restart:

- a dispatcher thread claims queued jobs (an atomic ``UPDATE ... WHERE status = 'queued'``, so
  two runners on one database never take the same job), up to ``workers`` at a time, oldest
  first, and starts a fresh spawned process for each (one SWMM simulation per process), at the
  niceness ``worker_nice`` (default 10: the service's requests and its operations loop come
  before the SWMM runs when they compete for the CPU; a job alone still gets a whole core);
- the worker writes progress while it runs and its result in one transaction at the end
  (:mod:`backend.jobs.worker`); it only writes while the row is still running under *its* attempt
  number, so a stale worker can never overwrite a re-run;
- a worker that dies (killed, crashed) leaves its job failed with the exit reason;
- a cancel request kills the worker and marks the job cancelled;
- on start, jobs left ``running`` by a service that died are re-queued while they have attempts
  left (``max_attempts``), else marked failed with the reason; with several instances on one
  database only the jobs of instances that are gone: each job records the instance that claimed
  it (``runs.claimed_by``), each instance holds a lease it renews (:mod:`backend.jobs.leases`), and
  every ``lease_s / 3`` seconds each runner re-queues the jobs of instances whose lease expired
  (on start also those of instances of this host whose process has ended);
- on a clean stop, running jobs are put back in the queue for the next start.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import os
import shutil
import signal
import time
from dataclasses import dataclass
from multiprocessing.process import BaseProcess
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from backend.jobs.leases import gone_locally
from backend.jobs.periodic import Periodic
from storage import repository as repo
from storage.models import RUNNER_KINDS, JobKind, RunStatus
from storage.repository import leases as lease_repo

log = logging.getLogger("ccmpc.jobs")


@dataclass
class _Active:
    run_id: int
    attempt: int
    process: BaseProcess
    workdir: Path  # this attempt's files; removed when the process has ended


def _exit_reason(code: int | None) -> str:
    if code is None:
        return "worker process did not end"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return f"worker process was killed by {name}"
    return f"worker process exited with code {code} without a result"


def _child(database_url: str, run_id: int, attempt: int, workdir: str, nice: int = 0) -> None:
    """Worker process entry: die with the service (Linux), lower its priority by ``nice``, then
    run the job."""
    with contextlib.suppress(Exception):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    if nice > 0:
        with contextlib.suppress(OSError):  # a platform without nice: run at the same priority
            os.nice(nice)
    from backend.jobs.worker import execute

    execute(database_url, run_id, workdir, attempt=attempt)


@dataclass
class _Remote:
    run_id: int
    attempt: int
    future: Any  # distributed.Future of backend.jobs.worker.remote_run
    warnings: list[str]


class JobRunner:
    def __init__(
        self,
        database_url: str,
        sessions: sessionmaker[Session],
        *,
        workers: int,
        workdir: Path,
        poll_s: float = 0.5,
        max_attempts: int = 2,
        executor: str | None = None,
        remote_inflight: int = 64,
        instance: str | None = None,
        lease_s: float = 30.0,
        nice: int = 0,
    ) -> None:
        self.database_url = database_url
        self.sessions = sessions
        self.workers = int(workers)
        self.workdir = Path(workdir)
        self.poll_s = float(poll_s)
        self.max_attempts = int(max_attempts)
        self._active: dict[int, _Active] = {}
        self._thread = Periodic("ccmpc-jobs", self.tick, self.poll_s)
        self._ctx = mp.get_context("spawn")
        # closed-loop runs go to a dask.distributed cluster when an address is configured
        # (run-off jobs stay local): the worker returns the result, this process stores it
        self.executor = executor if executor not in (None, "", "local") else None
        self.remote_inflight = int(remote_inflight)
        self._remote: dict[int, _Remote] = {}
        self._client: Any = None
        self.instance = instance  # this service instance's id (its jobs' runs.claimed_by)
        self.lease_s = float(lease_s)
        self.nice = int(nice)  # the worker processes' niceness (added to the service's)
        self._next_recover = 0.0  # time.monotonic() of the next look for orphaned jobs

    # --- lifecycle ------------------------------------------------------------------------

    def recover(self, starting: bool = True) -> dict[str, int]:
        """Resolve jobs left running by a service instance that is gone (``starting``: also
        those of this host's ended processes); returns counts by outcome."""
        out = {"requeued": 0, "failed": 0}
        with self.sessions.begin() as s:
            jobs = repo.running_jobs(s, lock=True)
            live = lease_repo.live_instances(s, [r.claimed_by for r in jobs if r.claimed_by])
            for run in jobs:
                owner = run.claimed_by
                if owner is not None and (
                    owner == self.instance
                    or (owner in live and not (starting and gone_locally(owner)))
                ):
                    continue  # a live instance's job (or this one's)
                if run.cancel_requested:
                    repo.set_status(
                        s, run, RunStatus.CANCELLED, error="cancelled (service restarted)"
                    )
                elif run.attempts < self.max_attempts:
                    repo.requeue(
                        s, run, f"the service stopped during attempt {run.attempts}; re-queued"
                    )
                    out["requeued"] += 1
                else:
                    repo.set_status(
                        s,
                        run,
                        RunStatus.FAILED,
                        error=(
                            f"interrupted: the service stopped while this job ran "
                            f"(attempt {run.attempts} of {self.max_attempts})"
                        ),
                    )
                    out["failed"] += 1
        if any(out.values()):
            log.info("recovered jobs of stopped instances: %s", out)
        return out

    def start(self) -> None:
        self.workdir.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(self.workdir / "jobs", ignore_errors=True)  # left by a killed service
        self.recover()
        if self.workers <= 0:
            return
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """Stop dispatching; running jobs are killed and put back in the queue."""
        self._thread.stop(timeout)
        for act in list(self._active.values()):
            act.process.kill()
            act.process.join(timeout)
            shutil.rmtree(act.workdir, ignore_errors=True)
            self._requeue(act.run_id, act.attempt)
        self._active.clear()
        for rem in list(self._remote.values()):
            rem.future.cancel()
            self._requeue(rem.run_id, rem.attempt)
        self._remote.clear()
        if self._client is not None:
            self._client.close()
            self._client = None

    def _requeue(self, run_id: int, attempt: int) -> None:
        with self.sessions.begin() as s:
            repo.requeue_attempt(s, run_id, attempt, "the service stopped; re-queued")

    def notify(self) -> None:
        """New jobs were queued: look now instead of at the next poll."""
        self._thread.wake()

    @property
    def alive(self) -> bool:
        return self.workers <= 0 or self._thread.running

    @property
    def last_error(self) -> str | None:
        """The error of the last tick (the database may be busy for a while), None if it went."""
        return self._thread.last_error

    @property
    def running(self) -> list[int]:
        return sorted([*self._active, *self._remote])

    # --- the loop -------------------------------------------------------------------------

    def tick(self) -> None:
        if self.instance is not None and time.monotonic() >= self._next_recover:
            self._next_recover = time.monotonic() + self.lease_s / 3
            self.recover(starting=False)  # jobs of instances that stopped meanwhile
        self._reap()
        self._cancel()
        if self.executor is not None:
            self._reap_remote()
            self._dispatch_remote()
        self._dispatch()

    def _reap(self) -> None:
        for run_id, act in list(self._active.items()):
            if act.process.is_alive():
                continue
            act.process.join()
            code = act.process.exitcode
            del self._active[run_id]
            shutil.rmtree(act.workdir, ignore_errors=True)
            self._fail(run_id, act.attempt, _exit_reason(code))

    def _cancel(self) -> None:
        if not self._active:
            return
        with self.sessions() as s:
            wanted = repo.cancel_requested(s, self._active)
        for run_id in wanted:
            act = self._active.pop(run_id)
            act.process.kill()
            act.process.join(5.0)
            shutil.rmtree(act.workdir, ignore_errors=True)
            with self.sessions.begin() as s:
                repo.cancel_running(s, run_id, "cancelled while running")

    def _dispatch(self) -> None:
        free = self.workers - len(self._active)
        if free <= 0:
            return
        kinds = [JobKind.RUNOFF] if self.executor is not None else list(RUNNER_KINDS)
        with self.sessions() as s:
            ids = repo.queued_ids(s, kinds, free)
        for run_id in ids:
            attempt = self._claim(run_id)
            if attempt is None:
                continue
            jobdir = self._jobdir(run_id, attempt)
            proc = self._ctx.Process(
                target=_child,
                args=(self.database_url, run_id, attempt, str(jobdir), self.nice),
                name=f"ccmpc-job-{run_id}",
                daemon=True,
            )
            proc.start()
            self._active[run_id] = _Active(run_id, attempt, proc, jobdir)
            log.info("job %s started (attempt %s, pid %s)", run_id, attempt, proc.pid)

    def _jobdir(self, run_id: int, attempt: int) -> Path:
        """A directory of its own for each attempt (a killed worker's SWMM files go with it),
        sharing the perfect-forecast cache of the work directory."""
        cache = self.workdir / "cache"
        cache.mkdir(parents=True, exist_ok=True)
        jobdir = self.workdir / "jobs" / f"{run_id}-{attempt}"
        shutil.rmtree(jobdir, ignore_errors=True)
        jobdir.mkdir(parents=True)
        (jobdir / "cache").symlink_to(cache.resolve(), target_is_directory=True)
        return jobdir

    def _claim(self, run_id: int) -> int | None:
        with self.sessions.begin() as s:
            return repo.claim(s, run_id, self.instance)

    # --- dask.distributed -----------------------------------------------------------------

    def _dask(self) -> Any:
        if self._client is None:
            from solver.studies import dask_client

            assert self.executor is not None  # only called for a dask executor
            self._client = dask_client(self.executor, timeout=10)
        return self._client

    def _dispatch_remote(self) -> None:
        free = self.remote_inflight - len(self._remote)
        if free <= 0:
            return
        with self.sessions() as s:
            ids = repo.queued_ids(s, [JobKind.RUN], free)
        if not ids:
            return
        from backend.jobs.worker import remote_run, run_forecast
        from solver.studies import Serialized

        client = self._dask()
        for run_id in ids:
            attempt = self._claim(run_id)
            if attempt is None:
                continue
            with self.sessions() as s:
                run = repo.get_run(s, run_id)
                assert run is not None
                params = dict(run.params)
                try:
                    forecast, warnings = run_forecast(self.sessions, run)
                except Exception as exc:
                    self._fail(run_id, attempt, f"{type(exc).__name__}: {exc}")
                    continue
            fut = client.submit(
                Serialized(_remote_call),
                (remote_run, params, forecast),
                pure=False,
                key=f"ccmpc-run-{run_id}-{attempt}",
            )
            self._remote[run_id] = _Remote(run_id, attempt, fut, warnings)
            log.info("job %s sent to %s (attempt %s)", run_id, self.executor, attempt)

    def _reap_remote(self) -> None:
        from backend.jobs.worker import store_result

        with self.sessions() as s:
            cancel = set(repo.cancel_requested(s, self._remote))
        for run_id, rem in list(self._remote.items()):
            if run_id in cancel:
                rem.future.cancel()
                del self._remote[run_id]
                with self.sessions.begin() as s:
                    repo.cancel_running(s, run_id, "cancelled while running")
                continue
            if not rem.future.done():
                continue
            del self._remote[run_id]
            try:
                result = rem.future.result()
            except Exception as exc:  # the run's error, or workers lost too often
                self._fail(run_id, rem.attempt, f"{type(exc).__name__}: {exc}")
                continue
            store_result(self.sessions, run_id, rem.attempt, result, rem.warnings)

    def _fail(self, run_id: int, attempt: int, reason: str) -> None:
        with self.sessions.begin() as s:
            repo.fail_attempt(s, run_id, attempt, reason)


def _remote_call(task: tuple[Any, dict[str, Any], Any]) -> Any:
    fn, params, forecast = task
    return fn(params, forecast)
