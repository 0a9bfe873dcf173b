"""Operational plans: one solve from a measured state."""

from __future__ import annotations

import numpy as np
import pytest

from solver.controllers import (
    MPCController,
    make_plan,
    previous_flows,
    state_vector,
    volumes_from_depths,
)
from solver.forecast import ForecastWindow
from solver.qp import MPCSettings


def _window(level: float, n: int = 24, std: float = 0.0) -> ForecastWindow:
    return ForecastWindow(np.full((n, 6), level), np.full((n, 6), std))


def test_dry_weather_plan_opens_fully_and_expects_no_cso(network) -> None:
    vols = {t.name: 0.05 * t.max_volume for t in network.tanks}
    plan = make_plan(network, vols, _window(0.02, n=96), controller="mpc")
    assert plan.settings == {"V2": 1.0, "V3": 1.0, "V4": 1.0, "V6": 1.0}
    assert plan.total_expected_cso < 1.0
    assert not plan.fallback and not plan.warnings
    assert plan.planned_with is not None and plan.planned_with["tail"] is True
    assert plan.volumes.shape == (25, 6)
    np.testing.assert_allclose(plan.volumes[0], state_vector(network, vols))


def test_storm_plan_warns_of_cso_and_matches_the_closed_loop_controller(network) -> None:
    vols = {t.name: 0.6 * t.max_volume for t in network.tanks}
    window = _window(1.5, std=0.3)
    plan = make_plan(network, vols, window, controller="ccmpc", gamma=0.9)
    assert plan.total_expected_cso > 100.0
    assert any("CSO expected" in w for w in plan.warnings)
    # the CC-MPC tightens by the forecast uncertainty: the deviation grows along the horizon
    assert (np.diff(plan.volume_std[:, 1]) >= -1e-9).all() and plan.volume_std[-1, 1] > 0
    ref = MPCController(network, MPCSettings(chance=True, horizon=24, gamma=0.9, skip_fill=0.0))
    action = ref.act(state_vector(network, vols), 0.0, window)
    for name, s in action.settings.items():
        assert plan.settings[name] == pytest.approx(s, abs=1e-6)
    # the planned volumes never exceed a tank's maximum
    vmax = np.array([t.max_volume for t in network.tanks])
    assert (plan.volumes <= vmax * (1 + 1e-6) + 1e-6).all()
    d = plan.to_dict()
    assert set(d["volumes"]) == {t.name for t in network.tanks}
    assert len(d["flows"]["V2"]) == 24


def test_depths_convert_with_tank_area(network) -> None:
    t2 = network.tank("T2")
    assert volumes_from_depths(network, {"T2": 2.0}) == {"T2": pytest.approx(2.0 * t2.area)}


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"T9": 1.0}, "unknown tank"),
        ({"T2": -1.0}, "volumes.T2"),
        ({"T2": 1e9}, "above the tank's maximum"),
    ],
)
def test_bad_state_is_rejected_naming_the_tank(network, change, needle) -> None:
    vols = {t.name: 0.0 for t in network.tanks} | change
    with pytest.raises(ValueError, match=needle):
        make_plan(network, vols, _window(0.1))


def test_missing_tank_and_short_window_are_rejected(network) -> None:
    vols = {t.name: 0.0 for t in network.tanks[1:]}
    with pytest.raises(ValueError, match="missing tank"):
        make_plan(network, vols, _window(0.1))
    full = {t.name: 0.0 for t in network.tanks}
    with pytest.raises(ValueError, match="horizon needs 24"):
        make_plan(network, full, _window(0.1, n=10))
    with pytest.raises(ValueError, match="previous_settings"):
        make_plan(network, full, _window(0.1), previous_settings={"V9": 0.5})


def test_previous_settings_are_the_previous_control_of_the_solve(network) -> None:
    """The plan with previous settings is the controller's solve with those flows as u_prev."""
    vols = {t.name: 0.5 * t.max_volume for t in network.tanks}
    window = _window(0.8, std=0.1)
    previous = {"V2": 0.3, "V3": 0.6, "V4": 0.2, "V6": 0.9}
    plan = make_plan(network, vols, window, controller="mpc", previous_settings=previous)
    x = state_vector(network, vols)
    ref = MPCController(network, MPCSettings(skip_fill=0.0))
    ref.reset(u_prev=previous_flows(network, x, previous))
    action = ref.act(x, 0.0, window)
    assert plan.settings == pytest.approx(action.settings, abs=1e-9)
    assert plan.objective == pytest.approx(ref.last_plan.objective, rel=1e-12)
    assert previous_flows(network, x, None) is None
