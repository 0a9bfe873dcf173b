"""A small network of our own: tabular storage curves, a controlled weir, an overflow weir.

tests/solver/data/weirtank.inp: T1 (TABULAR, 300..900 m2) drains through the controlled
transverse weir W1 to T2 and spills over the overflow weir OW1 (crest 2.6 m) to outfall CREEK;
T2 (TABULAR, 500..1000 m2) drains through the controlled side orifice O2 to the treatment
plant WWTP and floods when full. One gauge, a 50-minute storm, 4 hours simulated.
"""

from __future__ import annotations

import re
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from backend.cli import app
from solver.network import Network, Weir, check, errors, load_network
from solver.plant import RunParams, SimulationResult

DATA = Path(__file__).parent / "data"
runner = CliRunner()


def complete(text: str) -> str:
    """Decide every TODO of the draft as tests/solver/data/weirtank.toml does."""
    fills = {
        r'inp = "[^"]*weirtank.inp"': 'inp = "weirtank.inp"',
        r"(dt = 300 +# sampling time of the internal model, s); TODO: .*": r"\1",
        r"(wwtp_outfall = \"WWTP\" +# the outlets of T1, T2 end here); TODO: .*": r"\1",
        r"(\n[a-z_]+ = [-0-9.]+ +# [^;\n]+); TODO: Astlingen's value: set your priorities": r"\1",
        r"\"flooding\" = 1.0 .*": "surface = 1.0",
        r"\"CREEK\" = 1.0 .*": "creek = 1.0",
        r"; TODO: decide: is this outlet operated by the controller\?": "",
        r"receiving = \"flooding\" .*": 'receiving = "surface"',
        r"receiving = \"CREEK\" .*": 'receiving = "creek"',
        r"(overflow_weight = 1000) +# TODO: .*": r"\1",
        r"(max_flow = 2.768 +# m3/s); TODO: .*": r"\1",
        r"# event_series = .*\n": "",
        r"(rule = \"computed\" +# [^;\n]+); TODO: .*": r"\1",
    }
    for pattern, value in fills.items():
        text, n = re.subn(pattern, value, text)
        assert n, pattern
    text = text.replace("# outfall of the overflow weir OW1", "")  # (the drafted comment)
    assert "TODO:" not in text
    return text


@pytest.fixture(scope="module")
def net() -> Network:
    return load_network(str(DATA / "weirtank.toml"))


def test_init_check_accepts_the_completed_draft(tmp_path: Path) -> None:
    shutil.copy(DATA / "weirtank.inp", tmp_path / "weirtank.inp")
    out = tmp_path / "draft.toml"
    res = runner.invoke(app, ["network", "init", str(tmp_path / "weirtank.inp"), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "weir W1 (controlled) -> T2" in res.output and "weir to CREEK" in res.output
    done = tmp_path / "weirtank.toml"
    done.write_text(complete(out.read_text()))
    assert errors(check(done)) == []
    csos = tomllib.loads(done.read_text())["csos"]
    assert csos == [{"name": "CREEK", "label": "OW1", "receiving": "creek"}]
    res = runner.invoke(app, ["network", "check", str(done)])
    assert res.exit_code == 0, res.output
    assert "transverse weir W1 (controlled)" in res.output


def test_the_tanks_as_the_internal_model_sees_them(net: Network) -> None:
    t1, t2 = net.tank("T1"), net.tank("T2")
    assert isinstance(t1.orifice, Weir) and t1.orifice.kind == "TRANSVERSE"
    assert t1.curve is not None and t2.curve is not None
    # T1 is full at the overflow weir's crest (2.6 m), below the storage's 3 m
    assert t1.max_depth == 2.6
    assert t1.max_volume == pytest.approx(400 + 600 + 0.6 * (700 + 0.5 * 0.6 * 200))
    assert t2.max_volume == pytest.approx(600 + 1.5 * 850)
    assert t1.depth(t1.volume(1.7)) == pytest.approx(1.7)
    assert t1.area == pytest.approx(t1.max_volume / t1.max_depth)
    assert [c.name for c in net.csos] == ["CREEK"]


def test_weir_flow_matches_swmm(net: Network, tmp_path: Path) -> None:
    """W1 at setting 0.6 in SWMM (free outflow, J1 lies below T1) against :class:`Weir`."""
    from pyswmm import Links, Nodes, Simulation

    shutil.copy(DATA / "weirtank.inp", tmp_path / "w.inp")
    weir, tank = net.tank("T1").orifice, net.tank("T1")
    model, swmm = [], []
    with Simulation(str(tmp_path / "w.inp")) as sim:
        w1, t1 = Links(sim)["W1"], Nodes(sim)["T1"]
        for _ in sim:
            w1.target_setting = 0.6  # (a setting made before the first step does not hold)
            if t1.depth > 1.3 and w1.current_setting == 0.6:  # crest lowered to 1.2 m
                model.append(weir.flow(0.6, t1.depth))
                swmm.append(w1.flow)
    assert len(model) > 20 and tank.max_depth > 1.3
    assert np.abs(np.array(swmm) - np.array(model)).max() < 0.02 * max(model)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, SimulationResult]:
    from solver.plant import run

    wd = tmp_path_factory.mktemp("weirtank")
    net = str(DATA / "weirtank.toml")
    return {c: run(RunParams(network=net, controller=c), wd) for c in ("static", "mpc", "ccmpc")}


def test_runs_balance_and_count_the_overflow_weir(runs: dict[str, SimulationResult]) -> None:
    for r in runs.values():
        k = r.kpis
        assert k.continuity is not None and abs(k.continuity["continuity_error_pct"]) < 1.0
        assert set(k.by_receiving) == {"creek", "surface"}
        assert k.cso["OW1"] > 1000.0  # the storm spills over OW1 in every run
        inflow = k.continuity["wet_weather_inflow"]
        stored = k.continuity["final_stored_volume"]
        # the creek outfall now counts: what came in left by the plant, the creek, flooding
        flooding = k.cso["T1"] + k.cso["T2"]
        assert k.wwtp + k.cso["OW1"] + flooding + stored == pytest.approx(inflow, rel=0.02)


def test_the_reported_balance_closes_within_swmms_continuity(
    runs: dict[str, SimulationResult],
) -> None:
    """The volume balance the report prints: the weir OW1 spills into an outfall, which SWMM's
    continuity counts as external outflow; counted once as CSO it is not also "other outflow"
    (it was: residual -16 % against SWMM's -0.4 %). The residual is SWMM's own error."""
    for name, r in runs.items():
        mb = r.kpis.mass_balance()
        assert mb is not None
        assert r.kpis.cso_to_outfalls == pytest.approx(r.kpis.cso["OW1"]), name
        assert mb.other_outflow >= -0.001 * mb.inflow, (name, mb.other_outflow)
        assert mb.residual_pct == pytest.approx(mb.continuity_error_pct, abs=0.05), name


def test_mpc_spills_no_more_than_static(runs: dict[str, SimulationResult]) -> None:
    static = runs["static"].kpis.total
    for name in ("mpc", "ccmpc"):
        assert runs[name].kpis.total <= static, name
