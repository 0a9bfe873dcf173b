"""The safe rule (issue 27): a description names it in ``[safe_rule]``; the default never breaks
a flow limit; ``network check`` refuses a bad one with its key path, warns when fully open
breaks a limit and prints the rule in force with its flow per limit.

theta: two 2000 m3 tanks whose bottom orifices pass 6.26 m3/s each at full depth, into link 8
limited to 0.5 m3/s; its fallback used to be fully open (12.5 m3/s with both tanks full, 0.685
m3/s at the peak of its own event)."""

from __future__ import annotations

import re
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from backend.cli import app
from solver.controllers import make_controller
from solver.controllers.rules import BaseCaseController, StaticController
from solver.network import Network, check, errors, load_network
from solver.plant import safe_settings, shared_network
from solver.plant.simulation import closed_loop
from solver.swmm import write_event_copy

runner = CliRunner()
LIMIT = 0.5  # m3/s through link 8


def theta_text() -> str:
    return (resources.files("solver.network.shipped") / "theta.toml").read_text(encoding="utf-8")


def without_safe_rule(text: str) -> str:
    out, n = re.subn(r"\[safe_rule\]\nrule = \"computed\"\n", "", text)
    assert n == 1
    return out


def write(tmp_path: Path, text: str, name: str = "theta.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def full_flows(net: Network, settings: dict[str, float]) -> float:
    """The sum of both outflows with both tanks full, from the outlets' curves directly."""
    return sum(t.orifice.flow(settings[t.orifice.name], t.max_depth) for t in net.controlled)


def test_theta_safe_rule_holds_the_plant_limit_with_both_tanks_full() -> None:
    theta = load_network("theta")
    assert full_flows(theta, safe_settings(theta)) <= LIMIT  # what the twin and gateways apply
    rule = theta.safe_rule
    assert rule.kind == "computed" and rule.chosen
    assert full_flows(theta, {"1": 1.0, "2": 1.0}) == pytest.approx(2 * np.sqrt(2 * 9.81 * 2))
    assert full_flows(theta, rule.settings) <= LIMIT
    # the largest common opening: 1e-4 more breaks the limit
    assert full_flows(theta, {o: s + 1e-4 for o, s in rule.settings.items()}) > LIMIT
    # at every depth up to full, and what every fallback applies
    for d in np.linspace(0.0, 2.0, 201):
        assert sum(t.orifice.flow(rule.settings[t.orifice.name], d) for t in theta.tanks) <= LIMIT
    assert safe_settings(theta) == rule.settings
    mpc = make_controller("mpc", theta, horizon=4)
    assert mpc.fallback == rule.settings  # type: ignore[attr-defined]
    ((link, flow),) = [(f.link, f.flow) for f in rule.flows]
    assert link == "8" and flow == pytest.approx(full_flows(theta, rule.settings))
    assert rule.all_open[0].flow == pytest.approx(full_flows(theta, {"1": 1.0, "2": 1.0}))


def test_theta_safe_rule_in_a_closed_loop_stays_within_the_limit(tmp_path: Path) -> None:
    """The model's own event with the safe rule in force throughout: the orifices' flow stays
    under 0.5 m3/s (fully open: 0.685 at the peak, 45 steps above); P2 fills and floods 140 m3,
    the price of holding the limit with no forecast."""
    theta = shared_network("theta")

    def peak(ctrl: StaticController, tag: str) -> tuple[float, float]:
        inp = write_event_copy(theta.inp_path, tmp_path / f"{tag}.inp", theta.event("model"))
        r = closed_loop(theta, ctrl, inp, None)
        flow = np.nan_to_num(r.traces["realized_mean_1"] + r.traces["realized_mean_2"])
        return float(flow.max()), r.kpis.flooding

    assert peak(StaticController(theta), "static")[0] > 1.3 * LIMIT
    safe_peak, flooding = peak(BaseCaseController(theta, safe_settings(theta)), "safe")
    assert safe_peak <= LIMIT
    assert flooding < 500.0


def test_the_default_never_breaks_a_limit(tmp_path: Path) -> None:
    text = without_safe_rule(theta_text())
    net = load_network(str(write(tmp_path, text)))
    assert net.safe_rule.kind == "computed" and not net.safe_rule.chosen
    assert net.safe_rule.settings == load_network("theta").safe_rule.settings
    # a base case that breaks the limit is set aside (and check says so)
    bc = text.replace('bc = "none"', 'bc = { settings = { "1" = 0.5, "2" = 0.5 } }')
    path = write(tmp_path, bc, "bc.toml")
    net = load_network(str(path))
    assert net.bc_settings == {"1": 0.5, "2": 0.5} and net.safe_rule.kind == "computed"
    res = runner.invoke(app, ["network", "check", str(path)])
    assert res.exit_code == 0, res.output
    assert "controllers.bc: the base case passes 6.264 m3/s through link 8" in res.output
    # one that holds it is the default
    low = text.replace('bc = "none"', 'bc = { settings = { "1" = 0.02, "2" = 0.03 } }')
    net = load_network(str(write(tmp_path, low, "low.toml")))
    assert net.safe_rule.kind == "bc" and net.safe_rule.settings == {"1": 0.02, "2": 0.03}
    # Astlingen (no limits): its base case, as before
    ast = load_network("astlingen")
    assert ast.safe_rule.kind == "bc" and ast.safe_rule.settings == ast.bc_settings
    assert safe_settings(ast) == ast.bc_settings and not ast.safe_rule.flows


def test_check_warns_when_fully_open_breaks_a_limit(tmp_path: Path) -> None:
    text = without_safe_rule(theta_text())
    path = write(tmp_path, text)
    line = text[: text.index("max_flow = 0.5")].count("\n") + 1
    res = runner.invoke(app, ["network", "check", str(path)])
    assert res.exit_code == 0, res.output
    assert (
        f"warning: line {line}: limits[0].max_flow: fully open, the outlets of P1, P2 pass "
        "12.528 m3/s through link 8 with every tank full, above its limit of 0.5 m3/s; the safe "
        "rule in force: computed within the limits: 1 = 0.0399, 2 = 0.0399"
    ) in res.output
    assert "safe rule: computed within the limits: 1 = 0.0399, 2 = 0.0399 (the default)" in (
        res.stdout
    )
    assert (
        "link 8: 0.500 m3/s with every tank full, limit 0.5 m3/s (holds; fully open: 12.528 m3/s)"
    ) in res.stdout
    # a rule named explicitly that breaks the limit: a warning at its key
    static = write(tmp_path, theta_text().replace('rule = "computed"', 'rule = "static"'), "s.toml")
    res = runner.invoke(app, ["network", "check", str(static)])
    assert res.exit_code == 0, res.output
    assert "safe_rule.rule: the safe rule (fully open: 1 = 1, 2 = 1) passes 12.528 m3/s" in (
        res.output
    )
    # the shipped theta names its rule: no warning, the numbers in the summary
    res = runner.invoke(app, ["network", "check", "theta"])
    assert res.exit_code == 0 and "warning" not in res.output, res.output
    assert "safe rule: computed within the limits: 1 = 0.0399, 2 = 0.0399 ([safe_rule])" in (
        res.stdout
    )


@pytest.mark.parametrize(
    ("table", "path", "message"),
    [
        (
            'rule = "settings"\nsettings = { "1" = 0.2, "9" = 0.1 }',
            "safe_rule.settings.9",
            "'9' is not the outlet of a controlled tank (allowed: 1, 2)",
        ),
        (
            'rule = "settings"\nsettings = { "1" = 0.2 }',
            "safe_rule.settings",
            "no setting for 2",
        ),
        (
            'rule = "settings"\nsettings = { "1" = 1.5, "2" = 0.1 }',
            "safe_rule.settings.1",
            "Input should be less than or equal to 1, got 1.5 (allowed: <= 1.0)",
        ),
        (
            'rule = "settings"\nsettings = { "1" = -0.1, "2" = 0.1 }',
            "safe_rule.settings.1",
            "got -0.1 (allowed: >= 0.0)",
        ),
        ('rule = "settings"', "safe_rule", 'rule = "settings" needs its `settings`'),
        ('rule = "pid"', "safe_rule.rule", "unknown rule 'pid' (allowed: computed, settings"),
        ('rule = "efd"', "safe_rule.rule", "'efd' cannot be the safe rule: equal filling"),
        ('rule = "ccmpc"', "safe_rule.rule", "'ccmpc' cannot be the safe rule: an optimizer"),
        ('rule = "bc"', "safe_rule.rule", '[controllers.bc] is "none"'),
        (
            'rule = "computed"\nsettings = { "1" = 0.2, "2" = 0.1 }',
            "safe_rule.settings",
            "settings are for rule = \"settings\", not 'computed'",
        ),
        ('rule = "computed"\nmargin = 0.1', "safe_rule.margin", "unknown key"),
    ],
)
def test_a_bad_safe_rule_is_refused_with_its_key_path(
    tmp_path: Path, table: str, path: str, message: str
) -> None:
    text = theta_text().replace('[safe_rule]\nrule = "computed"', f"[safe_rule]\n{table}")
    desc = write(tmp_path, text)
    found = [p for p in errors(check(desc)) if p.path == path]
    assert found, [str(p) for p in errors(check(desc))]
    (line,) = {p.line for p in found}
    table_line = text[: text.index("[safe_rule]")].count("\n") + 1
    assert line is not None and table_line <= line <= table_line + 2
    assert any(message in str(p) for p in found), [str(p) for p in found]
    res = runner.invoke(app, ["network", "check", str(desc)])
    assert res.exit_code == 2 and f"{path}: " in res.output


def test_valid_safe_rules_pass_check(tmp_path: Path) -> None:
    fixed = 'rule = "settings"\nsettings = { "1" = 0.03, "2" = 0.04 }'
    text = theta_text().replace('rule = "computed"', fixed)
    net = load_network(str(write(tmp_path, text)))
    assert net.safe_rule.kind == "settings" and net.safe_rule.settings == {"1": 0.03, "2": 0.04}
    assert net.safe_rule.flows[0].holds
    assert not errors(check(write(tmp_path, theta_text())))
