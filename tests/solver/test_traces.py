"""The trace-name contract: the names stored runs and the dashboard rely on, the catalogue,
the assembly of a run's traces. (That a real run has exactly these names:
tests/solver/test_simulation.py.)"""

from __future__ import annotations

import json

import numpy as np
import pytest

from solver.evaluation import FAMILIES, GROUPS, PREDICTING, TraceNames
from solver.network import Network


def test_single_names_keep_their_spelling(network: Network) -> None:
    n = TraceNames(network)
    assert n.volume("T1") == "V_T1"
    assert n.setting("V2") == "setting_V2"
    assert n.planned("V2") == "planned_V2"
    assert n.realized("V2") == "realized_V2"
    assert n.realized_mean("V2") == "realized_mean_V2"
    assert n.cso("T1") == "cso_T1"
    assert n.w_mean("w1") == "w_mean_w1"
    assert n.w_std("w1") == "w_std_w1"
    assert n.w_actual("w1") == "w_actual_w1"
    assert n.pred_volume("T1") == "pred_V_T1"
    assert n.pred_upper("T1") == "pred_upper_T1"
    assert n.pred_cso("T1") == "pred_cso_T1"
    assert PREDICTING == ("mpc", "ccmpc")


def test_all_names_in_run_order(network: Network) -> None:
    n = TraceNames(network)
    names = n.all(predictions=False)
    assert names[:2] == ["time", "V_T1"]
    i = names.index("setting_V2")
    assert names[i : i + 5] == [
        "setting_V2",
        "planned_V2",
        "realized_V2",
        "realized_mean_V2",
        "setting_V3",
    ]
    assert names[-3:] == ["solve_time", "solved", "fallback"]
    with_pred = n.all(predictions=True)
    assert with_pred[: len(names)] == names
    assert with_pred[len(names) : len(names) + 4] == [
        "pred_V_T1",
        "pred_upper_T1",
        "pred_cso_T1",
        "pred_V_T2",
    ]
    assert len(set(with_pred)) == len(with_pred)
    tanks, orifices = len(network.tanks), len(network.controlled)
    structures, inflows = len(network.structures()), len(network.inflows)
    assert len(names) == 4 + tanks + 4 * orifices + structures + 3 * inflows
    assert len(with_pred) == len(names) + 3 * tanks


def test_the_catalogue_describes_every_family(network: Network) -> None:
    n = TraceNames(network)
    cat = n.catalogue()
    json.dumps(cat, allow_nan=False)
    assert [f["family"] for f in cat] == list(FAMILIES)
    by = {f["family"]: f for f in cat}
    assert by["volume"]["pattern"] == "V_{tank}" and by["volume"]["unit"] == "m3"
    assert by["volume"]["names"] == [f"V_{t.name}" for t in network.tanks]
    assert by["cso"]["names"] == [f"cso_{label}" for _, label, _ in network.structures()]
    assert by["setting"]["over"] == "orifice" and by["setting"]["unit"] == "1"
    assert by["time"]["pattern"] == "time" and by["time"]["names"] == ["time"]
    assert by["pred_volume"]["controllers"] == ["mpc", "ccmpc"]
    assert by["w_actual"]["controllers"] is None
    for fam in cat:
        assert fam["description"] and fam["unit"]
        if fam["over"] is not None:  # the pattern gives every name
            items = n.items[fam["over"]]
            assert fam["names"] == [fam["pattern"].replace(f"{{{fam['over']}}}", i) for i in items]
    assert sorted(x for f in cat for x in f["names"]) == sorted(n.all(predictions=True))


def test_assemble_copies_each_column_in_order(network: Network) -> None:
    n = TraceNames(network)
    m = 5
    rng = np.random.default_rng(1)
    width = {
        "tank": len(network.tanks),
        "orifice": len(network.controlled),
        "structure": len(network.structures()),
        "inflow": len(network.inflows),
    }
    series = {}
    for g in GROUPS:
        for f in g.families:
            shape = (m,) if g.over is None else (m, width[g.over])
            series[f.key] = rng.normal(size=shape)
    traces = n.assemble(series, predictions=False)
    assert list(traces) == n.all(predictions=False)
    np.testing.assert_array_equal(traces["V_T3"], series["volume"][:, 2])
    np.testing.assert_array_equal(traces["solved"], series["solved"])
    assert traces["V_T3"].flags.c_contiguous and traces["V_T3"].base is None  # a copy
    series["volume"][0, 2] = 99.0
    assert traces["V_T3"][0] != 99.0
    with_pred = n.assemble(series, predictions=True)
    assert list(with_pred) == n.all(predictions=True)
    np.testing.assert_array_equal(with_pred["pred_cso_T2"], series["pred_cso"][:, 1])
    with pytest.raises(KeyError):
        n.assemble({k: v for k, v in series.items() if k != "cso"}, predictions=False)
