"""``ccmpc network init`` and ``ccmpc network check``."""

from __future__ import annotations

from pathlib import Path

from typer.testing import CliRunner

from backend.cli import app
from solver.network import resolve_inp

runner = CliRunner()


def theta_inp() -> Path:
    return resolve_inp("pystorms:theta", Path.cwd())


def test_init_writes_a_draft_and_refuses_to_overwrite(tmp_path):
    out = tmp_path / "theta.toml"
    res = runner.invoke(app, ["network", "init", "pystorms:theta", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "P1" in res.stdout and "controlled outlets: 1, 2" in res.stdout
    text = out.read_text()
    assert 'inp = "pystorms:theta"' in text and "TODO" in text
    assert text.endswith("\n") and not text.endswith("\n\n")  # one final newline
    out.write_text("kept")
    res = runner.invoke(app, ["network", "init", "pystorms:theta", "--out", str(out)])
    assert res.exit_code == 2 and "--force" in res.output and out.read_text() == "kept"
    res = runner.invoke(app, ["network", "init", "pystorms:theta", "--out", str(out), "--force"])
    assert res.exit_code == 0 and out.read_text() != "kept"


def test_init_names_a_local_model_relative_to_the_description(tmp_path):
    model = tmp_path / "models" / "mine.inp"
    model.parent.mkdir()
    model.write_text(theta_inp().read_text())
    out = tmp_path / "nets" / "mine.toml"
    res = runner.invoke(app, ["network", "init", str(model), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert 'inp = "../models/mine.inp"' in out.read_text()


def test_broken_inp_gives_the_parser_message_with_its_line(tmp_path):
    lines = theta_inp().read_text().splitlines()
    n = next(i for i, s in enumerate(lines) if s.startswith("9 ") and "P2J" in s)
    lines[n] = lines[n].replace("400", "four-hundred")
    broken = tmp_path / "broken.inp"
    broken.write_text("\n".join(lines) + "\n")
    out = tmp_path / "b.toml"
    res = runner.invoke(app, ["network", "init", str(broken), "--out", str(out)])
    assert res.exit_code == 2
    assert f"broken.inp:{n + 1}: [CONDUITS] length" in res.output and not out.exists()


def test_check_reports_every_problem_with_key_and_line(tmp_path):
    desc = tmp_path / "bad.toml"
    desc.write_text(
        'name = "bad"\ninp = "pystorms:theta"\ndt = -5\nwwtp_outfall = "nowhere"\n'
        'gauges = ["1"]\n\n[weights]\nriver_creek_flow = 2\nwwtp_flow = -1\nroughness = 0.01\n'
        'slack = 10\n\n[[tanks]]\nname = "P1"\norifice = "1"\ncontrolled = "yes"\n'
        'receiving = "river"\noverflow_weight = 1000\n'
    )
    res = runner.invoke(app, ["network", "check", str(desc)])
    assert res.exit_code == 2
    assert "line 3: dt:" in res.output and "(allowed: > 0.0)" in res.output
    assert "line 4: wwtp_outfall: 'nowhere' is not an outfall" in res.output
    assert "line 16: tanks[0].controlled:" in res.output and "true or false" in res.output
    assert "nothing runs on an invalid network" in res.output


def test_check_ok_prints_the_summary():
    res = runner.invoke(app, ["network", "check", "astlingen"])
    assert res.exit_code == 0, res.output
    assert "ok: " in res.stdout and "controlled outlets: V2, V3, V4, V6" in res.stdout


def test_check_missing_file(tmp_path):
    res = runner.invoke(app, ["network", "check", str(tmp_path / "none.toml")])
    assert res.exit_code == 2 and "no such description" in res.output
