"""The twin's plant (solver/plant/twin.py): SWMM stepped from outside gives what the closed loop
gives.

Driven step by step with the controller and the synthetic forecast
:func:`solver.plant.simulation.run`
uses, a :class:`Plant` must reproduce run()'s KPIs exactly (theta: 936 steps, well under a
second per run; MPC with a short horizon).
"""

from __future__ import annotations

import math
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest

from solver.controllers import make_controller
from solver.forecast import ForecastWindow
from solver.plant import (
    Plant,
    RunParams,
    SimulationResult,
    forecast_for,
    perfect_forecast,
    run,
    safe_settings,
    shared_network,
)


def _drive(params: RunParams, workdir: Path) -> SimulationResult:
    """What run() does, with the loop on this side of the Plant."""
    network = shared_network(params.network)
    params = params.for_network(network)
    actual = perfect_forecast(network, params.event, workdir)
    steer_by = forecast_for(params, actual)
    controller = make_controller(
        params.controller,
        network,
        horizon=params.horizon,
        gamma=params.gamma,
        outflow_limit=params.outflow_limit,
    )
    controller.reset()
    horizon = int(getattr(controller, "horizon", 1))
    n_w = len(network.inflows)
    zero = ForecastWindow(np.zeros((horizon, n_w)), np.zeros((horizon, n_w)))
    with Plant(network, params.event, workdir) as plant:
        while True:
            k = plant.step
            win = steer_by.window(k, horizon) if steer_by is not None else zero
            action = controller.act(plant.volumes(), plant.time_s, win)
            plant.apply(action.settings)
            if not plant.advance():
                break
        return plant.finish(params.to_dict())


def _close(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)


def _assert_same_kpis(got: SimulationResult, want: SimulationResult) -> None:
    g, w = got.kpis.to_dict(), want.kpis.to_dict()
    assert g.keys() == w.keys()
    for key, value in w.items():
        if isinstance(value, dict):
            assert g[key].keys() == value.keys(), key
            for sub, v in value.items():
                assert _close(g[key][sub], v), (key, sub, g[key][sub], v)
        else:
            assert _close(g[key], value), (key, g[key], value)


@pytest.mark.parametrize(
    "params",
    [
        RunParams(network="theta", controller="static"),
        RunParams(network="theta", controller="mpc", horizon=6),
        RunParams(network="theta", controller="ccmpc", horizon=6),
        RunParams(network="astlingen", event="oct2005", controller="bc"),
    ],
    ids=["static", "mpc", "ccmpc", "astlingen-bc"],
)
def test_the_plant_stepped_from_outside_gives_runs_kpis(params: RunParams, tmp_path: Path) -> None:
    want = run(params, tmp_path / "run")
    got = _drive(params, tmp_path / "twin")
    _assert_same_kpis(got, want)
    assert got.kpis.wwtp > 0
    if params.network == "astlingen":
        assert got.kpis.total > 1000.0  # oct2005 overflows: the comparison is not of zeros
    assert got.timings["steps"] == want.timings["steps"]
    # the same JSON keys as `ccmpc simulate --json`
    assert got.to_dict().keys() == want.to_dict().keys()
    assert got.to_dict()["params"] == want.to_dict()["params"]
    assert set(want.timings) >= set(got.timings) >= {"wall_s", "solver_s", "swmm_s", "steps"}
    # the settings applied are in the traces as the closed loop records them
    name = next(k for k in want.traces if k.startswith("setting_"))
    np.testing.assert_array_equal(got.traces[name], want.traces[name])


def test_the_plant_reads_its_sensors_at_model_time(tmp_path: Path) -> None:
    network = shared_network("theta")
    with Plant(network, "model", tmp_path) as plant:
        assert plant.start == datetime(2018, 2, 25, tzinfo=UTC)  # theta.inp's START, as UTC
        assert plant.steps == 936
        first = plant.observe()
        assert first.time == plant.start and first.time_s == 0.0
        assert set(first.volume) == set(first.depth) == {"P1", "P2"}
        assert set(first.flow) == {"1", "2"} and set(first.rain) == {"1"}
        closed = plant.apply({"1": 0.0, "2": 0.0})
        assert closed == {"1": 0.0, "2": 0.0}
        wet = None
        for _ in range(300):
            assert plant.advance()
            wet = plant.observe()
            if wet.volume["P1"] > 10.0:
                break
        assert wet is not None and wet.volume["P1"] > 10.0
        assert wet.time == plant.start + timedelta(seconds=plant.step * 300.0)
        # a closed orifice passes nothing; the depth is SWMM's, consistent with the volume
        assert abs(wet.flow["1"]) < 1e-6
        tank = network.tank("P1")
        assert wet.depth["P1"] == pytest.approx(tank.depth(wet.volume["P1"]), rel=1e-3)
        # settings are clipped, an outlet left out keeps its setting
        assert plant.apply({"1": 1.7}) == {"1": 1.0, "2": 0.0}
        with pytest.raises(ValueError, match="NaN"):
            plant.apply({"2": float("nan")})
        result = plant.finish()
        assert result.params["controller"] == "twin"
        assert plant.finish() is result
    assert not list(tmp_path.glob("*.inp")) and not list(tmp_path.glob("*.rpt"))


def test_the_safe_rule_is_the_networks_own() -> None:
    """theta's is computed within its plant limit (issue 27: it was fully open, 12.5 m3/s with
    both tanks full against 0.5); Astlingen's stays its base case (it has no limits)."""
    theta = shared_network("theta")
    assert safe_settings(theta) == theta.safe_rule.settings == {"1": 0.0399, "2": 0.0399}
    astlingen = shared_network("astlingen")
    assert astlingen.bc_settings is not None
    assert safe_settings(astlingen) == astlingen.bc_settings
