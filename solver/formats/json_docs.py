"""JSON uploads: the pydantic documents, guards against duplicate keys and deep nesting, and
the inflow and rain readers."""

from __future__ import annotations

import json
import math
import re
from collections import Counter
from collections.abc import Mapping, Sequence
from datetime import datetime
from typing import Any, Protocol, TypeVar

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError

from solver.formats.common import (
    INFLOW,
    RAIN,
    Kind,
    Table,
    decode,
    lookup,
    missing_point,
    unknown_point,
)
from solver.formats.problems import Problems, short
from solver.formats.resampling import StepError, check_step
from solver.formats.timeaxis import check_horizon, parse_time, time_problem

MAX_JSON_DEPTH = 16  # the formats need 4 levels of nesting

# a string (an unterminated one runs to the end: every match attempt at a quote succeeds, so the
# scan stays linear; with only terminated strings matching, each quote of a long unterminated
# string restarted a scan to the end, quadratic in the upload's size) or a bracket
_JSON_TOKEN = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*(?:"|\\?\Z)|[\[\]{}]', re.S)
_T = TypeVar("_T")


class _Strict(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid")


class _Series(Protocol):
    """The series of one point: its values (named per kind) and an optional std."""

    @property
    def std(self) -> list[float] | None: ...

    def value_list(self) -> list[float]: ...


class _InflowSeries(_Strict):
    mean: list[float]
    std: list[float] | None = None

    def value_list(self) -> list[float]:
        return self.mean


class _InflowDoc(_Strict):
    reference_time: str
    dt: float | None = None
    inflows: dict[str, _InflowSeries]


class _GaugeSeries(_Strict):
    intensity: list[float]
    std: list[float] | None = None

    def value_list(self) -> list[float]:
        return self.intensity


class _RainDoc(_Strict):
    reference_time: str
    dt: float | None = None
    gauges: dict[str, _GaugeSeries] | None = None
    members: list[dict[str, list[float]]] | None = None


class _JsonObject(dict[str, Any]):
    """A JSON object that remembers the keys it saw more than once."""

    duplicates: tuple[str, ...] = ()


def _pairs(pairs: list[tuple[str, Any]]) -> _JsonObject:
    obj = _JsonObject()
    dups = []
    for key, value in pairs:
        if key in obj:
            dups.append(key)
        obj[key] = value
    if dups:
        obj.duplicates = tuple(dups)
    return obj


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _loc_path(loc: Sequence[int | str]) -> str:
    path = ""
    for part in loc:
        path = f"{path}[{part}]" if isinstance(part, int) else _join(path, str(part))
    return path


def _json_type(value: object) -> str:
    names = {dict: "an object", list: "an array", str: "a string", bool: "a boolean"}
    for t, name in names.items():
        if isinstance(value, t):
            return name
    return "null" if value is None else "a number"


def _json_depth_exceeded(text: str) -> int | None:
    """The line where nesting first goes deeper than MAX_JSON_DEPTH, or None."""
    depth = 0
    for m in _JSON_TOKEN.finditer(text):
        token = m.group()
        if token in ("[", "{"):
            depth += 1
            if depth > MAX_JSON_DEPTH:
                return text.count("\n", 0, m.start()) + 1
        elif token in ("]", "}"):
            depth -= 1
    return None


def _find_duplicates(node: object, path: str, problems: Problems) -> None:
    if isinstance(node, dict):
        for key in getattr(node, "duplicates", ()):
            problems.add(
                f"duplicate key {short(key)}: a JSON object must not repeat a key",
                field=_join(path, key),
            )
        for key, value in node.items():
            if isinstance(value, dict | list):
                _find_duplicates(value, _join(path, key), problems)
    elif isinstance(node, list):
        for i, value in enumerate(node):
            if isinstance(value, dict | list):
                _find_duplicates(value, f"{path}[{i}]", problems)


def _load_json(data: bytes, problems: Problems) -> dict[str, Any] | None:
    text = decode(data, problems)
    if text is None:
        return None
    line = _json_depth_exceeded(text)
    if line is not None:
        problems.add(
            f"JSON nested too deeply (more than {MAX_JSON_DEPTH} levels, from line {line})",
            row=line,
        )
        return None
    try:
        obj = json.loads(text, object_pairs_hook=_pairs)
    except json.JSONDecodeError as e:
        problems.add(f"malformed JSON: {e.msg} (line {e.lineno}, column {e.colno})", row=e.lineno)
        return None
    except (ValueError, RecursionError) as e:  # e.g. an integer with too many digits
        problems.add(f"malformed JSON: {str(e).split(';')[0][:120]}")
        return None
    if not isinstance(obj, dict):
        problems.add(f"the JSON document must be an object {{...}}, not {_json_type(obj)}")
        return None
    _find_duplicates(obj, "", problems)
    return obj


_M = TypeVar("_M", bound=BaseModel)


def _validate(model: type[_M], obj: dict[str, Any], problems: Problems) -> _M | None:
    try:
        return model.model_validate(obj)
    except ValidationError as e:
        for err in e.errors(include_url=False):
            kind, msg, given = err["type"], err["msg"], err.get("input")
            if kind == "missing":
                msg = "required field is missing"
            elif kind == "extra_forbidden":
                msg = "unexpected field"
            elif kind == "float_type" and isinstance(given, int) and not isinstance(given, bool):
                msg = "number too large"
            else:
                msg = f"{msg}, got {_json_type(given)} {short(given)}"
            problems.add(msg, field=_loc_path(err["loc"]))
        return None


def _json_header(
    reference_time: str, given_dt: float | None, dt: float, problems: Problems
) -> datetime | None:
    """The reference time (or None and a problem); a problem if ``dt`` is given and not the
    network's."""
    t0 = parse_time(reference_time)
    if t0 is None:
        problems.add(time_problem(reference_time), field="reference_time")
    if given_dt is not None and given_dt != dt:  # a step resampling cannot bring onto dt
        try:
            check_step(given_dt, dt)
        except StepError as exc:
            problems.add(str(exc), field="dt")
        else:
            problems.add(f"dt must be {dt:g} s, got {given_dt:g}", field="dt")
    return t0


def _match_keys(
    mapping: dict[str, _T],
    kind: Kind,
    names: tuple[str, ...],
    prefix: str,
    problems: Problems,
) -> dict[int, tuple[str, _T]]:
    """point -> (key as given, value) for the keys of a JSON object naming points."""
    points = lookup(names)
    found: dict[int, tuple[str, _T]] = {}
    for key, value in mapping.items():
        p = points.get(key.strip().casefold())
        if p is None:
            problems.add(unknown_point(kind, names, key), field=_join(prefix, key))
        elif p in found:
            problems.add(
                f"{kind.what} {names[p]} given twice (as {found[p][0]!r} and {key!r})",
                field=_join(prefix, key),
            )
        else:
            found[p] = (key, value)
    for p, name in enumerate(names):
        if p not in found:
            problems.add(missing_point(kind, names, name, "not given"), field=_join(prefix, name))
    return found


def _common_length(lists: list[tuple[str, str, list[float]]], problems: Problems) -> int:
    """The length all lists share (the most common one); the others are problems."""
    if not lists:
        return 0
    lengths = Counter(len(values) for _, _, values in lists)
    n = lengths.most_common(1)[0][0]
    ref = next(path for path, _, values in lists if len(values) == n)
    for path, _, values in lists:
        if len(values) != n:
            problems.add(
                f"{len(values)} values, but {ref} has {n}: all lists must have the same length",
                field=path,
            )
    return n


def _json_values(path: str, label: str, values: list[float], problems: Problems) -> np.ndarray:
    arr = np.asarray(values, dtype=float).reshape(-1)
    finite = np.isfinite(arr)
    for i in np.flatnonzero(~finite | (np.where(finite, arr, 0.0) < 0)):
        x = float(arr[i])
        if math.isfinite(x):
            problems.add(f"negative {label} {x:g}; it must be >= 0", field=f"{path}[{i}]")
        else:
            problems.add(
                f"{label} is {x}: NaN or infinite values are not allowed", field=f"{path}[{i}]"
            )
    return arr + 0.0


_List = tuple[str, str, list[float]]  # (JSON path, label, values)


def read_inflow_json(
    data: bytes, names: tuple[str, ...], need: int, dt: float, problems: Problems
) -> Table | None:
    doc = _document(_InflowDoc, data, problems)
    if doc is None:
        return None
    t0 = _json_header(doc.reference_time, doc.dt, dt, problems)
    found = _match_keys(doc.inflows, INFLOW, names, "inflows", problems)
    return _series_table(found, INFLOW, "inflows", t0, len(names), need, dt, problems)


def read_rain_json(
    data: bytes, names: tuple[str, ...], need: int, dt: float, problems: Problems
) -> Table | None:
    doc = _document(_RainDoc, data, problems)
    if doc is None:
        return None
    t0 = _json_header(doc.reference_time, doc.dt, dt, problems)
    if doc.gauges is not None and doc.members is not None:
        problems.add(
            "'gauges' and 'members' exclude each other: give per-gauge intensity (with an "
            "optional std) or an ensemble of members, not both",
            field="members",
        )
        return None
    if doc.members is not None:
        return _members_table(doc.members, t0, names, need, dt, problems)
    if doc.gauges is not None:
        found = _match_keys(doc.gauges, RAIN, names, "gauges", problems)
        return _series_table(found, RAIN, "gauges", t0, len(names), need, dt, problems)
    problems.add(
        "required field is missing: give 'gauges' (or 'members' for an ensemble)",
        field="gauges",
    )
    return None


def _document(model: type[_M], data: bytes, problems: Problems) -> _M | None:
    obj = _load_json(data, problems)
    return None if obj is None else _validate(model, obj, problems)


def _arrays(
    lists: list[_List], need: int, dt: float, problems: Problems
) -> tuple[int, dict[str, np.ndarray]]:
    """The common length of the lists and each list as an array (by path), checked."""
    steps = _common_length(lists, problems)
    arrays = {path: _json_values(path, label, vals, problems) for path, label, vals in lists}
    check_horizon(steps, need, dt, problems)
    return steps, arrays


def _series_table(
    found: Mapping[int, tuple[str, _Series]],
    kind: Kind,
    prefix: str,
    t0: datetime | None,
    n: int,
    need: int,
    dt: float,
    problems: Problems,
) -> Table | None:
    """The table of per-point series (``inflows``, ``gauges``), once every list is valid."""
    lists: list[_List] = []
    for _, (key, series) in sorted(found.items()):
        lists.append((f"{prefix}.{key}.{kind.value}", kind.value, series.value_list()))
        if series.std is not None:
            lists.append((f"{prefix}.{key}.std", "std", series.std))
    steps, arrays = _arrays(lists, need, dt, problems)
    if problems or t0 is None:
        return None
    value = np.zeros((1, steps, n))
    std = np.zeros((steps, n))
    for p, (key, series) in found.items():
        value[0, :, p] = arrays[f"{prefix}.{key}.{kind.value}"]
        if series.std is not None:
            std[:, p] = arrays[f"{prefix}.{key}.std"]
    has_std = any(series.std is not None for _, series in found.values())
    return Table(t0, value, None if kind.std_none and not has_std else std, "json")


def _members_table(
    members: list[dict[str, list[float]]],
    t0: datetime | None,
    names: tuple[str, ...],
    need: int,
    dt: float,
    problems: Problems,
) -> Table | None:
    """The table of a rain ensemble (``members``), once every list is valid."""
    if not members:
        problems.add("an ensemble needs at least one member", field="members")
        return None
    found_m = [
        _match_keys(member, RAIN, names, f"members[{j}]", problems)
        for j, member in enumerate(members)
    ]
    lists: list[_List] = []
    for j, found in enumerate(found_m):
        for _, (key, values) in sorted(found.items()):
            lists.append((f"members[{j}].{key}", "intensity", values))
    steps, arrays = _arrays(lists, need, dt, problems)
    if problems or t0 is None:
        return None
    value = np.zeros((len(members), steps, len(names)))
    for j, found in enumerate(found_m):
        for p, (key, _) in found.items():
            value[j, :, p] = arrays[f"members[{j}].{key}"]
    return Table(t0, value, None, "json")
