"""Experiment families, deduplication, grids, and running members in worker processes."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

import pytest

from solver.evaluation import KPIs
from solver.plant import RunParams, SimulationResult
from solver.studies import (
    FAMILY_NAMES,
    Family,
    MemberResult,
    MemberStore,
    distinct,
    families,
    family,
    family_report,
    grid,
    grid_family,
    process_executor,
    run_families,
    run_members,
    serial_executor,
)


def _values(fam: Family, attr: str, controller: str) -> list[Any]:
    return [getattr(m.params, attr) for m in fam.members[1:] if m.params.controller == controller]


def test_every_family_starts_with_the_perfect_forecast_mpc() -> None:
    for name in FAMILY_NAMES:
        ref = family(name).reference.params
        assert (ref.controller, ref.scale, ref.offset) == ("mpc", 1.0, 0.0)
        assert ref == family("gamma").reference.params  # the same run everywhere
        assert len(set(family(name).params)) == len(family(name).members)  # no duplicate run


def test_gamma_family() -> None:
    fam = family("gamma")
    assert len(fam.members) == 6
    assert [m.label for m in fam.members] == [
        "MPC",
        "CC-MPC 100%",
        "CC-MPC 90%",
        "CC-MPC 80%",
        "CC-MPC 70%",
        "CC-MPC 60%",
    ]
    assert _values(fam, "gamma", "ccmpc") == [1.0, 0.9, 0.8, 0.7, 0.6]
    assert {(m.params.bound, m.params.scale, m.params.offset) for m in fam.members} == {
        (0.5, 1.0, 0.0)
    }


def test_bound_family() -> None:
    fam = family("bound")
    assert len(fam.members) == 4
    assert [m.label for m in fam.members] == ["MPC", "CC-MPC 25%", "CC-MPC 50%", "CC-MPC 75%"]
    assert _values(fam, "bound", "ccmpc") == [0.25, 0.5, 0.75]
    assert {m.params.gamma for m in fam.members} == {0.9}


def test_scale_family_has_ten_members_with_the_reference_as_mpc_zero() -> None:
    fam = family("scale")
    # 5 values x (MPC, CC-MPC) = 10 scenarios; MPC a=1.0 is the reference, listed first.
    assert len(fam.members) == 10
    assert [m.label for m in fam.members] == [
        "MPC 0%",
        "MPC -20%",
        "CC-MPC -20%",
        "MPC -10%",
        "CC-MPC -10%",
        "CC-MPC 0%",
        "MPC 10%",
        "CC-MPC 10%",
        "MPC 20%",
        "CC-MPC 20%",
    ]
    assert _values(fam, "scale", "mpc") == [0.8, 0.9, 1.1, 1.2]
    assert _values(fam, "scale", "ccmpc") == [0.8, 0.9, 1.0, 1.1, 1.2]
    assert {m.params.offset for m in fam.members} == {0.0}


def test_offset_family() -> None:
    fam = family("offset")
    assert len(fam.members) == 8
    assert [m.label for m in fam.members] == [
        "MPC",
        "CC-MPC 0",
        "MPC 0.005",
        "CC-MPC 0.005",
        "MPC 0.02",
        "CC-MPC 0.02",
        "MPC 0.1",
        "CC-MPC 0.1",
    ]
    assert _values(fam, "offset", "mpc") == [0.005, 0.02, 0.1]
    assert _values(fam, "offset", "ccmpc") == [0.0, 0.005, 0.02, 0.1]
    assert {m.params.scale for m in fam.members} == {1.0}


def test_paper_shares_the_reference_and_the_baseline() -> None:
    fams = families("paper")
    assert [f.name for f in fams] == list(FAMILY_NAMES)
    members = [p for f in fams for p in f.params]
    assert len(members) == 6 + 4 + 10 + 8
    runs = distinct(members)
    # 1 reference + 5 gamma + 2 new bounds + 8 new scale runs + 6 new offset runs
    assert len(runs) == 22
    baseline = RunParams(controller="ccmpc")
    assert runs.count(baseline) == 1
    assert runs[0] == RunParams(controller="mpc")
    assert sum(baseline in f.params for f in fams) == 4


def test_base_params_carry_over() -> None:
    base = RunParams(event="aug2008", horizon=12, seed=3)
    for fam in families("paper", base):
        assert {(p.event, p.horizon, p.seed) for p in fam.params} == {("aug2008", 12, 3)}


def test_unknown_family() -> None:
    with pytest.raises(ValueError, match="unknown family 'nope'.*gamma, bound, scale, offset"):
        family("nope")


def test_grid() -> None:
    base = RunParams(event="oct2000")
    g = grid(base, controller=["mpc", "ccmpc"], scale=[0.8, 1.0, 1.2])
    assert [(p.controller, p.scale) for p in g] == [
        ("mpc", 0.8),
        ("mpc", 1.0),
        ("mpc", 1.2),
        ("ccmpc", 0.8),
        ("ccmpc", 1.0),
        ("ccmpc", 1.2),
    ]
    assert {p.event for p in g} == {"oct2000"}
    assert grid(base) == [base]
    with pytest.raises(ValueError, match="unknown grid axis 'gama'"):
        grid(base, gama=[0.9])
    with pytest.raises(ValueError, match="empty"):
        grid(base, gamma=[])
    with pytest.raises(ValueError, match="list of values"):
        grid(base, event="oct2005")


def test_grid_family_puts_the_reference_first() -> None:
    fam = grid_family(RunParams(), controller=["mpc", "ccmpc"], scale=[0.8, 1.0])
    assert [m.label for m in fam.members] == [
        "MPC (perfect)",
        "MPC a=0.8",
        "CC-MPC a=0.8",
        "CC-MPC a=1.0",
    ]
    assert fam.reference.params == family("gamma").reference.params


def _crash_on_one(x: int) -> int:
    if x == 1:
        os._exit(3)  # a worker dying hard, as a crash inside SWMM would
    return 10 * x


@pytest.mark.slow
def test_process_executor_survives_a_dead_worker() -> None:
    out = dict(process_executor(2)(_crash_on_one, [0, 1, 2]))
    assert out[0] == 0 and out[2] == 20
    assert isinstance(out[1], BrokenProcessPool)


def _fake_result(params: RunParams, total: float) -> SimulationResult:
    cso = {"T1": total}
    kpis = KPIs(cso=cso, river=total, creek=0.0, total=total, wwtp=1000.0 - total)
    return SimulationResult(params.to_dict(), kpis, {}, {"wall_s": 0.0})


def test_run_families_maps_deduplicated_results_back(tmp_path: Path) -> None:
    calls: list[RunParams] = []

    def executor(
        fn: Callable[[Any], MemberResult], items: Sequence[Any]
    ) -> Iterator[tuple[int, MemberResult | BaseException]]:
        for i, (params, _) in reversed(list(enumerate(items))):  # out of order on purpose
            calls.append(params)
            if params.gamma == 0.7:
                yield i, RuntimeError("boom")
            else:
                yield i, MemberResult(params, result=_fake_result(params, 100.0 * params.gamma))

    seen: list[tuple[int, int]] = []
    fams = families("paper")
    out = run_families(fams, tmp_path, executor=executor, progress=lambda d, t: seen.append((d, t)))
    assert len(calls) == 22 and seen[0] == (0, 22) and seen[-1] == (22, 22)
    for fr, fam in zip(out, fams, strict=True):
        assert [r.params for r in fr.results] == fam.params
    gamma = out[0]
    assert [r.ok for r in gamma.results] == [True, True, True, True, False, True]
    assert gamma.results[4].error == "worker failed: RuntimeError: boom"
    report = gamma.report()
    assert report.cso.columns[0] == "MPC" and report.scenarios[4].error is not None
    assert report.cso.value("Total", "CC-MPC 70%") is None
    # the reference (total 90) against CC-MPC 60% (total 60): less overflow, positive
    assert report.cso.value("Tot. %", "CC-MPC 60%") == pytest.approx(100 / 3)


def test_member_store_keeps_a_result_under_its_parameters(tmp_path: Path) -> None:
    store = MemberStore(tmp_path / "members")
    p = RunParams(bound=0.25, horizon=6)
    assert store.load(p) is None
    path = store.save(MemberResult(p, result=_fake_result(p, 42.0)))
    assert path.parent == store.root and path.name.startswith("ccmpc-")
    assert [q.name for q in store.root.iterdir()] == [path.name]  # no temporary file left
    back = store.load(p)
    assert back is not None and back.ok and back.result is not None
    assert back.result.kpis.total == 42.0 and back.params == p
    # every field is part of the key: another value is another file, never this one
    for change in (
        {"bound": 0.5},
        {"horizon": 7},
        {"seed": 1},
        {"event": "oct2000"},
        {"controller": "mpc"},
        {"outflow_limit": "orifice"},
    ):
        other = dataclasses.replace(p, **change)
        assert store.path(other) != path and store.load(other) is None
    path.write_text("{ cut short")  # an unreadable file is not a result
    assert store.load(p) is None
    with pytest.raises(ValueError, match="only a member with a result"):
        store.save(MemberResult(p, error="failed"))


def test_run_members_with_a_store_resumes(tmp_path: Path) -> None:
    ran: list[RunParams] = []

    def executor(
        fn: Callable[[Any], MemberResult], items: Sequence[Any]
    ) -> Iterator[tuple[int, MemberResult | BaseException]]:
        for i, (params, _) in enumerate(items):
            ran.append(params)
            if params.gamma == 0.7:
                yield i, RuntimeError("boom")
            else:
                yield i, MemberResult(params, result=_fake_result(params, 100.0 * params.gamma))

    store = MemberStore(tmp_path / "members")
    members = family("gamma").params
    first = run_members(members, tmp_path, executor=executor, store=store)
    assert [r.ok for r in first] == [True, True, True, True, False, True]
    assert len(list(store.root.iterdir())) == 5  # each success kept, the failure not
    ran.clear()
    seen: list[tuple[int, int]] = []
    again = run_members(
        members,
        tmp_path,
        executor=executor,
        store=store,
        resume=True,
        progress=lambda d, t: seen.append((d, t)),
    )
    assert [p.gamma for p in ran] == [0.7]  # only the member that is not kept
    assert seen == [(5, 6), (6, 6)]
    assert [r.params for r in again] == members
    assert [r.result.kpis.total if r.result else None for r in again] == [
        r.result.kpis.total if r.result else None for r in first
    ]


def test_family_report_labels_and_params() -> None:
    fam = family("bound")
    results = [MemberResult(p, result=_fake_result(p, 50.0)) for p in fam.params]
    rep = family_report(fam, results)
    assert rep.cso.columns == ("MPC", "CC-MPC 25%", "CC-MPC 50%", "CC-MPC 75%")
    assert rep.scenarios[1].params["bound"] == 0.25
    assert rep.scenarios[0].controller == "mpc"


def test_serial_executor_records_exceptions() -> None:
    def fn(x: int) -> float:
        return 1.0 / x

    out = list(serial_executor(fn, [2, 0]))
    assert out[0] == (0, 0.5) and isinstance(out[1][1], ZeroDivisionError)


@pytest.mark.slow
def test_run_members_in_worker_processes(tmp_path: Path) -> None:
    good = [RunParams(controller="static"), RunParams(controller="bc")]
    # an unknown event slipped past validation: the worker records the failure
    bad = dataclasses.replace(good[0], event="nosuchevent")
    seen: list[tuple[int, int]] = []
    out = run_members([*good, bad], tmp_path, workers=2, progress=lambda d, t: seen.append((d, t)))
    assert [r.params for r in out] == [*good, bad]
    assert out[0].ok and out[1].ok and not out[2].ok
    assert out[0].result is not None and out[1].result is not None
    assert out[0].result.params["controller"] == "static"
    assert out[1].result.params["controller"] == "bc"
    # throttling (bc) keeps more water in the tanks than fully open orifices (static)
    assert out[0].result.kpis.wwtp != out[1].result.kpis.wwtp
    assert out[2].error is not None and "nosuchevent" in out[2].error
    assert out[2].traceback and "Traceback" in out[2].traceback
    assert seen == [(0, 3), (1, 3), (2, 3), (3, 3)]
    # the same run again in this process gives the same numbers (deterministic)
    again = run_members(good[:1], tmp_path, executor=serial_executor)
    assert again[0].result is not None
    assert again[0].result.kpis.to_dict() == out[0].result.kpis.to_dict()
