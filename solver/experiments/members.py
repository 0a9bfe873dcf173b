"""Running members and families: each run in an :data:`~solver.experiments.execute.Executor`,
a failed member recorded with its error text (it never stops the others), and the paper-style
tables of a family.
"""

from __future__ import annotations

import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from solver.experiments.execute import Executor, process_executor
from solver.experiments.families import Family, Member, distinct
from solver.params import RunParams
from solver.report import Report, Scenario, build_report
from solver.simulation import SimulationResult, run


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
