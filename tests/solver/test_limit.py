"""The floor on a constructed all-open series computed by hand, and ``ccmpc limit`` end to end
on the theta network."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from backend.cli import app
from solver.studies import AllOpen, bucket_spill, distance, floor_of


def test_floor_by_hand() -> None:
    # 6 steps of 100 s; the plant takes at most 0.5 m3/s, reached in steps 2-4; tank A
    # (a bucket of 50 m3, empty at the start), pipe CSO B upstream of it
    wwtp = np.array([0.1, 0.3, 0.5, 0.5, 0.499, 0.2])
    a = np.array([0.0, 0.2, 1.0, 1.0, 0.0, 0.1])  # spills below capacity in steps 1 and 5
    b = np.array([0.05, 0.0, 0.0, 0.3, 0.0, 0.0])  # spills below capacity in step 0
    storage = np.array([0.0, 10.0, 50.0, 50.0, 50.0, 20.0, 20.0])
    run = AllOpen(
        100.0, wwtp, {"A": a, "B": b}, tanks=frozenset({"A"}), storage=storage, max_storage=50.0
    )
    f = floor_of(run, "net", "ev", tolerance=0.01)
    # all-open total: (0.2 + 1 + 1 + 0.1 + 0.05 + 0.3) * 100 = 265 m3
    assert run.total == pytest.approx(265.0)
    assert f.capacity == 0.5 and f.upstream == pytest.approx(35.0)
    # into the tank per step: plant + spill + change of storage, m3/s
    into = wwtp + a + np.diff(storage) / 100.0
    assert run.tank_inflow() == pytest.approx(into)  # 0.2, 0.9, 1.5, 1.5, 0.199, 0.3
    # the bucket, greedy at 0.5 m3/s (50 m3 per step): 0 -> 0 -> 40 -> 50 (spill 90) ->
    # 50 (spill 100) -> 0 -> 0; all-open the tank spilled 230 m3
    assert bucket_spill(into, 0.5, 50.0, 0.0, 100.0) == pytest.approx(190.0)
    assert f.bucket == pytest.approx(190.0) and f.tanks_all_open == pytest.approx(230.0)
    assert f.floor == pytest.approx(35.0 + 190.0) and f.avoidable == pytest.approx(40.0)
    assert f.floor_pct == pytest.approx(-100 * 40 / 265)
    # a larger outlet or a larger bucket spills less; a full bucket at the start more
    assert bucket_spill(into, 1.0, 50.0, 0.0, 100.0) == pytest.approx(0.0 + 50.0)
    assert bucket_spill(into, 0.5, 500.0, 0.0, 100.0) == pytest.approx(0.0)
    assert bucket_spill(into, 0.5, 50.0, 50.0, 100.0) > 190.0
    # the earlier estimate: spilled below 0.495 m3/s, steps 0, 1, 5 (step 4 at 0.499 counts
    # as at capacity)
    assert f.by_structure == pytest.approx({"A": 30.0, "B": 5.0})
    assert f.below_capacity == pytest.approx(35.0) and f.steps_below == 3
    # a given capacity: 0.3 puts steps 1-4 at capacity -> only steps 0 and 5 count
    assert floor_of(run, "net", "ev", capacity=0.3).below_capacity == pytest.approx(15.0)
    assert distance(240.0, f) == pytest.approx({"to_floor": 15.0, "to_floor_pct": 100 * 15 / 225})
    with pytest.raises(ValueError, match="capacity"):
        floor_of(run, "net", "ev", capacity=0.0)


def test_cli_limit_on_theta(tmp_path: Path) -> None:
    out = tmp_path / "limit.json"
    res = CliRunner().invoke(
        app,
        [
            "limit",
            "--network",
            "theta",
            "--controllers",
            "static",
            "--json",
            str(out),
            "--workdir",
            str(tmp_path / "wd"),
        ],
    )
    assert res.exit_code == 0, res.output
    assert "Floor of model (theta)" in res.output
    assert "| To floor |" in res.output
    data = json.loads(out.read_text())
    floor = data["floor"]
    assert floor["floor"] == pytest.approx(floor["all_open"] - floor["avoidable"])
    labels = [r["label"] for r in data["runs"]]
    assert labels == ["Static", "Optimum"]
    static = data["runs"][0]
    # the all-open run of the floor and the static controller's run are the same run
    assert static["kpis"]["total"] == pytest.approx(floor["all_open"], abs=1e-6)
    assert static["to_floor"] == pytest.approx(static["kpis"]["total"] - floor["floor"])
    assert data["optimum"]["solves"] >= 1
    assert set(data["report"]["tables"]) == {"cso", "wwtp", "balance", "spills", "floor"}


def test_cli_limit_rejects_bad_options(tmp_path: Path) -> None:
    res = CliRunner().invoke(app, ["limit", "--network", "theta", "--capacity", "-1"])
    assert res.exit_code == 2
    assert "--capacity" in res.output
    res = CliRunner().invoke(app, ["limit", "--network", "theta", "--controllers", "nope"])
    assert res.exit_code == 2


def test_no_controller_goes_below_the_floor(network: Any, tmp_path: Path) -> None:
    """The bound holds on a real event: the all-open run and the MPC spill at least the floor,
    the pipe CSOs spill the same under both (the assumption behind it)."""
    from solver.plant import RunParams, run
    from solver.studies import event_floor

    f = event_floor(network, "oct2000", tmp_path / "floor")
    tanks = {t.name for t in network.tanks}
    for controller in ("static", "mpc"):
        k = run(RunParams(event="oct2000", controller=controller), tmp_path / controller).kpis
        assert k.total >= f.floor
        upstream = sum(v for name, v in k.cso.items() if name not in tanks)
        # the same to SWMM's routing noise (the MPC's plan shifts the pipe CSOs by ~2e-3 m3)
        assert upstream == pytest.approx(f.upstream, rel=1e-5)
        assert k.total - upstream >= f.bucket
    assert 0.0 < f.bucket < f.tanks_all_open and f.floor < f.all_open


def test_whole_event_optimum_on_astlingen(network: Any, tmp_path: Path) -> None:
    """The optimum over a whole Astlingen event (1,440 steps) is one solve at the first step
    whose plan is followed to the end; replayed in SWMM it spills no less than the floor. (Its
    MPC needs no stacked variance and no skip-rule rollout, which at that N would not fit in
    memory: the aug2000 optimum ran out of it.)"""
    from solver.studies import event_floor, event_optimum

    opt = event_optimum(network, "oct2000", tmp_path / "opt")
    traces = opt.result.traces
    solved = np.flatnonzero(np.asarray(traces["solved"], dtype=bool))
    assert solved[0] == 0
    assert opt.solves == len(solved) and opt.solves <= 2  # the window ends one step early
    floor = event_floor(network, "oct2000", tmp_path / "floor").floor
    assert opt.result.kpis.total >= floor
