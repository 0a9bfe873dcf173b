"""``[operations] uncertainty = "learned"``: the loop reconstructs the realized inflows from the
levels, learns the forecast's bias and spread from them and steers by it; ``GET
/operations/current`` shows what it learned; ``forecast_bias`` raises when a learned bias leaves
the band."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from backend.alarms.rules import evaluate, evaluated
from backend.config import load_settings
from backend.config.alarms import AlarmSettings
from backend.operations.learning import OperationsLearning
from solver.network import Network
from solver.uncertainty import InflowReconstruction
from tests.backend.alarm_helpers import facts
from tests.backend.ops_helpers import T0, fills, ops_app, step


def test_the_paper_loop_learns_nothing(tmp_path: Path, network: Network) -> None:
    with ops_app(tmp_path) as ops:
        ops.forecast(T0, level=0.3)
        ops.observe(step(0), fills(0.3, network))
        ops.at(step(0))
        got = ops.loop.tick()
        assert got is not None and got.learning is None
        now = ops.current()
        assert now["uncertainty"] == "paper" and now["learning"] is None


def test_the_learned_loop_reconstructs_learns_and_shows_it(
    tmp_path: Path, network: Network
) -> None:
    rng = np.random.default_rng(5)
    fill = [0.2 + 0.02 * rng.random(6) for _ in range(8)]
    with ops_app(tmp_path, uncertainty="learned") as ops:
        ops.forecast(T0, steps=200, level=0.3)
        steps = []
        for k in range(8):
            vols = {
                t.name: float(f * t.max_volume) for t, f in zip(network.tanks, fill[k], strict=True)
            }
            ops.observe(step(k), vols)
            ops.at(step(k))
            got = ops.loop.tick()
            assert got is not None and got.source == "plan", got
            steps.append(got)
        now = ops.current()
    assert now["uncertainty"] == "learned"
    learning = now["learning"]
    assert set(learning["inflows"]) == {w.name for w in network.inflows}
    assert learning["leads"][0] == 0 and learning["lead_minutes"][1] == 5.0
    # rows 0..4 realized by step 7 (w1 lags two steps): 1 + 2 + 3 + 4 + 5 pairs, forgotten a bit
    w2 = learning["inflows"]["w2"]
    assert w2["pooled_pairs"] == pytest.approx(15, rel=0.02) and w2["used"]
    assert steps[2].learning is not None and steps[2].learning["inflows"]["w2"]["pooled_pairs"] == 0
    # the realized inflows are the mass balance of the same volumes and settings
    rec = InflowReconstruction(network)
    row = None
    for k in range(7):
        v0 = np.array(fill[k]) * [t.max_volume for t in network.tanks]
        v1 = np.array(fill[k + 1]) * [t.max_volume for t in network.tanks]
        row = rec.add(k, v0, v1, steps[k].settings)
    assert row is not None
    shown = learning["realized"]["flows_m3s"]
    for i, w in enumerate(network.inflows):
        assert shown[w.name] == pytest.approx(row.flows[i], rel=1e-9, abs=1e-12)


def _learning(scale: float, offset: float, used: bool = True) -> dict:
    inflow = {"used": used, "scale": [1.0, scale], "offset_m3s": [0.0, offset]}
    return {"leads": [0, 1], "inflows": {"w3": inflow}}


def test_a_bias_outside_the_band_raises_forecast_bias() -> None:
    rules = AlarmSettings(forecast_scale_band=1.25, forecast_offset_m3s=0.05)
    base = facts(None)
    assert "forecast_bias" not in evaluated(base)  # the paper's: nothing to judge
    inside = replace(base, learning=_learning(0.85, 0.02))
    assert "forecast_bias" in evaluated(inside)
    assert [c for c in evaluate(inside, rules) if c.rule == "forecast_bias"] == []
    low = [c for c in evaluate(replace(base, learning=_learning(0.7, 0.0)), rules)]
    bias = [c for c in low if c.rule == "forecast_bias"]
    assert [c.key for c in bias] == ["forecast_bias:w3"]
    assert bias[0].detail["scale"] == 0.7 and bias[0].detail["leads"] == [1]
    assert "multiplicative bias of 0.70" in bias[0].message
    off = [c for c in evaluate(replace(base, learning=_learning(1.0, 0.1)), rules)]
    assert any("additive bias of +0.100 m3/s" in c.message for c in off)
    unused = replace(base, learning=_learning(0.5, 0.5, used=False))
    assert [c for c in evaluate(unused, rules) if c.rule == "forecast_bias"] == []


def test_a_gap_restarts_the_reconstruction(network: Network) -> None:
    learn = OperationsLearning(network, 4, 0.9)
    v = np.array([0.3 * t.max_volume for t in network.tanks])
    learn.applied(step(0), v, {})
    learn.observe(step(2), v)  # step 1 is missing: nothing is reconstructed
    assert learn.last_row is None


def test_operations_learning_settings_reach_the_learner_and_a_bad_one_is_refused(
    tmp_path: Path,
) -> None:
    """``[operations.learning]`` is solver.uncertainty.LearningSettings: a window of 48 steps
    reaches the loop's learner; an unknown key or a value out of range is refused, naming it."""
    with ops_app(
        tmp_path, uncertainty="learned", learning={"memory": "window", "window": 48}
    ) as ops:
        assert ops.loop.learning is not None
        got = ops.loop.learning.learner.settings
        assert (got.memory, got.window, got.forgetting) == ("window", 48, 0.998)
    config = tmp_path / "ccmpc.toml"
    for table, field in (("forgetting = 1.5", "forgetting"), ("bogus = 1", "bogus")):
        config.write_text(
            f'[operations]\nuncertainty = "learned"\n[operations.learning]\n{table}\n'
        )
        with pytest.raises(ValueError, match=rf"operations\.learning(\.{field})?[\s\S]*{field}"):
            load_settings(config)
