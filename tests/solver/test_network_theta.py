"""A second real network end to end: pystorms' theta, from `network init` to closed-loop runs.

Two storage units with bottom orifices draining straight to one outlet, whose pipe (link 8) may
carry 0.5 m3/s (pystorms' threshold); the model's own simulation period is the only event.
"""

from __future__ import annotations

import json
import re
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from backend.cli import app
from solver.controllers import ControllerUnavailable, available_controllers, make_controller
from solver.model import build_model
from solver.network import Network, NetworkError, check, errors, load_network
from solver.plant import ParamError, RunParams, SimulationResult

runner = CliRunner()
LIMIT = 0.5  # m3/s through link 8


def complete(text: str) -> str:
    """Fill in the TODOs of theta's draft as solver/network/shipped/theta.toml does
    (deterministic)."""
    fills = {
        r"(dt = 300 +# sampling time of the internal model, s); TODO: .*": r"\1 (10 routing steps)",
        r"(wwtp_outfall = \"O\" +# the outlets of P1, P2 end here); TODO: .*": r"\1",
        r"(\n[a-z_]+ = [-0-9.]+ +# [^;\n]+); TODO: Astlingen's value: set your priorities": r"\1",
        r"\"flooding\" = 1.0 .*": "surface = 1.0",
        r"; TODO: decide: is this outlet operated by the controller\?": "",
        r"receiving = \"flooding\" .*": 'receiving = "surface"',
        r"(overflow_weight = 1000) +# TODO: .*": r"\1",
        r"max_flow = 6.766 .*": f"max_flow = {LIMIT}",
        r"# event_series = .*\n": "",
        r"(rule = \"computed\" +# [^;\n]+); TODO: .*": r"\1",
    }
    for pattern, value in fills.items():
        text, n = re.subn(pattern, value, text)
        assert n, pattern
    text += '\n[controllers]\nbc = "none"\nefd = "none"\n\n[figures]\ntanks = ["P1", "P2"]\n'
    assert "TODO:" not in text
    return text


@pytest.fixture(scope="module")
def theta() -> Network:
    return load_network("theta")


def test_init_then_completed_is_the_shipped_description(tmp_path: Path) -> None:
    out = tmp_path / "theta.toml"
    res = runner.invoke(app, ["network", "init", "pystorms:theta", "--out", str(out)])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["network", "check", str(out)])
    assert res.exit_code == 0 and "warning" in res.output  # valid, with its TODOs to decide
    out.write_text(complete(out.read_text()), encoding="utf-8")
    res = runner.invoke(app, ["network", "check", str(out)])
    assert res.exit_code == 0 and "warning" not in res.output, res.output
    assert "limit: link 8 <= 0.5 m3/s (P1, P2)" in res.stdout
    shipped = (resources.files("solver.network.shipped") / "theta.toml").read_text(encoding="utf-8")
    assert tomllib.loads(out.read_text()) == tomllib.loads(shipped)
    assert 'inp = "pystorms:theta"' in shipped


def test_theta_as_the_internal_model_sees_it(theta: Network) -> None:
    assert [t.name for t in theta.tanks] == ["P1", "P2"] and theta.wwtp_tanks == ("P1", "P2")
    p1 = theta.tank("P1")
    assert p1.orifice.kind == "BOTTOM" and p1.area == 1000.0 and p1.max_volume == 2000.0
    # bottom orifice 1 m x 1 m, Cd 1: orifice flow above the critical head Cd/0.414 * A/P
    hc = 1.0 / 0.414 * 1.0 / 4.0
    assert p1.orifice.knee == pytest.approx(hc)
    assert p1.max_flow == pytest.approx(np.sqrt(2 * 9.81 * 2.0))
    assert p1.orifice.flow(1.0, hc) == pytest.approx(np.sqrt(2 * 9.81 * hc))  # continuous
    for s, d in ((0.1, 1.5), (0.6, 0.2), (1.0, 0.1)):
        assert p1.orifice.setting_for_flow(p1.orifice.flow(s, d), d) == pytest.approx(s, abs=1e-9)
    assert [(lim.link, lim.max_flow, lim.tanks) for lim in theta.limits] == [
        ("8", LIMIT, ("P1", "P2"))
    ]
    assert set(theta.events) == {"model"} and theta.default_event == "model"
    assert theta.event("model").duration_s == (3 * 24 + 6) * 3600
    assert theta.receiving_waters == {"surface": 1.0}
    model = build_model(theta)
    np.testing.assert_array_equal(model.wwtp_u, [1.0, 1.0])  # both outlets reach the plant
    with pytest.raises(NetworkError, match="2 tanks drain"):
        _ = theta.wwtp_tank


def test_rules_theta_has_not_are_refused_by_name(theta: Network) -> None:
    assert available_controllers(theta) == ("static", "mpc", "ccmpc")
    with pytest.raises(ControllerUnavailable, match=r"theta has no base case"):
        make_controller("bc", theta)
    with pytest.raises(ParamError, match="equal-filling-degree") as exc:
        RunParams(network="theta", controller="efd").validate(theta)
    assert exc.value.field == "controller"
    # left at its default, the event is the network's own
    assert RunParams(network="theta").for_network(theta).event == "model"
    with pytest.raises(ParamError, match="unknown event 'oct2000'"):
        RunParams(network="theta", event="oct2000").validate(theta)


def test_an_invalid_description_is_refused_with_key_and_line(tmp_path: Path) -> None:
    text = (resources.files("solver.network.shipped") / "theta.toml").read_text(encoding="utf-8")
    path = tmp_path / "theta.toml"
    path.write_text(text.replace('orifice = "2"', 'orifice = "22"'), encoding="utf-8")
    line = text[: text.index('orifice = "2"')].count("\n") + 1
    (p,) = errors(check(path))
    assert (p.path, p.line) == ("tanks[1].orifice", line)
    with pytest.raises(NetworkError, match=rf"line {line}: tanks\[1\].orifice"):
        load_network(str(path))


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, SimulationResult]:
    from solver.plant import run

    wd = tmp_path_factory.mktemp("theta")
    return {
        name: run(RunParams(network="theta", controller=name), wd)
        for name in ("static", "mpc", "ccmpc")
    }


def test_cli_simulate_theta_with_the_models_own_period(tmp_path: Path) -> None:
    path = tmp_path / "out.json"
    args = ["simulate", "--network", "theta", "--controller", "ccmpc", "--json", str(path)]
    res = runner.invoke(app, [*args, "--workdir", str(tmp_path)])
    assert res.exit_code == 0, res.output
    r = json.loads(path.read_text())
    assert r["params"]["event"] == "model" and r["params"]["network"] == "theta"
    assert r["timings"]["steps"] == (3 * 24 + 6) * 12
    assert r["kpis"]["by_receiving"] == {"surface": r["kpis"]["total"]}
    assert r["kpis"]["river"] == r["kpis"]["creek"] == 0.0  # theta has neither


def test_kpis_by_receiving_water(runs: dict[str, SimulationResult]) -> None:
    for r in runs.values():
        assert set(r.kpis.by_receiving) == {"surface"}
        assert r.kpis.total == r.kpis.by_receiving["surface"] == sum(r.kpis.cso.values())


def test_bottom_orifice_flow_matches_swmm(
    theta: Network, runs: dict[str, SimulationResult]
) -> None:
    """Orifice 1 (free outflow: P1J lies 5 m below P1's bottom) against SWMM, under MPC."""
    tr = runs["mpc"].traces
    tank = theta.tank("P1")
    depth = tr["V_P1"][1:] / tank.area
    setting, swmm = tr["setting_1"][:-1], tr["realized_1"][:-1]
    wet = depth > 0.05
    assert wet.sum() > 50
    pairs = zip(setting[wet], depth[wet], strict=True)
    model = np.array([tank.orifice.flow(s, d) for s, d in pairs])
    assert np.abs(swmm[wet] - model).max() < 0.03 * model.max()


def test_mpc_respects_the_downstream_limit_static_does_not(
    runs: dict[str, SimulationResult],
) -> None:
    """The outflow towards link 8 (both orifices, mean over each step): all open it goes well
    over 0.5 m3/s; the MPCs keep under it, flood no more and deliver the same volume."""

    def flow(r: SimulationResult) -> np.ndarray:
        return np.nan_to_num(r.traces["realized_mean_1"] + r.traces["realized_mean_2"])

    static = runs["static"]
    assert flow(static).max() > 1.3 * LIMIT
    for name in ("mpc", "ccmpc"):
        r = runs[name]
        assert flow(r).max() <= LIMIT * 1.001, name
        assert r.kpis.flooding <= static.kpis.flooding + 1.0
        assert r.kpis.wwtp == pytest.approx(static.kpis.wwtp, rel=1e-3)
