"""Scenario families (the paper's experiments), generic grids, and running them in parallel.

The paper changes one parameter at a time from the baseline CC-MPC (gamma 0.9, bound p 0.5,
scale a 1.0, offset b 0) and compares against the deterministic MPC with a perfect forecast (the
reference, the first member of every family here). Members per family:

========  =====  =============================================================================
family    count  members (after the reference "MPC": controller mpc, scale 1, offset 0)
========  =====  =============================================================================
gamma     6      CC-MPC gamma 1.0, 0.9, 0.8, 0.7, 0.6
bound     4      CC-MPC p 0.25, 0.5, 0.75
scale     10     MPC and CC-MPC for a 0.8, 0.9, 1.1, 1.2, and CC-MPC a 1.0. The MPC with a 1.0
                 *is* the reference, so it is not run twice: 5 x 2 scenarios = 10 members. The
                 paper's Table 7 prints "MPC 0%" in the middle; here it is the first column.
offset    8      CC-MPC b 0, then MPC and CC-MPC for b 0.005, 0.02, 0.1 (MPC b 0 = reference)
paper     22     the four families share the reference and the baseline CC-MPC (gamma 0.9 = p 0.5
                 = a 1.0 = b 0): 28 members, 22 distinct runs, each run once
========  =====  =============================================================================

Parameters not varied by a family (event, horizon, seed, network, and the baseline gamma, bound,
scale and offset) come from a ``base`` :class:`RunParams`; its defaults are the paper's baseline.

Execution: :func:`run_members` fans the runs out to an :data:`Executor`. The default runs every
member in its own spawned worker process (pyswmm allows one open simulation per process); a
failed member is recorded with its error text and never stops the sweep.
"""

from __future__ import annotations

import itertools
import multiprocessing
import os
import threading
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, Protocol, TypeVar

from solver.report import Report, Scenario, build_report, controller_label
from solver.simulation import RunParams, SimulationResult, run

T = TypeVar("T")
R = TypeVar("R")

FAMILY_NAMES: tuple[str, ...] = ("gamma", "bound", "scale", "offset")
ALL_FAMILIES: tuple[str, ...] = (*FAMILY_NAMES, "paper")

GAMMAS: tuple[float, ...] = (1.0, 0.9, 0.8, 0.7, 0.6)
BOUNDS: tuple[float, ...] = (0.25, 0.5, 0.75)
SCALES: tuple[float, ...] = (0.8, 0.9, 1.0, 1.1, 1.2)
OFFSETS: tuple[float, ...] = (0.0, 0.005, 0.02, 0.1)

TITLES = {
    "gamma": "CC-MPC with various probability confidence levels gamma",
    "bound": "CC-MPC with various uncertainty bounds p",
    "scale": "MPC and CC-MPC with scaled forecast bias a (E = a * actual)",
    "offset": "MPC and CC-MPC with offset forecast bias b (E = actual + b, m3/s)",
}


# --- families ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Member:
    """One scenario of a family: its column label and the run behind it."""

    label: str
    params: RunParams


@dataclass(frozen=True)
class Family:
    name: str
    title: str
    members: tuple[Member, ...]  # members[0] is the reference

    @property
    def reference(self) -> Member:
        return self.members[0]

    @property
    def params(self) -> list[RunParams]:
        return [m.params for m in self.members]


def _pct(x: float) -> str:
    return f"{round(x * 100.0, 6):g}%"


def reference_params(base: RunParams) -> RunParams:
    """The deterministic MPC with a perfect forecast: scale 1, offset 0."""
    return replace(base, controller="mpc", scale=1.0, offset=0.0)


def family(name: str, base: RunParams | None = None) -> Family:
    """One of the paper's experiment families (``gamma``, ``bound``, ``scale``, ``offset``)."""
    base = base if base is not None else RunParams()
    ref = reference_params(base)
    cc = replace(base, controller="ccmpc")
    members: list[Member]
    if name == "gamma":
        members = [Member("MPC", ref)]
        members += [Member(f"CC-MPC {_pct(g)}", replace(cc, gamma=g)) for g in GAMMAS]
    elif name == "bound":
        members = [Member("MPC", ref)]
        members += [Member(f"CC-MPC {_pct(p)}", replace(cc, bound=p)) for p in BOUNDS]
    elif name == "scale":
        members = [Member(f"MPC {_pct(0.0)}", ref)]
        for a in SCALES:
            tag = _pct(a - 1.0)
            if a != 1.0:
                members.append(Member(f"MPC {tag}", replace(ref, scale=a)))
            members.append(Member(f"CC-MPC {tag}", replace(cc, scale=a, offset=0.0)))
    elif name == "offset":
        members = [Member("MPC", ref)]
        for b in OFFSETS:
            if b != 0.0:
                members.append(Member(f"MPC {b:g}", replace(ref, offset=b)))
            members.append(Member(f"CC-MPC {b:g}", replace(cc, scale=1.0, offset=b)))
    else:
        raise ValueError(f"unknown family {name!r}; choose one of {', '.join(ALL_FAMILIES)}")
    return Family(name, TITLES[name], tuple(members))


def families(name: str, base: RunParams | None = None) -> list[Family]:
    """``[family(name)]``, or all four families for ``"paper"``."""
    if name == "paper":
        return [family(n, base) for n in FAMILY_NAMES]
    return [family(name, base)]


def distinct(params: Sequence[RunParams]) -> list[RunParams]:
    """The runs in first-seen order, each identical parameter set once."""
    return list(dict.fromkeys(params))


def grid(base: RunParams, **axes: Sequence[Any]) -> list[RunParams]:
    """The Cartesian product of ``axes`` (RunParams fields) over ``base``; last axis fastest.

    >>> len(grid(RunParams(), controller=["mpc", "ccmpc"], scale=[0.8, 1.0, 1.2]))
    6
    """
    names = {f.name for f in fields(RunParams)}
    for key, values in axes.items():
        if key not in names:
            raise ValueError(f"unknown grid axis {key!r}; RunParams fields: {', '.join(names)}")
        if isinstance(values, str) or not isinstance(values, Sequence):
            raise ValueError(f"grid axis {key!r} must be a list of values, got {values!r}")
        if len(values) == 0:
            raise ValueError(f"grid axis {key!r} is empty")
    keys = list(axes)
    return [
        replace(base, **dict(zip(keys, combo, strict=True)))
        for combo in itertools.product(*(axes[k] for k in keys))
    ]


def describe(params: RunParams, vary: Sequence[str] = ()) -> str:
    """A column label for any run: controller plus the named fields, e.g. ``CC-MPC a=0.8``."""
    short = {"bound": "p", "scale": "a", "offset": "b", "horizon": "N"}
    parts = [controller_label(params.controller)]
    parts += [f"{short.get(k, k)}={getattr(params, k)}" for k in vary if k != "controller"]
    return " ".join(parts)


def grid_family(base: RunParams, name: str = "grid", **axes: Sequence[Any]) -> Family:
    """A user-defined :func:`grid` as a family: the reference MPC first, then the grid members
    labelled by the axes they vary (the reference is not repeated if the grid contains it)."""
    ref = reference_params(base)
    runs = distinct([ref, *grid(base, **axes)])
    members = [Member("MPC (perfect)", ref)]
    members += [Member(describe(p, list(axes)), p) for p in runs[1:]]
    return Family(name, f"Grid over {', '.join(axes) or 'nothing'}", tuple(members))


# --- execution ---------------------------------------------------------------------------------


class Executor(Protocol):
    """Runs ``fn`` on every item and yields ``(index, result)`` as each one finishes.

    ``result`` is what ``fn`` returned, or the exception that kept it from returning (a crashed
    worker, a result that could not be sent back). Any order; every index exactly once. A
    dask.distributed executor is ``client.map`` + ``as_completed`` behind this signature.
    """

    def __call__(
        self, fn: Callable[[T], R], items: Sequence[T]
    ) -> Iterator[tuple[int, R | BaseException]]: ...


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


class _Serialized:
    """Runs ``fn`` under a per-process lock: a dask worker with several threads still runs one
    SWMM simulation at a time (pyswmm allows one open simulation per process)."""

    _lock = threading.Lock()

    def __init__(self, fn: Callable[[T], R]) -> None:
        self.fn = fn

    def __call__(self, item: T) -> R:
        with _Serialized._lock:
            return self.fn(item)


def dask_executor(address: str, *, timeout: float = 30.0) -> Executor:
    """Run the items as tasks on the dask.distributed cluster at ``address``
    (``tcp://host:8786``); yields results as they finish.

    Tasks are pure functions of their item (``pure=False`` only so that equal items still run),
    so when a worker is lost its tasks are re-run elsewhere by the scheduler and every item
    still yields exactly once. Workers should run one thread each (``dask worker --nthreads 1``);
    with more, :class:`_Serialized` keeps SWMM runs in one process one at a time.
    """

    def execute(
        fn: Callable[[T], R], items: Sequence[T]
    ) -> Iterator[tuple[int, R | BaseException]]:
        if not items:
            return
        from distributed import Client, as_completed

        with Client(address, timeout=timeout) as client:
            futures = client.map(_Serialized(fn), list(items), pure=False)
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
    if spec.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
        return dask_executor(spec)
    raise ValueError(f"executor must be 'local' or a dask scheduler address (tcp://host:port), "
                     f"got {spec!r}")


def serial_executor(
    fn: Callable[[T], R], items: Sequence[T]
) -> Iterator[tuple[int, R | BaseException]]:
    """Everything in this process, one after the other (sequential pyswmm runs are fine)."""
    for i, it in enumerate(items):
        try:
            yield i, fn(it)
        except Exception as exc:  # recorded as the member's failure
            yield i, exc


@dataclass
class MemberResult:
    """The outcome of one run: a result, or the error that stopped it."""

    params: RunParams
    result: SimulationResult | None = None
    error: str | None = None
    traceback: str | None = None

    @property
    def ok(self) -> bool:
        return self.result is not None


def _run_task(task: tuple[RunParams, str]) -> MemberResult:
    """Worker entry point (module level so spawned processes can import it)."""
    params, workdir = task
    try:
        return MemberResult(params, result=run(params, Path(workdir)))
    except Exception as exc:  # a failed member must not crash the sweep
        return MemberResult(
            params, error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc()
        )


def run_members(
    members: Sequence[RunParams],
    workdir: str | Path,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    executor: Executor | None = None,
) -> list[MemberResult]:
    """Run every member (each in its own worker process by default); results in member order.

    ``progress(done, total)`` is called once at the start and after every finished member.
    ``workdir`` is shared by all members: :func:`solver.simulation.run` names its SWMM copies
    uniquely per process and writes the perfect-forecast cache atomically, so the cache of an
    event is computed by the first members and reused by the rest.
    """
    execute = executor if executor is not None else process_executor(workers)
    tasks = [(p, str(workdir)) for p in members]
    out: list[MemberResult | None] = [None] * len(tasks)
    total = len(tasks)
    if progress is not None:
        progress(0, total)
    for done, (i, res) in enumerate(execute(_run_task, tasks), start=1):
        if isinstance(res, BaseException):
            msg = f"{type(res).__name__}: {res}" if str(res) else type(res).__name__
            res = MemberResult(members[i], error=f"worker failed: {msg}")
        out[i] = res
        if progress is not None:
            progress(done, total)
    return [
        r if r is not None else MemberResult(members[i], error="no result from the executor")
        for i, r in enumerate(out)
    ]


@dataclass
class FamilyResult:
    family: Family
    results: list[MemberResult]  # aligned with family.members

    def report(self) -> Report:
        return family_report(self.family, self.results)

    @property
    def failed(self) -> list[tuple[Member, MemberResult]]:
        return [(m, r) for m, r in zip(self.family.members, self.results, strict=True) if not r.ok]


def run_families(
    fams: Sequence[Family],
    workdir: str | Path,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    executor: Executor | None = None,
) -> list[FamilyResult]:
    """Run the distinct runs of all families once and hand each family its results."""
    runs = distinct([p for f in fams for p in f.params])
    results = run_members(runs, workdir, workers=workers, progress=progress, executor=executor)
    by_params = dict(zip(runs, results, strict=True))
    return [FamilyResult(f, [by_params[p] for p in f.params]) for f in fams]


def family_report(fam: Family, results: Sequence[MemberResult]) -> Report:
    """The paper-style tables of one family (its reference is the first column)."""
    scenarios = []
    for member, res in zip(fam.members, results, strict=True):
        sim = res.result
        scenarios.append(
            Scenario(
                label=member.label,
                controller=member.params.controller,
                kpis=sim.kpis if sim is not None else None,
                params=member.params.to_dict(),
                timings=dict(sim.timings) if sim is not None else {},
                error=res.error,
            )
        )
    return build_report(scenarios, title=fam.title)
