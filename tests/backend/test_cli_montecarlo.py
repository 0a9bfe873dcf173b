"""``ccmpc montecarlo --solver/--formulation``: checked before any work, and passed to the runs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from backend import cli

runner = CliRunner()


@pytest.mark.parametrize("option", ["--solver", "--formulation"])
def test_an_unknown_choice_is_refused_naming_the_option(tmp_path: Path, option: str) -> None:
    out = tmp_path / "mc"
    result = runner.invoke(cli.app, ["montecarlo", option, "nosuch", "--out", str(out)])
    assert result.exit_code == 2, result.output
    errors = [ln for ln in result.output.splitlines() if ln.startswith("Error:")]
    assert len(errors) == 1 and f"'{option}'" in errors[0], result.output
    assert not out.exists()


def test_one_highs_realization_reports_the_met_frequency(tmp_path: Path) -> None:
    out = tmp_path / "mc"
    args = [
        "montecarlo",
        "--runs",
        "1",
        "--seed",
        "4",
        "--horizon",
        "6",
        "--workers",
        "1",
        "--solver",
        "highs",
        "--formulation",
        "paper",
        "--out",
        str(out),
        "--workdir",
        str(tmp_path / "wd"),
    ]
    result = runner.invoke(cli.app, args)
    assert result.exit_code == 0, result.output
    d = json.loads((out / "montecarlo.json").read_text())
    assert d["params"]["solver"] == "highs" and d["params"]["formulation"] == "paper"
    cc = d["chance_constraints"]["T1"]
    assert cc["met_steps"] <= cc["near_steps"] and cc["met_violated"] <= cc["near_violated"]
    assert cc["near_expected_frequency"] is None or 0.0 <= cc["near_expected_frequency"] <= 1.0
    assert "| expected | met | violated | frequency |" in (out / "montecarlo.md").read_text()
