"""Where runs are executed: one protocol, three executors, and the one place that opens dask
clients.

An :data:`Executor` maps a function over items and yields ``(index, result)`` as each finishes.
:func:`process_executor` (the default) runs every item in its own spawned worker process
(pyswmm allows one open simulation per process); :func:`dask_executor` sends them to a
dask.distributed cluster; :func:`serial_executor` runs them here, one after the other.
:func:`executor_for` picks one from a command-line or settings value.
"""

from __future__ import annotations

import multiprocessing
import os
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import TYPE_CHECKING, Generic, Protocol, TypeVar

if TYPE_CHECKING:
    from distributed import Client

T = TypeVar("T")
R = TypeVar("R")

#: Address schemes of a dask.distributed scheduler.
DASK_SCHEMES: tuple[str, ...] = ("tcp://", "tls://", "inproc://", "ucx://")


class Executor(Protocol):
    """Runs ``fn`` on every item and yields ``(index, result)`` as each one finishes.

    ``result`` is what ``fn`` returned, or the exception that kept it from returning (a crashed
    worker, a result that could not be sent back). Any order; every index exactly once. A
    dask.distributed executor is ``client.map`` + ``as_completed`` behind this signature.
    """

    def __call__(
        self, fn: Callable[[T], R], items: Sequence[T]
    ) -> Iterator[tuple[int, R | BaseException]]: ...


# --- local worker processes ----------------------------------------------------------------------


def _pool_run(
    fn: Callable[[T], R],
    items: Sequence[T],
    indices: Sequence[int],
    workers: int,
    broken: list[int],
) -> Iterator[tuple[int, R | BaseException]]:
    """Run ``items[indices]`` in a fresh pool; indices lost to a dead worker go to ``broken``."""
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        max_tasks_per_child=1,
    )
    try:
        pending: dict[Future[R], int] = {pool.submit(fn, items[i]): i for i in indices}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                i = pending.pop(fut)
                exc = fut.exception()
                if isinstance(exc, BrokenProcessPool):
                    broken.append(i)
                else:
                    yield i, (exc if exc is not None else fut.result())
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def process_executor(workers: int | None = None) -> Executor:
    """One fresh spawned process per item (``max_tasks_per_child=1``), ``workers`` at a time.

    A worker that dies (a crash inside SWMM) breaks the whole pool; the items it took down with
    it are then retried one at a time, so only the item that crashes again is reported failed.
    """

    def execute(
        fn: Callable[[T], R], items: Sequence[T]
    ) -> Iterator[tuple[int, R | BaseException]]:
        if not items:
            return
        n = max(1, min(workers or os.cpu_count() or 1, len(items)))
        broken: list[int] = []
        yield from _pool_run(fn, items, range(len(items)), n, broken)
        for i in sorted(broken):
            again: list[int] = []
            yield from _pool_run(fn, items, [i], 1, again)
            if again:
                yield i, BrokenProcessPool("the worker process died (crashed twice)")

    return execute


def serial_executor(
    fn: Callable[[T], R], items: Sequence[T]
) -> Iterator[tuple[int, R | BaseException]]:
    """Everything in this process, one after the other (sequential pyswmm runs are fine)."""
    for i, it in enumerate(items):
        try:
            yield i, fn(it)
        except Exception as exc:  # recorded as the member's failure
            yield i, exc


# --- dask.distributed ----------------------------------------------------------------------------


class Serialized(Generic[T, R]):
    """Runs ``fn`` under a per-process lock: a dask worker with several threads still runs one
    SWMM simulation at a time (pyswmm allows one open simulation per process).

    Wrap every function sent to a dask worker that opens a SWMM simulation in it."""

    _lock = threading.Lock()

    def __init__(self, fn: Callable[[T], R]) -> None:
        self.fn = fn

    def __call__(self, item: T) -> R:
        with Serialized._lock:
            return self.fn(item)


def dask_client(address: str, *, timeout: float = 30.0, set_as_default: bool = False) -> Client:
    """A dask.distributed client of the scheduler at ``address`` (``tcp://host:8786``).

    The one place that connects to a cluster; the caller closes it (it is a context manager)."""
    from distributed import Client

    return Client(address, timeout=timeout, set_as_default=set_as_default)


def dask_executor(address: str, *, timeout: float = 30.0) -> Executor:
    """Run the items as tasks on the dask.distributed cluster at ``address``
    (``tcp://host:8786``); yields results as they finish.

    Tasks are pure functions of their item (``pure=False`` only so that equal items still run),
    so when a worker is lost its tasks are re-run elsewhere by the scheduler and every item
    still yields exactly once. Workers should run one thread each (``dask worker --nthreads 1``);
    with more, :class:`Serialized` keeps SWMM runs in one process one at a time.
    """

    def execute(
        fn: Callable[[T], R], items: Sequence[T]
    ) -> Iterator[tuple[int, R | BaseException]]:
        if not items:
            return
        from distributed import as_completed

        with dask_client(address, timeout=timeout, set_as_default=True) as client:
            futures = client.map(Serialized(fn), list(items), pure=False)
            index = {f.key: i for i, f in enumerate(futures)}
            for fut in as_completed(futures):
                i = index[fut.key]
                try:
                    yield i, fut.result()
                except Exception as exc:  # the task's error, or a worker lost too often
                    yield i, exc

    return execute


def executor_for(spec: str | None, workers: int | None = None) -> Executor:
    """``None`` or ``"local"``: local worker processes; ``tcp://...``: a dask cluster."""
    if spec is None or spec == "local":
        return process_executor(workers)
    if spec.startswith(DASK_SCHEMES):
        return dask_executor(spec)
    raise ValueError(
        f"executor must be 'local' or a dask scheduler address (tcp://host:port), got {spec!r}"
    )
