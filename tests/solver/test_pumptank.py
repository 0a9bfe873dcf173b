"""A pumped network: a controlled pump (PUMP4 curve) and a tank without an outlet structure.

tests/solver/data/pumptank.inp: the wet well T1 (TABULAR, 300..500 m2) is emptied by the pump
P1 (depth-flow curve PC1, up to 0.18 m3/s) into a main to the treatment plant WWTP, whose inlet
takes 0.12 m3/s (the description's limit on C1); the upstream tank T2 (constant area) has no
outlet structure: the conduit C0 drains it into T1, uncontrolled. Both flood when full.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from backend.cli import app
from solver.evaluation import TraceNames
from solver.network import FreeConduit, Network, NetworkError, Pump, check, errors, load_network
from solver.plant import RunParams, SimulationResult

DATA = Path(__file__).parent / "data"
runner = CliRunner()


@pytest.fixture(scope="module")
def net() -> Network:
    return load_network(str(DATA / "pumptank.toml"))


def test_the_pump_and_the_free_conduit_as_the_internal_model_sees_them(net: Network) -> None:
    p1, c0 = net.tank("T1").orifice, net.tank("T2").orifice
    assert isinstance(p1, Pump) and p1.curve_type == "TYPE4"
    assert p1.flow(1.0, 0.75) == pytest.approx(0.11)  # between (0.5, 0.08) and (1, 0.14)
    assert p1.flow(0.5, 0.75) == pytest.approx(0.055)  # the speed scales the flow
    assert p1.flow(1.0, 5.0) == pytest.approx(0.18)  # held at the last point
    assert p1.setting_for_flow(0.055, 0.75) == pytest.approx(0.5)
    assert p1.setting_for_flow(1.0, 0.75) == 1.0 and p1.setting_for_flow(0.1, 0.0) == 0.0
    assert isinstance(c0, FreeConduit) and not net.tank("T2").controlled
    # Manning full flow of C0 (0.3 m, n 0.013, slope 5 %)
    full = np.pi * 0.15**2 * (0.075 ** (2 / 3)) * np.sqrt(0.05) / 0.013
    assert net.tank("T2").max_flow == pytest.approx(full)
    assert "type4 pump P1 (controlled)" in net.summary()
    assert "conduit C0 -> T1" in net.summary()


def test_pump_types() -> None:
    steps = ((0.5, 0.1), (1.0, 0.2), (2.0, 0.3))
    assert Pump("P", "TYPE2", steps).flow(1.0, 0.7) == 0.2  # the first x above the depth
    assert Pump("P", "TYPE2", steps).flow(1.0, 2.5) == 0.3  # the last one beyond
    vol = Pump("P", "TYPE1", ((100.0, 0.1), (200.0, 0.2)), volume_of=lambda d: 100.0 * d)
    assert vol.flow(1.0, 1.5) == 0.2 and vol.knee == pytest.approx(1.0)
    head = Pump("P", "TYPE3", ((0.0, 0.5), (4.0, 0.1)), lift=5.0)  # head = 5 - depth
    assert head.flow(1.0, 3.0) == pytest.approx(0.3) and head.flow(1.0, 0.5) == 0.1


def test_pump_flow_matches_swmm(net: Network, tmp_path: Path) -> None:
    """P1 at speed 0.6 in SWMM against :class:`Pump`."""
    from pyswmm import Links, Nodes, Simulation

    shutil.copy(DATA / "pumptank.inp", tmp_path / "p.inp")
    pump = net.tank("T1").orifice
    model, swmm = [], []
    with Simulation(str(tmp_path / "p.inp")) as sim:
        p1, t1 = Links(sim)["P1"], Nodes(sim)["T1"]
        for _ in sim:
            p1.target_setting = 0.6
            if t1.depth > 0.05 and p1.current_setting == 0.6:
                model.append(pump.flow(0.6, t1.depth))
                swmm.append(p1.flow)
    assert len(model) > 20
    assert np.abs(np.array(swmm) - np.array(model)).max() < 0.02 * max(model)


def _edit(tmp_path: Path, old: str, new: str, where: str = "inp") -> Path:
    for name in ("pumptank.inp", "pumptank.toml"):
        shutil.copy(DATA / name, tmp_path / name)
    target = tmp_path / f"pumptank.{where}"
    text = target.read_text()
    assert old in text
    target.write_text(text.replace(old, new))
    return tmp_path / "pumptank.toml"


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("PC1   ON     0       0", "PC1   ON     0.5     0.1", "startup/shutoff depths"),
        ("PC1     Pump4", "PC1     Pump5", "supported: PUMP1"),
        ("P1      T1   J1 PC1", "P1      T1   J1 *  ", "IDEAL pump"),
        ("C0      CIRCULAR    0.3", "C0      EGG         0.3", "shape EGG is not supported"),
    ],
)
def test_what_is_refused(tmp_path: Path, old: str, new: str, message: str) -> None:
    with pytest.raises(NetworkError, match=message) as exc:
        load_network(str(_edit(tmp_path, old, new)))
    assert "tanks[" in str(exc.value)


def test_init_drafts_the_pump_and_the_conduit_tank(tmp_path: Path) -> None:
    shutil.copy(DATA / "pumptank.inp", tmp_path / "pumptank.inp")
    out = tmp_path / "draft.toml"
    res = runner.invoke(app, ["network", "init", str(tmp_path / "pumptank.inp"), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "pump P1 (controlled) -> WWTP" in res.output
    assert "cannot handle" not in res.output and "CANNOT HANDLE" not in out.read_text()
    assert errors(check(DATA / "pumptank.toml")) == []


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, SimulationResult]:
    from solver.plant import run

    wd = tmp_path_factory.mktemp("pumptank")
    net = str(DATA / "pumptank.toml")
    return {c: run(RunParams(network=net, controller=c), wd) for c in ("static", "mpc", "ccmpc")}


def test_closed_loop_balances_and_the_mpc_respects_the_plant(
    net: Network, runs: dict[str, SimulationResult]
) -> None:
    names = TraceNames(net)
    above = {}  # m3 pumped above the plant's 0.12 m3/s (mean flows over each step)
    for c, r in runs.items():
        k = r.kpis
        assert k.continuity is not None and abs(k.continuity["continuity_error_pct"]) < 1.0
        inflow = k.continuity["wet_weather_inflow"]
        stored = k.continuity["final_stored_volume"]
        flooding = k.cso["T1"] + k.cso["T2"]
        assert k.wwtp + flooding + stored == pytest.approx(inflow, rel=0.02)
        mean = np.asarray(r.traces[names.realized_mean("P1")])
        above[c] = float(np.maximum(mean - 0.12, 0.0).sum() * net.dt)
    assert above["static"] > 400.0  # the pump at full speed gives more than the plant takes
    for c in ("mpc", "ccmpc"):
        # the MPC holds the limit but for the storm's rise, when the tank fills within a step
        # at a speed set for its depth at the start of the step; opening fully where the
        # plan asks for all the pump can pass stops at what the limit leaves (it did not:
        # 108 m3 above, 103 of them at full speed)
        assert above[c] < 0.05 * above["static"], c  # measured: 17.4 against 579 m3
        # holding the plant's limit costs flooding: what static sends on, the MPC stores
        assert runs[c].kpis.wwtp < runs["static"].kpis.wwtp
