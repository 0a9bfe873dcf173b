"""Forecast uploads: rain forecasts (CSV long/wide with ensembles, JSON gauges/members)."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from solver.formats import (
    ParsedRain,
    parse_rain,
)
from tests.backend.upload_helpers import (
    GAUGES,
    T0,
    Case,
    delete_at,
    ensemble_doc,
    ensemble_lines,
    find,
    rain_errors,
    rain_long,
    set_at,
    stamp,
    to_bytes,
    values,
)

# --- rain ----------------------------------------------------------------------------------------


def test_rain_long_round_trip() -> None:
    intensity, std = values(20, 6, 4), values(21, 6, 4)
    got = parse_rain(to_bytes(rain_long(intensity, std)), gauges=GAUGES, fmt="csv")
    assert isinstance(got, ParsedRain)
    assert got.layout == "long" and got.gauges == GAUGES and got.reference_time == T0
    assert got.intensity.shape == (1, 6, 4)
    np.testing.assert_array_equal(got.intensity[0], intensity)
    assert got.std is not None
    np.testing.assert_array_equal(got.std, std)


def test_rain_long_without_std_has_none() -> None:
    got = parse_rain(to_bytes(rain_long(values(22, 2, 4))), gauges=GAUGES, fmt="csv")
    assert got.std is None


def test_rain_long_ensemble() -> None:
    members = values(23, 3, 5, 4)
    lines = ensemble_lines(members)
    lines = [lines[0]] + sorted(lines[1:])  # time-major, member numbers 1..3
    got = parse_rain(to_bytes(lines), gauges=GAUGES, fmt="csv")
    assert got.intensity.shape == (3, 5, 4) and got.std is None
    np.testing.assert_array_equal(got.intensity, members)


def test_rain_wide_round_trip() -> None:
    intensity, std = values(24, 4, 4), values(25, 4, 4)
    lines = ["time,RG4,rg2,RG3_intensity,RG1,RG2_std"]
    for k in range(4):
        cells = [stamp(k)] + [repr(float(intensity[k, g])) for g in (3, 1, 2, 0)]
        lines.append(",".join(cells + [repr(float(std[k, 1]))]))
    got = parse_rain(to_bytes(lines), gauges=GAUGES, fmt="csv")
    assert got.layout == "wide" and got.intensity.shape == (1, 4, 4)
    np.testing.assert_array_equal(got.intensity[0], intensity)
    assert got.std is not None
    np.testing.assert_array_equal(got.std[:, 1], std[:, 1])
    np.testing.assert_array_equal(got.std[:, [0, 2, 3]], np.zeros((4, 3)))


def test_rain_wide_without_std_has_none() -> None:
    lines = ["time," + ",".join(GAUGES), f"{stamp(0)},0,1,2,3"]
    got = parse_rain(to_bytes(lines), gauges=GAUGES, fmt="csv")
    assert got.std is None
    np.testing.assert_array_equal(got.intensity, [[[0.0, 1.0, 2.0, 3.0]]])


def test_rain_json_gauges() -> None:
    intensity, std = values(26, 3, 4), values(27, 3, 4)
    doc = {
        "reference_time": "2026-12-13T07:00:00+01:00",
        "dt": 300.0,
        "gauges": {
            g: {"intensity": intensity[:, i].tolist(), "std": std[:, i].tolist()}
            for i, g in reversed(list(enumerate(GAUGES)))
        },
    }
    got = parse_rain(json.dumps(doc).encode(), gauges=GAUGES, fmt="json")
    assert got.layout == "json" and got.reference_time == T0
    np.testing.assert_array_equal(got.intensity[0], intensity)
    assert got.std is not None
    np.testing.assert_array_equal(got.std, std)


def test_rain_json_ensemble() -> None:
    members = values(28, 4, 3, 4)
    doc = {
        "reference_time": stamp(0),
        "members": [{g: m[:, i].tolist() for i, g in enumerate(GAUGES)} for m in members],
    }
    got = parse_rain(json.dumps(doc).encode(), gauges=GAUGES, fmt="json")
    assert got.intensity.shape == (4, 3, 4) and got.std is None
    np.testing.assert_array_equal(got.intensity, members)


def _rain_csv(change: Callable[[list[str]], list[str]], std: bool = True) -> Callable[[], bytes]:
    return lambda: to_bytes(change(rain_long(values(30, 3, 4), values(31, 3, 4) if std else None)))


def _ensemble_csv(change: Callable[[list[str]], list[str]]) -> Callable[[], bytes]:
    return lambda: to_bytes(change(ensemble_lines(values(32, 2, 3, 4))))


RAIN_CASES: list[Case] = [
    (
        "std and member columns",
        _rain_csv(lambda x: [x[0] + ",member"] + [line + ",0" for line in x[1:]]),
        {},
        {"row": 1, "column": "member", "contains": "exclude each other"},
    ),
    (
        "bad member",
        _ensemble_csv(lambda x: x[:5] + [x[5].replace(",1", ",first")] + x[6:]),
        {},
        {"row": 6, "column": "member", "contains": "integer >= 0"},
    ),
    (
        "missing member combination",
        _ensemble_csv(lambda x: x[:-1]),
        {},
        {"row": None, "column": "gauge", "contains": f"time {stamp(2)} and gauge RG1, member 2"},
    ),
    (
        "duplicate member row",
        _ensemble_csv(lambda x: x + [x[14]]),
        {},
        {"row": 26, "contains": "member 2 (first on line 15)"},
    ),
    (
        "unknown gauge",
        _rain_csv(lambda x: x[:3] + [x[3].replace("RG3", "RG9")] + x[4:]),
        {},
        {
            "row": 4,
            "column": "gauge",
            "contains": "unknown gauge 'RG9'; known gauges: RG1, RG2, RG3, RG4",
        },
    ),
    (
        "negative intensity",
        _rain_csv(lambda x: x[:2] + [x[2].split(",")[0] + ",RG2,-3"] + x[3:], std=False),
        {},
        {"row": 3, "column": "intensity", "contains": "negative intensity"},
    ),
    (
        "wide member column",
        lambda: to_bytes(["time,RG1,RG2,RG3,RG4,member", f"{stamp(0)},1,2,3,4,0"]),
        {},
        {"row": 1, "column": "member", "contains": "need the long layout"},
    ),
    (
        "wide missing gauge",
        lambda: to_bytes(["time,RG1,RG2,RG3", f"{stamp(0)},1,2,3"]),
        {},
        {"row": 1, "column": "RG4", "contains": "missing gauge RG4"},
    ),
]


@pytest.mark.parametrize(
    ("make", "kwargs", "expected"),
    [case[1:] for case in RAIN_CASES],
    ids=[case[0] for case in RAIN_CASES],
)
def test_rain_csv_problem(
    make: Callable[[], bytes], kwargs: dict[str, Any], expected: dict[str, Any]
) -> None:
    find(rain_errors(make(), **kwargs), **expected, field=None)


RAIN_JSON_CASES: list[Case] = [
    (
        "gauges and members",
        ensemble_doc(set_at(["gauges"], {g: {"intensity": [1.0] * 3} for g in GAUGES})),
        {},
        {"field": "members", "contains": "exclude each other"},
    ),
    (
        "neither",
        ensemble_doc(delete_at(["members"])),
        {},
        {"field": "gauges", "contains": "required"},
    ),
    ("no members", ensemble_doc(set_at(["members"], [])), {}, {"field": "members"}),
    (
        "member without a gauge",
        ensemble_doc(lambda d: d["members"][1].pop("RG4")),
        {},
        {"field": "members[1].RG4", "contains": "missing gauge RG4"},
    ),
    (
        "member length",
        ensemble_doc(set_at(["members", 2, "RG1"], [1.0])),
        {},
        {"field": "members[2].RG1", "contains": "1 values, but members[0].RG1 has 3"},
    ),
    (
        "member value",
        ensemble_doc(set_at(["members", 0, "RG2", 1], None)),
        {},
        {"field": "members[0].RG2[1]", "contains": "valid number"},
    ),
    (
        "member unknown gauge",
        ensemble_doc(set_at(["members", 0, "RG5"], [1.0] * 3)),
        {},
        {"field": "members[0].RG5", "contains": "known gauges"},
    ),
    (
        "member negative",
        ensemble_doc(set_at(["members", 1, "RG3", 2], -1)),
        {},
        {"field": "members[1].RG3[2]", "contains": "negative intensity"},
    ),
    (
        "too short",
        ensemble_doc(lambda d: None),
        {"min_steps": 4},
        {"field": None, "contains": "3 time steps of 300 s given, at least 4 needed"},
    ),
]


@pytest.mark.parametrize(
    ("make", "kwargs", "expected"),
    [case[1:] for case in RAIN_JSON_CASES],
    ids=[case[0] for case in RAIN_JSON_CASES],
)
def test_rain_json_problem(
    make: Callable[[], bytes], kwargs: dict[str, Any], expected: dict[str, Any]
) -> None:
    find(rain_errors(make(), fmt="json", **kwargs), **expected, column=None, row=None)
