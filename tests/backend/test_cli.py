"""The ``ccmpc`` command line: bad input, simulate --json, sweep outputs, events."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

import backend.cli as cli
import solver.studies.members as members_mod
from solver.evaluation import KPIs, parse_csv
from solver.plant import RunParams, SimulationResult
from solver.studies import ALL_FAMILIES, FamilyResult, MemberResult, families
from solver.studies.cli import research

runner = CliRunner()


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Relative default paths (./results) land in tmp_path, never in the source tree."""
    monkeypatch.chdir(tmp_path)


BAD_INPUT = [
    (["simulate", "--event", "nosuch"], "--event", "oct2005"),
    (["simulate", "--controller", "pid"], "--controller", "ccmpc"),
    (["simulate", "--gamma", "1.5"], "--gamma", "(0, 1]"),
    (["simulate", "--gamma", "0"], "--gamma", "(0, 1]"),
    (["simulate", "--bound", "-0.1"], "--bound", ">= 0"),
    (["simulate", "--horizon", "0"], "--horizon", ">= 1"),
    (["sweep", "--family", "nosuch"], "--family", "paper"),
    (["sweep", "--family", "gamma", "--event", "nosuch"], "--event", "aug2008"),
    (["sweep", "--family", "gamma", "--horizon", "0"], "--horizon", ">= 1"),
    (["sweep", "--family", "gamma", "--workers", "0"], "--workers", "1"),
    (["simulate", "--outflow-limit", "cubic"], "--outflow-limit", "linear"),
    (["sweep", "--family", "gamma", "--outflow-limit", "cubic"], "--outflow-limit", "orifice"),
]


@pytest.mark.parametrize(("args", "option", "allowed"), BAD_INPUT)
def test_bad_input_is_a_usage_error_and_writes_nothing(
    tmp_path: Path, args: list[str], option: str, allowed: str
) -> None:
    out, work, js = tmp_path / "out", tmp_path / "work", tmp_path / "out.json"
    extra = ["--workdir", str(work)]
    extra += ["--json", str(js)] if args[0] == "simulate" else ["--out", str(out)]
    result = runner.invoke(cli.app, args + extra)
    assert result.exit_code == 2, result.output
    errors = [ln for ln in result.output.splitlines() if ln.startswith("Error:")]
    assert len(errors) == 1, result.output
    assert f"'{option}'" in errors[0] and allowed in errors[0]
    assert "Traceback" not in result.output
    assert not out.exists() and not work.exists() and not js.exists()
    assert list(tmp_path.iterdir()) == []


def test_family_choices_are_the_sweep_families() -> None:
    assert [f.value for f in research.FamilyName] == list(ALL_FAMILIES)


def test_sweep_requires_a_family() -> None:
    result = runner.invoke(cli.app, ["sweep"])
    assert result.exit_code == 2
    assert "--family" in result.output


@pytest.mark.slow
def test_simulate_static_writes_json(tmp_path: Path) -> None:
    js = tmp_path / "sub" / "out.json"
    work = tmp_path / "work"
    result = runner.invoke(
        cli.app, ["simulate", "--controller", "static", "--workdir", str(work), "--json", str(js)]
    )
    assert result.exit_code == 0, result.output
    data = json.loads(js.read_text())
    assert {"params", "kpis", "timings"} <= set(data)
    # the stored parameters record the resolved event (Astlingen's default)
    assert data["params"] == RunParams(controller="static", event="oct2005").to_dict()
    kpis = KPIs.from_dict(data["kpis"])
    assert list(kpis.cso) == ["T1", "T2", "T3", "T4", "T5", "T6", "P7", "P8", "P9", "P10"]
    assert kpis.total == pytest.approx(kpis.river + kpis.creek)
    assert kpis.wwtp > 0
    for key in ("wall_s", "solver_s", "swmm_s", "steps", "solves"):
        assert key in data["timings"]
    assert data["timings"]["solves"] == 0
    # the table printed on stdout carries the same total, as a whole number with separators
    assert f"| Total | {round(kpis.total):,} |" in result.stdout
    assert "Timings: wall" in result.stdout
    assert not any(p.suffix == ".inp" for p in work.iterdir())  # SWMM copies cleaned up


def _fake_family_results(fams: list, *_: object, **__: object) -> list[FamilyResult]:
    out = []
    for fam in fams:
        results = []
        for i, p in enumerate(fam.params):
            if i == 2:
                results.append(MemberResult(p, error="RuntimeError: solver failed"))
                continue
            total = 1000.0 + 10.0 * i
            kpis = KPIs(
                cso={"T1": total * 0.6, "T6": total * 0.4},
                river=total * 0.6,
                creek=total * 0.4,
                total=total,
                wwtp=50000.0 - total,
            )
            results.append(MemberResult(p, SimulationResult(p.to_dict(), kpis, {}, {})))
        out.append(FamilyResult(fam, results))
    return out


def test_sweep_writes_tables(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[dict] = []

    def fake(fams: list, workdir: Path, **kw: object) -> list[FamilyResult]:
        calls.append({"fams": [f.name for f in fams], "workdir": workdir, **kw})
        return _fake_family_results(fams)

    monkeypatch.setattr(members_mod, "run_families", fake)
    out = tmp_path / "res"
    result = runner.invoke(
        cli.app,
        ["sweep", "--family", "bound", "--workers", "3", "--horizon", "12", "--out", str(out)],
    )
    assert result.exit_code == 1, result.output  # one member failed
    assert calls[0]["fams"] == ["bound"] and calls[0]["workers"] == 3
    assert sorted(p.name for p in out.iterdir()) == [
        "bound.csv",
        "bound.json",
        "bound.md",
        "members",
    ]
    md = (out / "bound.md").read_text()
    assert "| Tank & Pipes | MPC | CC-MPC 25% | CC-MPC 50% | CC-MPC 75% |" in md
    assert "| Total | 1,000 | 1,010 | failed | 1,030 |" in md
    assert md.strip() in result.stdout
    assert "CC-MPC 50%: failed (RuntimeError: solver failed)" in result.output
    data = json.loads((out / "bound.json").read_text())
    assert data["family"] == "bound"
    assert [s["params"]["horizon"] for s in data["scenarios"]] == [12] * 4
    assert data["scenarios"][2]["error"] == "RuntimeError: solver failed"
    csv = parse_csv((out / "bound.csv").read_text())
    assert csv["cso"]["Total"] == [1000.0, 1010.0, None, 1030.0]
    assert csv["wwtp"]["Imp. %"][1] == pytest.approx(-10 / 49000 * 100)


def test_sweep_paper_writes_every_family(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(
        members_mod, "run_families", lambda fams, *a, **k: _fake_family_results(fams)
    )
    result = runner.invoke(cli.app, ["sweep", "--family", "paper"])  # default --out ./results
    assert result.exit_code == 1, result.output
    names = sorted(p.name for p in (tmp_path / "results").iterdir())
    expected = {
        f"{n}.{ext}" for n in ("gamma", "bound", "scale", "offset") for ext in ["md", "csv", "json"]
    }
    assert set(names) == expected | {"paper.md", "paper.json", "members"}
    paper = json.loads((tmp_path / "results" / "paper.json").read_text())
    assert list(paper["families"]) == ["gamma", "bound", "scale", "offset"]
    assert "22 runs" in result.output
    assert len(families("paper")) == 4


def test_events_lists_the_four_events() -> None:
    result = runner.invoke(cli.app, ["events"])
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert [ln.split()[0] for ln in lines[1:]] == ["aug2000", "oct2000", "oct2005", "aug2008"]
    assert "2005-10-19 00:00" in result.stdout and "4.00 d" in result.stdout


def _console_script() -> str | None:
    candidate = Path(sys.executable).parent / "ccmpc"
    return str(candidate) if candidate.exists() else shutil.which("ccmpc")


@pytest.mark.skipif(_console_script() is None, reason="the ccmpc console script is not installed")
def test_installed_console_script(tmp_path: Path) -> None:
    exe = _console_script()
    assert exe is not None
    env = {**os.environ, "COLUMNS": "200"}
    bad = subprocess.run(
        [exe, "simulate", "--gamma", "2", "--json", str(tmp_path / "x.json")],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert bad.returncode == 2
    assert bad.stdout == ""
    errors = [ln for ln in bad.stderr.splitlines() if ln.startswith("Error:")]
    assert errors == ["Error: Invalid value for '--gamma': gamma must be in (0, 1], got 2.0"]
    assert not (tmp_path / "x.json").exists()
    ok = subprocess.run([exe, "events"], capture_output=True, text=True, env=env, timeout=120)
    assert ok.returncode == 0 and "oct2005" in ok.stdout


def test_series_writes_a_network_with_one_more_event(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from backend.cli import app
    from solver.network import load_network

    res = CliRunner().invoke(
        app,
        [
            "series",
            "--out",
            str(tmp_path / "s"),
            "--days",
            "12",
            "--seed",
            "3",
            "--rain-scale",
            "0.5",
        ],
    )
    assert res.exit_code == 0, res.output
    toml = Path(res.stdout.strip().splitlines()[0])
    net = load_network(str(toml))
    assert "series12d3x0p5" in net.events and "oct2005" in net.events
    assert (net.event("series12d3x0p5").end - net.event("series12d3x0p5").start).days == 11
    bad = CliRunner().invoke(app, ["series", "--out", str(tmp_path / "b"), "--network", "nope"])
    assert bad.exit_code == 2 and "nope" in bad.output


def test_simulate_with_the_lp_solver(tmp_path: Path) -> None:
    """--solver highs runs the MPC on the LP path, --formulation priority with the priority
    cost, and both are stored; the KPIs are those of the default (QP path, the paper's cost)
    to within a percent on oct2000 (the same optimum, another vertex; the two costs differ
    little there)."""
    from typer.testing import CliRunner

    from backend.cli import app

    out = {}
    for solver in ("highs", None):
        args = [
            "simulate",
            "--event",
            "oct2000",
            "--controller",
            "mpc",
            "--json",
            str(tmp_path / f"{solver}.json"),
            "--workdir",
            str(tmp_path / "wd"),
        ]
        more = ["--solver", solver, "--formulation", "priority"] if solver else []
        res = CliRunner().invoke(app, args + more)
        assert res.exit_code == 0, res.output
        out[solver] = json.loads((tmp_path / f"{solver}.json").read_text())
    assert out["highs"]["params"]["solver"] == "highs"
    assert out["highs"]["params"]["formulation"] == "priority"
    assert out[None]["params"]["solver"] is None  # the defaults (highs, paper), left unset
    assert out[None]["params"]["formulation"] is None
    for kpi in ("total", "wwtp"):
        assert abs(out["highs"]["kpis"][kpi] / out[None]["kpis"][kpi] - 1) < 0.01
