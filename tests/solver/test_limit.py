"""The floor on a constructed all-open series computed by hand, and ``ccmpc limit`` end to end
on the theta network."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from backend.cli import app
from solver.limit import AllOpen, distance, floor_of


def test_floor_by_hand() -> None:
    # 6 steps of 100 s; the plant takes at most 0.5 m3/s, reached in steps 2-4
    wwtp = np.array([0.1, 0.3, 0.5, 0.5, 0.499, 0.2])
    a = np.array([0.0, 0.2, 1.0, 1.0, 0.0, 0.1])  # spills below capacity in steps 1 and 5
    b = np.array([0.05, 0.0, 0.0, 0.3, 0.0, 0.0])  # spills below capacity in step 0
    run = AllOpen(100.0, wwtp, {"A": a, "B": b})
    f = floor_of(run, "net", "ev", tolerance=0.01)
    # all-open total: (0.2 + 1 + 1 + 0.1 + 0.05 + 0.3) * 100 = 265 m3
    assert run.total == pytest.approx(265.0)
    assert f.capacity == 0.5
    # below 0.495 m3/s: steps 0, 1, 5 (step 4 at 0.499 counts as at capacity)
    assert f.by_structure == pytest.approx({"A": 30.0, "B": 5.0})
    assert f.avoidable == pytest.approx(35.0)
    assert f.floor == pytest.approx(230.0)
    assert f.floor_pct == pytest.approx(-100 * 35 / 265)
    assert f.steps_below == 3
    # without tolerance step 4 is below capacity too (it spills nothing)
    assert floor_of(run, "net", "ev", tolerance=0.0).avoidable == pytest.approx(35.0)
    # a given capacity: 0.3 puts steps 1-4 at capacity -> only steps 0 and 5 count
    assert floor_of(run, "net", "ev", capacity=0.3).avoidable == pytest.approx(15.0)
    assert distance(240.0, f) == pytest.approx({"to_floor": 10.0, "to_floor_pct": 100 / 23})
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
