"""``ccmpc sweep`` keeps each member in ``--out/members/`` as it finishes; an interrupted or
failed sweep keeps what it finished and ``--resume`` runs only the rest, with the same tables.

The closed-loop run is replaced by a fast deterministic one (in this process, one member after
the other); the last test runs the real thing on a cheap family."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

import backend.cli as cli
import solver.studies.members as members_mod
from solver.evaluation import KPIs
from solver.plant import RunParams, SimulationResult
from solver.studies import MemberStore, family, serial_executor
from solver.studies.cli import options

runner = CliRunner()
TABLES = ("bound.md", "bound.csv", "bound.json")


class FakeRun:
    """A closed-loop run whose KPIs follow from the parameters; records what it ran."""

    def __init__(self, interrupt_at: int | None = None, fail: RunParams | None = None) -> None:
        self.calls: list[RunParams] = []
        self.interrupt_at, self.fail = interrupt_at, fail

    def __call__(self, params: RunParams, workdir: Path, progress: Any = None) -> Any:
        self.calls.append(params)
        if self.interrupt_at is not None and len(self.calls) == self.interrupt_at:
            raise KeyboardInterrupt
        if params == self.fail:
            raise RuntimeError("solver failed")
        total = 1000.0 + 100.0 * params.bound + (0.0 if params.controller == "mpc" else 7.0)
        kpis = KPIs(
            cso={"T1": total * 0.6, "T6": total * 0.4},
            river=total * 0.6,
            creek=total * 0.4,
            total=total,
            wwtp=50000.0 - total,
        )
        return SimulationResult(params.to_dict(), kpis, {}, {"wall_s": 1.5, "steps": 9.0})


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)


def _fake(monkeypatch: pytest.MonkeyPatch, fake: FakeRun) -> None:
    """``fake`` instead of the closed-loop run, here, one member after the other."""
    monkeypatch.setattr(options, "executor", lambda ctx, spec, workers: serial_executor)
    monkeypatch.setattr(members_mod, "run", fake)


def _sweep(monkeypatch: pytest.MonkeyPatch, fake: FakeRun, out: Path, *extra: str) -> Any:
    _fake(monkeypatch, fake)
    return runner.invoke(
        cli.app, ["sweep", "--family", "bound", "--horizon", "12", "--out", str(out), *extra]
    )


def _tables(out: Path) -> dict[str, str]:
    return {name: (out / name).read_text() for name in TABLES}


def _bound_runs(horizon: int = 12) -> list[RunParams]:
    # the sweep resolves the event to the network's default (oct2005) before it keys its members
    return family("bound", RunParams(event="oct2005", horizon=horizon)).params


def test_an_interrupted_sweep_keeps_its_members_and_resume_runs_the_rest(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    whole = _sweep(monkeypatch, FakeRun(), tmp_path / "whole")
    assert whole.exit_code == 0, whole.output

    out = tmp_path / "res"
    cut = _sweep(monkeypatch, FakeRun(interrupt_at=3), out)
    assert cut.exit_code == 130, cut.output
    assert "Interrupted: 2 of 4 runs kept" in cut.output and "--resume" in cut.output
    kept = sorted(p.name for p in (out / "members").iterdir())
    runs = _bound_runs()
    assert kept == sorted(f"{MemberStore.key(p)}.json" for p in runs[:2])  # no temp files
    assert not (out / "bound.md").exists()

    fake = FakeRun()
    resumed = _sweep(monkeypatch, fake, out, "--resume")
    assert resumed.exit_code == 0, resumed.output
    assert fake.calls == runs[2:]
    assert "Resuming: 2 of 4 runs already in" in resumed.output
    assert _tables(out) == _tables(tmp_path / "whole")


def test_a_failed_member_is_not_kept_and_resume_runs_only_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    runs = _bound_runs()
    out = tmp_path / "res"
    first = _sweep(monkeypatch, FakeRun(fail=runs[1]), out)
    assert first.exit_code == 1, first.output
    assert "solver failed" in first.output
    assert len(list((out / "members").iterdir())) == 3
    fake = FakeRun()
    again = _sweep(monkeypatch, fake, out, "--resume")
    assert again.exit_code == 0, again.output
    assert fake.calls == [runs[1]]
    assert "| Total | 1,050 | 1,032 | 1,057 | 1,082 |" in (out / "bound.md").read_text()


def test_without_resume_every_member_runs_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "res"
    assert _sweep(monkeypatch, FakeRun(), out).exit_code == 0
    fake = FakeRun()
    assert _sweep(monkeypatch, fake, out).exit_code == 0
    assert len(fake.calls) == 4


def test_a_member_file_of_other_parameters_is_not_reused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A sweep with another horizon runs everything; a file renamed to a member's name but
    written for other parameters is run again, not read."""
    out = tmp_path / "res"
    assert _sweep(monkeypatch, FakeRun(), out).exit_code == 0
    runs12 = _bound_runs()
    runs6 = [RunParams(**{**p.to_dict(), "horizon": 6}) for p in runs12]
    store = MemberStore(out / "members")
    shutil.copy(store.path(runs12[0]), store.path(runs6[0]))  # horizon 12 under a horizon-6 name
    fake = FakeRun()
    _fake(monkeypatch, fake)
    result = runner.invoke(
        cli.app, ["sweep", "--family", "bound", "--horizon", "6", "--out", str(out), "--resume"]
    )
    assert result.exit_code == 0, result.output
    assert fake.calls == runs6
    assert "Resuming: 0 of 4 runs already in" in result.output
    scenarios = json.loads((out / "bound.json").read_text())["scenarios"]
    assert [s["params"]["horizon"] for s in scenarios] == [6] * 4
    assert json.loads(store.path(runs6[0]).read_text())["params"]["horizon"] == 6


def _csv_and_md(out: Path) -> tuple[str, str]:
    return (out / "bound.csv").read_text(), (out / "bound.md").read_text()


@pytest.mark.slow
def test_resume_gives_the_tables_of_an_uninterrupted_sweep(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, sim_workdir: Path
) -> None:
    """Real closed-loop runs: the bound family (4 runs) with a short horizon; two member files
    are removed, as if the sweep had been interrupted after two."""
    base = [
        "sweep",
        "--family",
        "bound",
        "--horizon",
        "2",
        "--event",
        "oct2005",
        "--workers",
        "2",
        "--workdir",
        str(sim_workdir),
    ]
    whole = runner.invoke(cli.app, [*base, "--out", "whole"])
    assert whole.exit_code == 0, whole.output
    shutil.copytree(tmp_path / "whole" / "members", tmp_path / "part" / "members")
    runs = _bound_runs(horizon=2)
    for p in runs[1:3]:
        MemberStore(tmp_path / "part" / "members").path(p).unlink()
    resumed = runner.invoke(cli.app, [*base, "--out", "part", "--resume"])
    assert resumed.exit_code == 0, resumed.output
    assert "Resuming: 2 of 4 runs already in" in resumed.output
    assert _csv_and_md(tmp_path / "part") == _csv_and_md(tmp_path / "whole")


def test_a_member_that_cannot_be_kept_ends_the_sweep_with_one_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def full(path: Path, text: str) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(members_mod, "write_atomic", full)
    result = _sweep(monkeypatch, FakeRun(), tmp_path / "res")
    assert result.exit_code == 1, result.output
    errors = [ln for ln in result.output.splitlines() if ln.startswith("Error:")]
    assert len(errors) == 1 and errors[0].endswith(": No space left on device"), result.output
    assert "Traceback" not in result.output
