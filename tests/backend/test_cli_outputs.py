"""The research commands check every path they will write, and every bound, before any work:
one ``Error:`` line naming the option, exit code 2, nothing run and nothing written."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

import backend.cli as cli
from solver.studies.cli import research

runner = CliRunner()


@pytest.fixture(autouse=True)
def _no_work(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every command's work fails the test if it is reached; relative paths land in tmp_path."""
    monkeypatch.chdir(tmp_path)

    def reached(*_: Any, **__: Any) -> Any:
        raise AssertionError("the command started its work")

    import backend.services.exports
    import solver.studies.members
    import solver.studies.montecarlo
    import solver.studies.paper

    monkeypatch.setattr(research, "run", reached)
    monkeypatch.setattr(solver.studies.members, "run_families", reached)
    monkeypatch.setattr(solver.studies.paper, "reproduce", reached)
    monkeypatch.setattr(solver.studies.montecarlo, "monte_carlo", reached)
    monkeypatch.setattr(backend.services.exports, "event_forecast_file", reached)


def _one_error(result: Any, option: str) -> str:
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    errors = [ln for ln in result.output.splitlines() if ln.startswith("Error:")]
    assert len(errors) == 1, result.output
    assert f"'{option}'" in errors[0], errors[0]
    return errors[0]


# (command, the option of the path, file or directory)
OUTPUTS = [
    (["simulate"], "--json", "file"),
    (["forecast", "export"], "--out", "file"),
    (["sweep", "--family", "bound"], "--out", "directory"),
    (["reproduce"], "--out", "directory"),
    (["montecarlo"], "--out", "directory"),
    *(
        (cmd, "--workdir", "directory")
        for cmd in (
            ["simulate"],
            ["sweep", "--family", "bound"],
            ["reproduce"],
            ["montecarlo"],
            ["forecast", "export"],
        )
    ),
]


def _args(cmd: list[str], option: str, path: Path, tmp: Path) -> list[str]:
    """``cmd`` with ``option path``, and its other required output (a good one) if any."""
    args = [*cmd, option, str(path)]
    if cmd[0] in ("reproduce", "forecast") and option != "--out":
        args += ["--out", str(tmp / "good-out")]
    return args


@pytest.mark.parametrize(("cmd", "option", "kind"), OUTPUTS)
def test_an_output_under_a_file_is_refused_before_any_work(
    tmp_path: Path, cmd: list[str], option: str, kind: str
) -> None:
    (tmp_path / "afile").write_text("not a directory")
    before = sorted(tmp_path.iterdir())
    result = runner.invoke(cli.app, _args(cmd, option, tmp_path / "afile" / "x", tmp_path))
    error = _one_error(result, option)
    assert "afile is a file, not a directory" in error
    assert sorted(tmp_path.iterdir()) == before


@pytest.mark.parametrize(("cmd", "option", "kind"), OUTPUTS)
def test_an_output_of_the_wrong_kind_is_refused(
    tmp_path: Path, cmd: list[str], option: str, kind: str
) -> None:
    """A file where a directory must be, or a directory where the file must be written."""
    target = tmp_path / "taken"
    if kind == "directory":
        target.write_text("a file")
    else:
        target.mkdir()
    before = sorted(tmp_path.iterdir())
    error = _one_error(runner.invoke(cli.app, _args(cmd, option, target, tmp_path)), option)
    other = "a directory, not a file" if kind == "file" else "a file, not a directory"
    assert f"taken is {other}" in error
    assert sorted(tmp_path.iterdir()) == before


@pytest.mark.parametrize(("cmd", "option", "kind"), OUTPUTS)
def test_an_output_in_an_unwritable_folder_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, cmd: list[str], option: str, kind: str
) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    real_access = os.access

    def access(path: Any, mode: int, **kw: Any) -> bool:  # as for a user without write rights
        if Path(path) == locked and mode & os.W_OK:
            return False
        return real_access(path, mode, **kw)

    monkeypatch.setattr(os, "access", access)
    result = runner.invoke(cli.app, _args(cmd, option, locked / "sub" / "x", tmp_path))
    assert f"no permission to write in {locked}" in _one_error(result, option)
    assert list(locked.iterdir()) == []


def test_sweep_checks_its_members_folder(tmp_path: Path) -> None:
    (tmp_path / "res").mkdir()
    (tmp_path / "res" / "members").write_text("a file where the members go")
    result = runner.invoke(cli.app, ["sweep", "--family", "bound", "--out", "res"])
    assert "members is a file, not a directory" in _one_error(result, "--out")


# --- bounds: those of solver/plant/params.py, and the commands' own
# ---------------------------------

BOUNDS = [
    (["simulate", "--horizon", "5000"], "--horizon", "<= 288"),
    (["simulate", "--controller", "mpc", "--horizon", "289"], "--horizon", "<= 288"),
    (["sweep", "--family", "gamma", "--horizon", "5000"], "--horizon", "<= 288"),
    (["montecarlo", "--horizon", "5000"], "--horizon", "<= 288"),
    (["reproduce", "--out", "r", "--horizon", "5000"], "--horizon", "<= 288"),
    (["forecast", "export", "--out", "f.csv", "--bound", "11"], "--bound", "<= 10"),
    (["forecast", "export", "--out", "f.csv", "--seed", "-1"], "--seed", ">= 0"),
    (["montecarlo", "--runs", "100000000"], "--runs", "less than or equal to 1000"),
    (["montecarlo", "--seed", "-1"], "--seed", ">= 0"),
    (["montecarlo", "--offset", "11"], "--offset", "<= 10"),
    (["sweep", "--family", "gamma", "--workers", "1000"], "--workers", "less than or equal to 64"),
    (["montecarlo", "--workers", "100000"], "--workers", "less than or equal to 64"),
    (["reproduce", "--out", "r", "--workers", "100000"], "--workers", "less than or equal to 64"),
    (["reproduce", "--out", "r", "--events", "nosuch"], "--events", "oct2005"),
    (["reproduce", "--out", "r", "--events", ","], "--events", "no event given"),
]


@pytest.mark.parametrize(("args", "option", "allowed"), BOUNDS)
def test_every_research_command_bounds_its_input(
    tmp_path: Path, args: list[str], option: str, allowed: str
) -> None:
    error = _one_error(runner.invoke(cli.app, args), option)
    assert allowed in error
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("cmd", [["simulate"], ["sweep"], ["montecarlo"], ["reproduce"]])
def test_help_shows_the_horizon_bounds(cmd: list[str]) -> None:
    result = runner.invoke(cli.app, [*cmd, "--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0
    assert "an integer >= 1 and <= 288" in " ".join(result.output.split())
