"""RunParams: defaults, every bound, the messages that name the field, the forecast it steers by."""

from __future__ import annotations

import dataclasses
import math
import typing
from typing import Any

import numpy as np
import pytest
from pydantic import BaseModel, TypeAdapter, ValidationError

from solver.forecast import InflowForecast, synthetic
from solver.network import Network
from solver.plant import Gamma, Horizon, Must, ParamError, RunParams, forecast_for, rules


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("event", "jan1999", "event.*oct2005"),
        ("controller", "pid", "controller.*ccmpc"),
        ("gamma", 0.0, "gamma"),
        ("gamma", 1.5, "gamma"),
        ("gamma", math.nan, "gamma"),
        ("bound", -0.1, "bound"),
        ("scale", -1.0, "scale"),
        ("offset", math.inf, "offset"),
        ("horizon", 0, "horizon"),
        ("horizon", 2.5, "horizon"),
        ("seed", 1.5, "seed"),
        ("outflow_limit", "cubic", "outflow_limit"),
        ("solver", "gurobi", "solver.*highs"),
        ("formulation", "mine", "formulation.*priority"),
    ],
)
def test_run_params_validate(network: Network, field: str, value: Any, match: str) -> None:
    params = RunParams(**{field: value})
    with pytest.raises(ValueError, match=match) as err:
        params.validate(network)
    assert isinstance(err.value, ParamError) and err.value.field == field
    assert str(err.value).startswith(field)  # what the CLI and the API read the field from


def test_run_params_defaults_are_valid(network: Network) -> None:
    params = RunParams()
    params.validate(network)
    assert RunParams.from_dict(params.to_dict()) == params
    assert params.to_dict()["controller"] == "ccmpc" and params.to_dict()["gamma"] == 0.9
    RunParams(gamma=1.0, bound=0.0, scale=0.0, offset=-0.1, horizon=1, seed=3).validate(network)
    assert RunParams.from_dict({**params.to_dict(), "forecast_id": 3}) == params
    assert dataclasses.replace(params, gamma=0.7).gamma == 0.7


def test_the_solver_and_formulation_are_the_apis_and_stay_unset_by_default(
    network: Network,
) -> None:
    from backend.api.schemas import RunRequest
    from backend.vocabulary import SolverName
    from solver.qp import FORMULATIONS, SOLVERS

    # unset stays unset: the stored parameters (and sweep members' keys) of runs that do not
    # name them are those of before the two fields existed
    assert RunParams(controller="mpc").for_network(network).solver is None
    assert "solver" not in {k for k, v in RunParams().to_dict().items() if v is not None}
    assert RunParams(solver="highs", formulation="priority").for_network(network).solver == "highs"
    assert set(typing.get_args(SolverName)) == set(SOLVERS)
    formulation = RunRequest.model_fields["formulation"].annotation
    assert set(typing.get_args(typing.get_args(formulation)[0])) == set(FORMULATIONS)
    assert RunRequest.model_fields["solver"].default is None


def test_the_first_field_in_error_is_named(network: Network) -> None:
    with pytest.raises(ParamError) as err:
        RunParams(event="nope", gamma=2.0).validate(network)
    assert err.value.field == "event"
    with pytest.raises(ParamError) as err:
        RunParams(gamma=2.0, horizon=0).validate(network)
    assert err.value.field == "gamma"


#: (field, inside the bounds (accepted), outside (rejected)): every bound from both sides
BOUNDS = [
    ("gamma", [1e-9, 0.5, 1.0, 1], [0.0, -0.1, 1.0 + 1e-9, math.nan, math.inf, "0.5", True]),
    ("bound", [0.0, 0.5, 10.0, 3], [-1e-9, 10.0 + 1e-9, math.nan, math.inf, None]),
    ("scale", [0.0, 1.0, 10.0], [-1e-9, 10.5, math.nan, -math.inf]),
    ("offset", [-10.0, 0.0, 0.02, 10.0], [-10.5, 10.0 + 1e-9, math.nan, math.inf]),
    ("horizon", [1, 24, 288], [0, -1, 289, 2.5, 2.0, True, "24", None]),
    ("seed", [None, 0, 3, 2**40], [-1, 1.5, True, "3"]),
]


@pytest.mark.parametrize(("field", "good", "bad"), BOUNDS, ids=[b[0] for b in BOUNDS])
def test_every_bound(field: str, good: list[Any], bad: list[Any]) -> None:
    for value in good:
        RunParams(**{field: value}).check()
    for value in bad:
        with pytest.raises(ParamError) as err:
            RunParams(**{field: value}).check()
        assert err.value.field == field
        assert str(err.value) == f"{field} must be {rules()[field].requirement}, got {value!r}"


def test_the_messages_keep_their_words() -> None:
    """The CLI's and the API's tests (and users' scripts) match these texts."""
    cases = {
        "gamma must be in (0, 1], got 2.0": RunParams(gamma=2.0),
        "bound must be a finite number >= 0 and <= 10, got -0.1": RunParams(bound=-0.1),
        "horizon must be an integer >= 1 and <= 288, got 0": RunParams(horizon=0),
        "seed must be an integer >= 0 or None, got 1.5": RunParams(seed=1.5),  # type: ignore[arg-type]
        "outflow_limit must be one of linear, orifice, got 'cubic'": RunParams(
            outflow_limit="cubic"
        ),
    }
    for text, params in cases.items():
        with pytest.raises(ParamError) as err:
            params.check()
        assert str(err.value) == text


def _bounds(hint: Any) -> dict[str, float]:
    return {
        a: float(getattr(m, a))
        for extra in typing.get_args(hint)[1:]
        for m in getattr(extra, "metadata", [])
        for a in ("gt", "ge", "lt", "le")
        if hasattr(m, a)
    }


def test_every_message_states_its_bounds() -> None:
    hints = typing.get_type_hints(RunParams, include_extras=True)
    for name, rule in rules().items():
        (must,) = [m for m in hints[name].__metadata__ if isinstance(m, Must)]
        assert must.text == rule.requirement
        for bound in _bounds(hints[name]).values():
            assert f"{bound:g}" in rule.requirement, (name, bound)
    assert list(rules()) == ["gamma", "bound", "scale", "offset", "horizon", "seed"]


def test_the_api_request_has_the_same_bounds_and_defaults() -> None:
    """backend.api.schemas.RunRequest repeats the bounds until it is built from RunParams."""
    from backend.api.schemas import RunRequest

    hints = typing.get_type_hints(RunParams, include_extras=True)
    defaults = RunParams()
    for name in rules():
        info = RunRequest.model_fields[name]
        request = {
            a: float(getattr(m, a))
            for m in info.metadata
            for a in ("gt", "ge", "lt", "le")
            if hasattr(m, a)
        }
        assert request == _bounds(hints[name]), name
        assert info.default == getattr(defaults, name), name


def test_a_pydantic_model_can_reuse_the_types() -> None:
    class Request(BaseModel):
        gamma: Gamma = 0.9
        horizon: Horizon = 24

    assert Request(gamma=1, horizon=288).gamma == 1.0
    with pytest.raises(ValidationError):
        Request(horizon=289)
    schema = Request.model_json_schema()["properties"]
    assert schema["gamma"]["exclusiveMinimum"] == 0 and schema["horizon"]["maximum"] == 288
    # and the whole dataclass from JSON-like input, in pydantic's lax mode
    params = TypeAdapter(RunParams).validate_python({"gamma": 0.8, "horizon": "12"})
    assert params == RunParams(gamma=0.8, horizon=12)


# --------------------------------------------------------------------------------------------
# The forecast a run steers by


@pytest.fixture
def actual() -> InflowForecast:
    mean = np.abs(np.random.default_rng(0).normal(0.5, 0.2, size=(40, 2)))
    return InflowForecast(("w1", "w2"), mean, np.zeros_like(mean), 300.0, 0.0, {"kind": "perfect"})


def test_rule_based_controllers_get_no_forecast(actual: InflowForecast) -> None:
    for name in ("static", "bc", "efd"):
        assert forecast_for(RunParams(controller=name), actual) is None
        assert forecast_for(RunParams(controller=name), actual, given=actual) is None


def test_a_given_forecast_replaces_the_synthetic_one(actual: InflowForecast) -> None:
    given = synthetic(actual, scale=2.0)
    for name in ("mpc", "ccmpc"):
        assert forecast_for(RunParams(controller=name, scale=0.5, seed=3), actual, given) is given


def test_synthetic_forecasts_follow_the_params(actual: InflowForecast) -> None:
    p = RunParams(controller="mpc", scale=1.1, offset=0.01, bound=0.5)
    mpc = forecast_for(p, actual)
    assert mpc is not None and (mpc.std == 0).all()
    np.testing.assert_array_equal(mpc.mean, synthetic(actual, scale=1.1, offset=0.01).mean)
    cc = forecast_for(dataclasses.replace(p, controller="ccmpc"), actual)
    assert cc is not None
    np.testing.assert_array_equal(cc.std, synthetic(actual, bound=0.5).std)
    # seeded: MPC takes CC-MPC's draw of the expectation, without the deviation
    mpc_s = forecast_for(dataclasses.replace(p, seed=7), actual)
    cc_s = forecast_for(dataclasses.replace(p, controller="ccmpc", seed=7), actual)
    assert mpc_s is not None and cc_s is not None
    np.testing.assert_array_equal(mpc_s.mean, cc_s.mean)
    assert (mpc_s.std == 0).all() and (cc_s.std > 0).any()
    assert not np.array_equal(mpc_s.mean, mpc.mean)


def test_the_event_left_out_is_the_networks_own_default() -> None:
    from solver.network import load_network

    astlingen, theta = load_network("astlingen"), load_network("theta")
    assert RunParams().event is None
    assert RunParams().for_network(astlingen).event == "oct2005"
    assert RunParams(network="theta").for_network(theta).event == "model"
    assert RunParams(event="aug2000").for_network(astlingen).event == "aug2000"  # kept
    assert RunParams().for_network(astlingen).to_dict()["event"] == "oct2005"  # stored resolved
    with pytest.raises(ParamError, match="unknown event 'oct2005'"):
        RunParams(event="oct2005", network="theta").validate(theta)
