"""Forecast uploads: every problem of an inflow JSON document."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

import pytest

from tests.backend.upload_helpers import (
    NAMES,
    Case,
    delete_at,
    find,
    inflow_doc,
    inflow_errors,
    set_at,
    stamp,
)

# --- JSON problems -----------------------------------------------------------------------------


def _doc_bytes(change: Callable[[dict[str, Any]], object]) -> Callable[[], bytes]:
    def make() -> bytes:
        doc = inflow_doc()
        change(doc)
        return json.dumps(doc).encode()

    return make


JSON_CASES: list[Case] = [
    (
        "malformed",
        lambda: b'{\n  "reference_time": "2026-12-13T06:00Z",\n  "dt": 300,,\n}',
        {},
        {"row": 3, "field": None, "contains": "malformed JSON: Expecting property name"},
    ),
    ("truncated", lambda: json.dumps(inflow_doc()).encode()[:-5], {}, {"row": 1}),
    (
        "too deep",
        lambda: b'{"inflows": ' + b"[" * 40 + b"]" * 40 + b"}",
        {},
        {"row": 1, "contains": "nested too deeply"},
    ),
    ("top-level array", lambda: b"[1, 2]", {}, {"field": None, "contains": "must be an object"}),
    ("top-level string", lambda: b'"x"', {}, {"field": None, "contains": "not a string"}),
    ("empty", lambda: b"  \n", {}, {"contains": "empty"}),
    ("not utf-8", lambda: b'{"reference_time": "\xe9"}', {}, {"row": 1, "contains": "UTF-8"}),
    (
        "string number",
        _doc_bytes(set_at(["inflows", "w3", "mean", 2], "1.5")),
        {},
        {"field": "inflows.w3.mean[2]", "contains": "valid number"},
    ),
    (
        "boolean",
        _doc_bytes(set_at(["inflows", "w2", "std", 0], True)),
        {},
        {"field": "inflows.w2.std[0]", "contains": "valid number"},
    ),
    (
        "number too large",
        _doc_bytes(set_at(["inflows", "w2", "std", 1], 10**400)),
        {},
        {"field": "inflows.w2.std[1]", "contains": "too large"},
    ),
    (
        "missing mean",
        _doc_bytes(delete_at(["inflows", "w2", "mean"])),
        {},
        {"field": "inflows.w2.mean", "contains": "required"},
    ),
    (
        "extra field",
        _doc_bytes(set_at(["inflows", "w1", "p90"], [1.0])),
        {},
        {"field": "inflows.w1.p90", "contains": "unexpected field"},
    ),
    ("extra top field", _doc_bytes(set_at(["source"], "x")), {}, {"field": "source"}),
    (
        "inflows not an object",
        _doc_bytes(set_at(["inflows"], [1, 2])),
        {},
        {"field": "inflows", "contains": "valid dictionary"},
    ),
    (
        "missing reference time",
        _doc_bytes(delete_at(["reference_time"])),
        {},
        {"field": "reference_time", "contains": "required"},
    ),
    (
        "bad reference time",
        _doc_bytes(set_at(["reference_time"], "yesterday")),
        {},
        {"field": "reference_time", "contains": "unparseable time 'yesterday'"},
    ),
    # adapted: 600 s is resampled now; 420 s does not divide 300 s
    ("dt", _doc_bytes(set_at(["dt"], 420)), {}, {"field": "dt", "contains": "420 s does not"}),
    (
        "nan literal",
        lambda: json.dumps(inflow_doc()).replace("]", ", NaN]", 1).encode(),
        {},
        {"field": "inflows.w1.mean[4]", "contains": "NaN or infinite"},
    ),
    (
        "infinity",
        _doc_bytes(set_at(["inflows", "w5", "std", 3], float("inf"))),
        {},
        {"field": "inflows.w5.std[3]", "contains": "NaN or infinite"},
    ),
    (
        "negative",
        _doc_bytes(set_at(["inflows", "w6", "mean", 1], -0.25)),
        {},
        {"field": "inflows.w6.mean[1]", "contains": "negative mean -0.25"},
    ),
    (
        "mean lengths differ",
        _doc_bytes(set_at(["inflows", "w4", "mean"], [1.0, 2.0])),
        {},
        {"field": "inflows.w4.mean", "contains": "2 values, but inflows.w1.mean has 4"},
    ),
    (
        "std length differs",
        _doc_bytes(set_at(["inflows", "w1", "std"], [1.0] * 5)),
        {},
        {"field": "inflows.w1.std", "contains": "5 values"},
    ),
    (
        "unknown point",
        _doc_bytes(set_at(["inflows", "w7"], {"mean": [1.0] * 4})),
        {},
        {"field": "inflows.w7", "contains": "known inflow points: w1, w2, w3, w4, w5, w6"},
    ),
    (
        "missing point",
        _doc_bytes(delete_at(["inflows", "w6"])),
        {},
        {"field": "inflows.w6", "contains": "missing inflow point w6"},
    ),
    (
        "same point twice",
        _doc_bytes(set_at(["inflows", "W1"], {"mean": [1.0] * 4})),
        {},
        {"field": "inflows.W1", "contains": "given twice"},
    ),
    (
        "duplicate key",
        lambda: json.dumps(inflow_doc()).replace('"w2":', '"w1":').encode(),
        {},
        {"field": "inflows.w1", "contains": "duplicate key 'w1'"},
    ),
    (
        "too short",
        _doc_bytes(lambda d: None),
        {"min_steps": 5},
        {"field": None, "contains": "4 time steps of 300 s given, at least 5 needed"},
    ),
    (
        "empty lists",
        lambda: json.dumps(
            {"reference_time": stamp(0), "inflows": {n: {"mean": []} for n in NAMES}}
        ).encode(),
        {},
        {"contains": "0 time steps"},
    ),
]


@pytest.mark.parametrize(
    ("make", "kwargs", "expected"),
    [case[1:] for case in JSON_CASES],
    ids=[case[0] for case in JSON_CASES],
)
def test_json_problem(
    make: Callable[[], bytes], kwargs: dict[str, Any], expected: dict[str, Any]
) -> None:
    problems = inflow_errors(make(), fmt="json", **kwargs)
    find(problems, **expected, column=None)


def test_json_problems_are_collected() -> None:
    doc = inflow_doc()
    doc["dt"] = 420  # adapted: 60 s is resampled now
    doc["reference_time"] = "soon"
    doc["inflows"]["w2"]["mean"][3] = -1.0
    del doc["inflows"]["w5"]
    problems = inflow_errors(json.dumps(doc).encode(), fmt="json")
    assert [p.field for p in problems] == [
        "reference_time",
        "dt",
        "inflows.w5",
        "inflows.w2.mean[3]",
    ]
