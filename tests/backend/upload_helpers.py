"""Builders of forecast uploads and checks of their problems, shared by the test_uploads* files."""

from __future__ import annotations

import json
from collections.abc import Callable
from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np
import pytest

from solver.formats import (
    DEFAULT_DT,
    MAX_PROBLEMS,
    Problem,
    UploadError,
    parse_inflow,
    parse_rain,
)

NAMES = ("w1", "w2", "w3", "w4", "w5", "w6")
GAUGES = ("RG1", "RG2", "RG3", "RG4")
T0 = datetime(2026, 12, 13, 6, 0, tzinfo=UTC)
ANY: Any = object()


def stamp(k: int) -> str:
    return (T0 + timedelta(seconds=DEFAULT_DT * k)).strftime("%Y-%m-%dT%H:%M:%SZ")


def values(seed: int, *shape: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.0, 3.0, shape)


def to_bytes(lines: list[str], newline: str = "\n") -> bytes:
    return (newline.join(lines) + newline).encode()


def long_lines(
    mean: np.ndarray,
    std: np.ndarray | None = None,
    *,
    order: tuple[str, ...] = NAMES,
    sep: str = ",",
    key: str = "inflow",
    value: str = "mean",
) -> list[str]:
    """One line per (time, point); points in `order`, values written exactly (repr)."""
    header = ["time", key, value] + (["std"] if std is not None else [])
    lines = [sep.join(header)]
    for k in range(mean.shape[0]):
        for name in order:
            p = NAMES.index(name) if key == "inflow" else GAUGES.index(name)
            cells = [stamp(k), name, repr(float(mean[k, p]))]
            if std is not None:
                cells.append(repr(float(std[k, p])))
            lines.append(sep.join(cells))
    return lines


def wide_lines(mean: np.ndarray, std: np.ndarray | None = None, sep: str = ",") -> list[str]:
    header = ["time"] + [f"{n}_mean" for n in NAMES]
    if std is not None:
        header += [f"{n}_std" for n in NAMES]
    lines = [sep.join(header)]
    for k in range(mean.shape[0]):
        row = [stamp(k)] + [repr(float(x)) for x in mean[k]]
        if std is not None:
            row += [repr(float(x)) for x in std[k]]
        lines.append(sep.join(row))
    return lines


def base_long(steps: int = 3) -> list[str]:
    """A valid long inflow file: line 2 + 6 k + p holds step k of point NAMES[p]."""
    return long_lines(values(1, steps, 6), values(2, steps, 6))


def line_of(k: int, p: int) -> int:
    return 2 + 6 * k + p


def replace_value(lines: list[str], k: int, p: int, column: int, cell: str) -> list[str]:
    out = list(lines)
    cells = out[line_of(k, p) - 1].split(",")
    cells[column] = cell
    out[line_of(k, p) - 1] = ",".join(cells)
    return out


def inflow_doc(steps: int = 4, **changes: Any) -> dict[str, Any]:
    mean, std = values(3, steps, 6), values(4, steps, 6)
    doc: dict[str, Any] = {
        "reference_time": stamp(0),
        "dt": 300,
        "inflows": {
            n: {"mean": mean[:, p].tolist(), "std": std[:, p].tolist()} for p, n in enumerate(NAMES)
        },
    }
    doc.update(changes)
    return doc


def inflow_errors(data: bytes, fmt: str = "csv", **kwargs: Any) -> list[Problem]:
    with pytest.raises(UploadError) as info:
        parse_inflow(data, inflows=NAMES, fmt=fmt, **kwargs)
    return checked(info.value)


def rain_errors(data: bytes, fmt: str = "csv", **kwargs: Any) -> list[Problem]:
    with pytest.raises(UploadError) as info:
        parse_rain(data, gauges=GAUGES, fmt=fmt, **kwargs)
    return checked(info.value)


def checked(err: UploadError) -> list[Problem]:
    assert type(err) is UploadError
    assert 1 <= len(err.problems) <= MAX_PROBLEMS
    assert all(isinstance(p, Problem) for p in err.problems)
    assert str(err).startswith("upload rejected")
    return err.problems


def find(
    problems: list[Problem],
    contains: str = "",
    *,
    row: Any = ANY,
    column: Any = ANY,
    field: Any = ANY,
) -> Problem:
    """The problem at exactly (row, column, field) whose message contains `contains`."""
    for p in problems:
        if (
            (row is ANY or p.row == row)
            and (column is ANY or p.column == column)
            and (field is ANY or p.field == field)
            and contains.lower() in p.msg.lower()
        ):
            return p
    raise AssertionError(
        f"no problem {contains!r} at row={row} column={column} field={field} in "
        f"{[p.to_dict() for p in problems]}"
    )


def rain_long(intensity: np.ndarray, std: np.ndarray | None = None) -> list[str]:
    return long_lines(intensity, std, order=GAUGES, key="gauge", value="intensity")


def ensemble_lines(members: np.ndarray) -> list[str]:
    lines = ["time,gauge,intensity,member"]
    for j in range(members.shape[0]):
        for k in range(members.shape[1]):
            for name in GAUGES[::-1]:
                x = float(members[j, k, GAUGES.index(name)])
                lines.append(f"{stamp(k)},{name},{x!r},{j + 1}")
    return lines


def ensemble_doc(change: Callable[[dict[str, Any]], object]) -> Callable[[], bytes]:
    def make() -> bytes:
        members = values(29, 3, 3, 4)
        doc = {
            "reference_time": stamp(0),
            "dt": 300,
            "members": [{g: m[:, i].tolist() for i, g in enumerate(GAUGES)} for m in members],
        }
        change(doc)
        return json.dumps(doc).encode()

    return make


# a case of a parametrized problem test: (id, upload, parse arguments, where the problem is)
Case = tuple[str, Callable[[], bytes], dict[str, Any], dict[str, Any]]


def set_at(path: list[str | int], value: object) -> Callable[[dict[str, Any]], object]:
    def change(doc: dict[str, Any]) -> None:
        node: Any = doc
        for part in path[:-1]:
            node = node[part]
        node[path[-1]] = value

    return change


def delete_at(path: list[str]) -> Callable[[dict[str, Any]], object]:
    def change(doc: dict[str, Any]) -> None:
        node: Any = doc
        for part in path[:-1]:
            node = node[part]
        del node[path[-1]]

    return change
