"""Running members and families: each run in an :data:`~solver.studies.execute.Executor`,
a failed member recorded with its error text (it never stops the others), and the paper-style
tables of a family.

A :class:`MemberStore` keeps each finished member as one JSON file, written as the member
finishes, so a sweep that is interrupted or fails keeps what it finished; with ``resume`` the
members already in the store are read back instead of run again.
"""

from __future__ import annotations

import hashlib
import json
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from solver.evaluation import Report, Scenario, build_report, write_atomic
from solver.plant import RunParams, SimulationResult, json_safe, run
from solver.studies.execute import Executor, process_executor
from solver.studies.experiments import Family, Member, distinct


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


class StoreError(Exception):
    """A finished member could not be written to its :class:`MemberStore` file."""


class MemberStore:
    """Finished members, one JSON file each under ``root``, named by a hash of the member's
    parameters (:meth:`key`): a file written for other parameters is never read back for these.

    A file holds ``{"params": ..., "result": SimulationResult.to_dict()}`` (no traces) and is
    written atomically. Only members that succeeded are kept: a failed one is run again.
    """

    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    @staticmethod
    def key(params: RunParams) -> str:
        """``<controller>-<first 16 hex digits of the SHA-256 of the parameters' JSON>``."""
        text = json.dumps(json_safe(params.to_dict()), sort_keys=True)
        return f"{params.controller}-{hashlib.sha256(text.encode()).hexdigest()[:16]}"

    def path(self, params: RunParams) -> Path:
        return self.root / f"{self.key(params)}.json"

    def save(self, res: MemberResult) -> Path:
        """Keep a finished member (``res.ok``); returns its file. :class:`StoreError` if it
        cannot be written."""
        if res.result is None:
            raise ValueError("only a member with a result is kept")
        path = self.path(res.params)
        data = {"params": json_safe(res.params.to_dict()), "result": res.result.to_dict()}
        try:
            self.root.mkdir(parents=True, exist_ok=True)
            write_atomic(path, json.dumps(data, indent=1, allow_nan=False) + "\n")
        except OSError as exc:
            raise StoreError(f"cannot write {path}: {exc.strerror or exc}") from exc
        return path

    def load(self, params: RunParams) -> MemberResult | None:
        """The kept result of ``params``; ``None`` if there is none, or the file cannot be
        read or was written for other parameters."""
        try:
            data: Any = json.loads(self.path(params).read_text(encoding="utf-8"))
            if data["params"] != json_safe(params.to_dict()):
                return None
            return MemberResult(params, result=SimulationResult.from_dict(data["result"]))
        except (OSError, ValueError, KeyError, TypeError):
            return None


def run_members(
    members: Sequence[RunParams],
    workdir: str | Path,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    executor: Executor | None = None,
    store: MemberStore | None = None,
    resume: bool = False,
) -> list[MemberResult]:
    """Run every member (each in its own worker process by default); results in member order.

    ``progress(done, total)`` is called once at the start and after every finished member.
    ``workdir`` is shared by all members: :func:`solver.plant.simulation.run` names its SWMM copies
    uniquely per process and writes the perfect-forecast cache atomically, so the cache of an
    event is computed by the first members and reused by the rest.
    With a ``store`` every member that succeeds is saved there as soon as it finishes; with
    ``resume`` too, the members already in the store are read from it and not run (they count
    as done at the start).
    """
    total = len(members)
    out: list[MemberResult | None] = [None] * total
    if store is not None and resume:
        out = [store.load(p) for p in members]
    todo = [i for i, r in enumerate(out) if r is None]
    reused = total - len(todo)
    if progress is not None:
        progress(reused, total)
    if todo:
        execute = executor if executor is not None else process_executor(workers)
        tasks = [(members[i], str(workdir)) for i in todo]
        for done, (j, res) in enumerate(execute(_run_task, tasks), start=reused + 1):
            i = todo[j]
            if isinstance(res, BaseException):
                msg = f"{type(res).__name__}: {res}" if str(res) else type(res).__name__
                res = MemberResult(members[i], error=f"worker failed: {msg}")
            out[i] = res
            if store is not None and res.ok:
                store.save(res)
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
    store: MemberStore | None = None,
    resume: bool = False,
) -> list[FamilyResult]:
    """Run the distinct runs of all families once and hand each family its results
    (``store`` and ``resume``: see :func:`run_members`)."""
    runs = distinct([p for f in fams for p in f.params])
    results = run_members(
        runs,
        workdir,
        workers=workers,
        progress=progress,
        executor=executor,
        store=store,
        resume=resume,
    )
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
