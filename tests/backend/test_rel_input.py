"""Bad input: property-based tests of the forecast parsers and of the upload endpoint,
and the hostile requests the issue names (oversized, deep or huge JSON, wrong content types,
path-like file names, very long strings): each answered 4xx with nothing stored.

Hypothesis runs derandomized (the profile below: the same examples on every run and machine, no
example database) with bounded example counts; ``CCMPC_FUZZ_SCALE=10`` multiplies them for a
longer search. The schemathesis run against the OpenAPI document is in test_rel_schemathesis.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from hypothesis.configuration import set_hypothesis_home_dir

from solver.formats import DEFAULT_DT as DT
from solver.formats import (
    MAX_JSON_DEPTH,
    ParsedInflow,
    ParsedRain,
    UploadError,
    detect_format,
    parse_inflow,
    parse_rain,
)
from tests.backend.conftest import Api, forecast_bytes

V1 = "/api/v1"
# hypothesis keeps its caches in ./.hypothesis unless told otherwise: not in the source tree
set_hypothesis_home_dir(Path(tempfile.gettempdir()) / "ccmpc-hypothesis")
INFLOWS = ("w1", "w2", "w3", "w4", "w5", "w6")
GAUGES = ("RG1", "RG2", "RG3", "RG4")
SCALE = max(1, int(os.environ.get("CCMPC_FUZZ_SCALE", "1")))

settings.register_profile(
    "ccmpc",
    derandomize=True,
    database=None,
    deadline=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
PROFILE = settings.get_profile("ccmpc")


def examples(n: int) -> settings:
    return settings(PROFILE, max_examples=n * SCALE)


# --- strategies ---------------------------------------------------------------------------------

#: cells a broken file might hold instead of a number or a time
ODD_CELLS = st.sampled_from(
    [
        "",
        " ",
        "nan",
        "NaN",
        "inf",
        "-inf",
        "1e400",
        "-1",
        "-0",
        "+1",
        "0,5",
        "1.2.3",
        "abc",
        "0x10",
        "1_000",
        "\x00",
        "\u00a0",
        '"',
        "'",
        "2026-13-45T00:00",
        "9999-12-31T23:59:59+23:59",
        "0001-01-01T00:00:00+01:00",
        "2026-12-13T06:00:00Z",
        "w1",
        "RG1",
        "9" * 400,
        "é" * 50,
    ]
)


@st.composite
def valid_csv(draw: st.DrawFn, kind: str) -> tuple[bytes, dict[str, Any]]:
    """A valid forecast file and what it holds: wide or long layout, any delimiter, header
    case, time style, reference time and step count, with or without std (rain long: members)."""
    names = INFLOWS if kind == "inflow" else GAUGES
    key, value = ("inflow", "mean") if kind == "inflow" else ("gauge", "intensity")
    steps = draw(st.integers(1, 12))
    t0 = datetime(2000, 1, 1, tzinfo=UTC) + timedelta(
        minutes=draw(st.integers(0, 60 * 24 * 365 * 30))
    )
    layout = draw(st.sampled_from(["wide", "long"]))
    members = draw(st.integers(1, 3)) if kind == "rain" and layout == "long" else 1
    with_std = members == 1 and draw(st.booleans())
    sep = draw(st.sampled_from([",", ";", "\t"]))
    style = draw(st.sampled_from(["Z", "+00:00", "space", "+02:00"]))
    finite = st.floats(0.0, 1e6, allow_nan=False, allow_infinity=False)
    mean = np.array(
        draw(
            st.lists(
                finite, min_size=members * steps * len(names), max_size=members * steps * len(names)
            )
        )
    )
    mean = mean.reshape(members, steps, len(names))
    std = np.array(
        draw(st.lists(finite, min_size=steps * len(names), max_size=steps * len(names)))
    ).reshape(steps, len(names))

    def stamp(k: int) -> str:
        t = t0 + timedelta(seconds=DT * k)
        if style == "Z":
            return t.strftime("%Y-%m-%dT%H:%M:%SZ")
        if style == "space":
            return t.strftime("%Y-%m-%d %H:%M")
        if style == "+02:00":
            return (t + timedelta(hours=2)).strftime("%Y-%m-%dT%H:%M:%S+02:00")
        return t.strftime("%Y-%m-%dT%H:%M:%S+00:00")

    def case(text: str) -> str:
        return text.upper() if draw(st.booleans()) else text

    lines = []
    if layout == "wide":
        header = [case("time")]
        for n in names:
            header.append(case(f"{n}_mean" if kind == "inflow" else n))
            if with_std:
                header.append(case(f"{n}_std"))
        lines.append(sep.join(header))
        for k in range(steps):
            row = [stamp(k)]
            for i in range(len(names)):
                row.append(repr(float(mean[0, k, i])))
                if with_std:
                    row.append(repr(float(std[k, i])))
            lines.append(sep.join(row))
    else:
        header = ["time", key, value] + (["std"] if with_std else [])
        header += ["member"] if members > 1 else []
        lines.append(sep.join(case(h) for h in header))
        for m in range(members):
            for k in range(steps):
                for i, n in enumerate(names):
                    row = [stamp(k), n, repr(float(mean[m, k, i]))]
                    row += [repr(float(std[k, i]))] if with_std else []
                    row += [str(m)] if members > 1 else []
                    lines.append(sep.join(row))
    newline = draw(st.sampled_from(["\n", "\r\n"]))
    data = (newline.join(lines) + newline).encode()
    if draw(st.booleans()):
        data = b"\xef\xbb\xbf" + data
    truth = {"t0": t0, "mean": mean, "std": std if with_std else None, "steps": steps}
    return data, truth


@st.composite
def valid_json(draw: st.DrawFn, kind: str) -> tuple[bytes, dict[str, Any]]:
    names = INFLOWS if kind == "inflow" else GAUGES
    steps = draw(st.integers(1, 12))
    t0 = datetime(2000, 1, 1, tzinfo=UTC) + timedelta(minutes=draw(st.integers(0, 10**7)))
    finite = st.floats(0.0, 1e6, allow_nan=False, allow_infinity=False)
    series = st.lists(finite, min_size=steps, max_size=steps)
    doc: dict[str, Any] = {"reference_time": t0.strftime("%Y-%m-%dT%H:%M:%SZ")}
    if draw(st.booleans()):
        doc["dt"] = 300
    if kind == "inflow":
        doc["inflows"] = {n: {"mean": draw(series), "std": draw(series)} for n in names}
    elif draw(st.booleans()):
        doc["members"] = [{n: draw(series) for n in names} for _ in range(draw(st.integers(1, 3)))]
    else:
        doc["gauges"] = {n: {"intensity": draw(series)} for n in names}
    return json.dumps(doc, indent=draw(st.sampled_from([None, 1]))).encode(), doc


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=20),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4)
    ),
    max_leaves=12,
)


def _paths(node: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [path]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, (*path, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, (*path, i))
    return out


@st.composite
def mutated_json(draw: st.DrawFn, kind: str) -> bytes:
    """A valid document with a few structural changes: a value replaced by any JSON value, a key
    removed or added, a list cut or grown; then perhaps a change to its text."""
    _, doc = draw(valid_json(kind))
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(doc) if p]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent: Any = doc
        for part in path[:-1]:
            parent = parent[part]
        last = path[-1]
        action = draw(st.sampled_from(["replace", "delete", "add", "grow", "cut"]))
        target = parent[last]
        if action == "replace":
            parent[last] = draw(json_values)
        elif action == "delete":
            del parent[last]
        elif action == "add" and isinstance(target, dict):
            target[draw(st.text(max_size=8))] = draw(json_values)
        elif action == "grow" and isinstance(target, list):
            target.append(draw(json_values))
        elif action == "cut" and isinstance(target, list) and target:
            target.pop()
    text = json.dumps(doc).encode()
    return draw(byte_mutation(text))


@st.composite
def byte_mutation(draw: st.DrawFn, data: bytes) -> bytes:
    """Nothing, or a cut, an insertion or an overwrite at some byte."""
    action = draw(st.sampled_from(["none", "none", "truncate", "insert", "overwrite"]))
    if action == "none" or not data:
        return data
    at = draw(st.integers(0, len(data) - 1))
    if action == "truncate":
        return data[:at]
    chunk = draw(st.binary(min_size=1, max_size=8))
    if action == "insert":
        return data[:at] + chunk + data[at:]
    return data[:at] + chunk + data[at + len(chunk) :]


@st.composite
def mutated_csv(draw: st.DrawFn, kind: str) -> bytes:
    """A valid file with a few changes to its lines and cells: a line dropped, doubled or moved,
    a cell replaced by an odd value, a delimiter swapped; then perhaps a change to its bytes."""
    data, _ = draw(valid_csv(kind))
    text = data.decode("utf-8-sig")
    lines = text.splitlines()
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.integers(0, len(lines) - 1))
        action = draw(st.sampled_from(["drop", "double", "move", "cell", "sep", "blank"]))
        if action == "drop" and len(lines) > 1:
            del lines[i]
        elif action == "double":
            lines.insert(i, lines[i])
        elif action == "move":
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        elif action == "cell":
            sep = next((d for d in (",", ";", "\t") if d in lines[i]), ",")
            cells = lines[i].split(sep)
            cells[draw(st.integers(0, len(cells) - 1))] = draw(ODD_CELLS | st.text(max_size=10))
            lines[i] = sep.join(cells)
        elif action == "sep":
            lines[i] = lines[i].replace(",", draw(st.sampled_from([";", "\t", " ", ",,"])))
        elif action == "blank":
            lines.insert(i, draw(st.sampled_from(["", " ", ",,,", "\t"])))
    return draw(byte_mutation(("\n".join(lines) + "\n").encode()))


def anything(kind: str) -> st.SearchStrategy[bytes]:
    return st.one_of(
        st.binary(max_size=400),
        mutated_csv(kind),
        mutated_json(kind),
    )


# --- what a successful parse must be ------------------------------------------------------------


def check_inflow(p: ParsedInflow, min_steps: int) -> None:
    assert isinstance(p, ParsedInflow)
    assert p.names == INFLOWS and p.dt == DT and p.layout in ("wide", "long", "json")
    assert p.mean.shape == p.std.shape == (p.steps, len(INFLOWS)) and p.steps >= min_steps
    assert np.isfinite(p.mean).all() and np.isfinite(p.std).all()
    assert (p.mean >= 0).all() and (p.std >= 0).all()
    assert p.reference_time.utcoffset() == timedelta(0)


def check_rain(p: ParsedRain, min_steps: int) -> None:
    assert isinstance(p, ParsedRain)
    assert p.gauges == GAUGES and p.dt == DT
    m, steps, g = p.intensity.shape
    assert m >= 1 and steps == p.steps >= min_steps and g == len(GAUGES)
    assert np.isfinite(p.intensity).all() and (p.intensity >= 0).all()
    if p.std is not None:
        assert p.std.shape == (steps, g) and np.isfinite(p.std).all() and (p.std >= 0).all()
    assert p.reference_time.utcoffset() == timedelta(0)


def parse_or_reject(kind: str, data: bytes, fmt: str, min_steps: int = 1) -> Any:
    """The parsed forecast (checked), or None for an UploadError; any other exception fails."""
    try:
        if kind == "inflow":
            p = parse_inflow(data, inflows=INFLOWS, fmt=fmt, min_steps=min_steps)
            check_inflow(p, min_steps)
        else:
            p = parse_rain(data, gauges=GAUGES, fmt=fmt, min_steps=min_steps)
            check_rain(p, min_steps)
    except UploadError as exc:
        assert exc.problems and all(pr.msg for pr in exc.problems)
        str(exc)  # the summary renders
        return None
    return p


# --- the parsers ----------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["inflow", "rain"])
@pytest.mark.parametrize("fmt", ["csv", "json"])
@examples(150)
@given(data=anything("inflow") | anything("rain"), min_steps=st.integers(1, 30))
@example(data=b'{"a": "' + b'a\\"' * 20000, min_steps=1)  # was quadratic (see the scan test)
@example(data=b"[" * 100_000, min_steps=1)
@example(data=b'{"reference_time": "2026-12-13T06:00:00Z", "inflows": ' * 40, min_steps=1)
@example(data=b"time,w1\n" + b"2026-12-13T06:00:00Z," + b"9" * 5000 + b"\n", min_steps=1)
@example(data=b"\xef\xbb\xbf", min_steps=1)
@example(data=b"\x00" * 64, min_steps=1)
def test_any_bytes_parse_or_are_rejected(kind: str, fmt: str, data: bytes, min_steps: int) -> None:
    parse_or_reject(kind, data, fmt, min_steps)


@pytest.mark.parametrize("kind", ["inflow", "rain"])
@examples(150)
@given(data=st.data())
def test_mutated_files_parse_or_are_rejected(kind: str, data: st.DataObject) -> None:
    payload = data.draw(st.one_of(mutated_csv(kind), mutated_json(kind)))
    fmt = detect_format(payload, None, None)
    parse_or_reject(kind, payload, fmt)


@pytest.mark.parametrize("kind", ["inflow", "rain"])
@examples(100)
@given(data=st.data())
def test_valid_csv_round_trips(kind: str, data: st.DataObject) -> None:
    """Every valid file (whatever its layout, delimiter, case, time style) parses to exactly the
    values written."""
    payload, truth = data.draw(valid_csv(kind))
    p = parse_or_reject(kind, payload, detect_format(payload, "text/csv", None))
    assert p is not None, payload[:300]
    assert p.reference_time == truth["t0"] and p.steps == truth["steps"]
    if kind == "inflow":
        np.testing.assert_array_equal(p.mean, truth["mean"][0])
        expected_std = truth["std"] if truth["std"] is not None else np.zeros_like(p.mean)
        np.testing.assert_array_equal(p.std, expected_std)
    else:
        np.testing.assert_array_equal(p.intensity, truth["mean"])
        if truth["std"] is None:
            assert p.std is None
        else:
            np.testing.assert_array_equal(p.std, truth["std"])


@pytest.mark.parametrize("kind", ["inflow", "rain"])
@examples(60)
@given(data=st.data())
def test_valid_json_round_trips(kind: str, data: st.DataObject) -> None:
    payload, doc = data.draw(valid_json(kind))
    p = parse_or_reject(kind, payload, "json")
    assert p is not None, payload[:300]
    if kind == "inflow":
        np.testing.assert_array_equal(p.mean[:, 0], doc["inflows"]["w1"]["mean"])
    elif "members" in doc:
        assert p.intensity.shape[0] == len(doc["members"])
    else:
        np.testing.assert_array_equal(p.intensity[0, :, 3], doc["gauges"]["RG4"]["intensity"])


@examples(200)
@given(
    data=st.binary(max_size=64),
    media=st.one_of(
        st.none(),
        st.text(max_size=40),
        st.sampled_from(
            ["application/json", "text/csv; charset=utf-8", "image/png", "multipart/form-data"]
        ),
    ),
    name=st.one_of(st.none(), st.text(max_size=40)),
)
def test_detect_format_never_fails(data: bytes, media: str | None, name: str | None) -> None:
    assert detect_format(data, media, name) in ("csv", "json", "pi-xml", "netcdf")


def test_the_json_depth_scan_is_linear(tmp_path: Path) -> None:
    """A long unterminated string full of escaped quotes made the depth scan quadratic (48 KB:
    9 s, 5 MB: about a day, with the event loop blocked). Run in a child process so a regression
    fails by its timeout instead of hanging the suite; the fixed scan takes milliseconds."""
    code = (
        "from solver.formats import parse_inflow, UploadError\n"
        "data = b'{\"a\": \"' + b'a\\\\\"' * 1_500_000\n"
        "try:\n"
        "    parse_inflow(data, inflows=['w1'], fmt='json')\n"
        "except UploadError as e:\n"
        "    print(e.problems[0].msg)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
        cwd=tmp_path,
    )
    assert "malformed JSON" in out.stdout


# --- through the API: a rejected upload stores nothing --------------------------------------------

CONTENT_TYPES = st.sampled_from(
    [
        "text/csv",
        "application/json",
        "text/plain",
        "application/octet-stream",
        "image/png",
        "text/html",
        "application/x-www-form-urlencoded",
        "application/xml",
        "",
    ]
)
FILE_NAMES = st.one_of(
    st.sampled_from(
        [
            "f.csv",
            "f.json",
            "../../etc/passwd",
            "..\\..\\boot.ini",
            "/abs/x.csv",
            "C:\\temp\\x.json",
            "a\x00b.csv",
            "\u65e5\u672c.csv",
            " .csv",
            "..",
            "",
            "x" * 1000 + ".csv",
            "CON",
            "a\r\nX-Evil: 1.csv",
            '"quoted".csv',
        ]
    ),
    st.text(max_size=60),
)


def _stored(api: Api) -> tuple[int, int, int]:
    return api.count("forecasts"), api.count("runs"), api.count("traces")


def test_rejected_uploads_store_nothing(api: Api) -> None:
    """Uploads of any of the inputs above, as a multipart file (any name and part type) or as the
    body (any content type), inflow or rain: 4xx stores nothing, 200/201/202 stores at most one
    forecast (and, for rain, its run-off job); never 5xx. A stored forecast's name has no
    directories and its raw file is served back exactly, with a well-formed header."""
    seen_status: dict[int, int] = {}

    @examples(120)
    @given(
        payload=anything("inflow") | anything("rain"),
        kind=st.sampled_from(["inflow", "rain"]),
        multipart=st.booleans(),
        ctype=CONTENT_TYPES,
        filename=FILE_NAMES,
        name=st.one_of(st.just(""), st.text(max_size=300)),
    )
    @example(
        payload=forecast_bytes(steps=30),
        kind="inflow",
        multipart=True,
        ctype="text/html",
        filename="../../\u65e5\u672c.csv",
        name="",
    )
    @example(
        payload=b"time,RG1,RG2,RG3,RG4\n2026-12-13T06:00:00Z,1,2,3,4\n",
        kind="rain",
        multipart=False,
        ctype="text/csv",
        filename="",
        name="rain",
    )
    def upload(
        payload: bytes, kind: str, multipart: bool, ctype: str, filename: str, name: str
    ) -> None:
        before = _stored(api)
        params = {"kind": kind, "min_steps": 1} | ({"name": name} if name else {})
        if multipart:
            r = api.post(
                f"{V1}/forecasts",
                params=params,
                files={"file": (filename, payload, ctype or "application/octet-stream")},
            )
        else:
            r = api.post(
                f"{V1}/forecasts",
                params=params,
                content=payload,
                headers=api.write | ({"Content-Type": ctype} if ctype else {}),
            )
        seen_status[r.status_code] = seen_status.get(r.status_code, 0) + 1
        after = _stored(api)
        assert r.status_code < 500, r.text
        if r.status_code >= 400:
            assert after == before, (r.status_code, r.text)
            return
        assert r.status_code in (200, 201, 202), r.text
        fc = r.json()
        assert after[0] - before[0] == (0 if fc["duplicate"] else 1)
        assert after[1] - before[1] <= (1 if kind == "rain" else 0) and after[2] == before[2]
        assert "/" not in fc["name"] and "\\" not in fc["name"] and len(fc["name"]) <= 200
        assert fc["media_type"] in ("text/csv", "application/json")
        raw = api.get(f"{V1}/forecasts/{fc['id']}/raw")
        assert raw.status_code == 200 and raw.content == payload
        assert raw.headers["content-disposition"].isascii()

    upload()
    print("upload statuses:", dict(sorted(seen_status.items())))  # shown with -s
    assert seen_status.get(422, 0) > 50 and seen_status.get(201, 0) >= 1, seen_status
    assert seen_status.get(202, 0) >= 1, seen_status


# --- the hostile requests the issue names --------------------------------------------------------


def test_oversized_uploads_are_refused_before_parsing(api: Api) -> None:
    limit = api.app.state.settings.max_upload_bytes = 100_000
    big = forecast_bytes(steps=600)
    assert len(big) > limit
    declared = api.post(
        f"{V1}/forecasts", content=big, headers=api.write | {"Content-Type": "text/csv"}
    )
    assert declared.status_code == 413
    part = api.post(f"{V1}/forecasts", files={"file": ("f.csv", big, "text/csv")})
    assert part.status_code == 413

    def chunks() -> Any:  # no Content-Length: refused as the stream passes the limit
        for i in range(0, len(big), 8192):
            yield big[i : i + 8192]

    streamed = api.post(
        f"{V1}/forecasts", content=chunks(), headers=api.write | {"Content-Type": "text/csv"}
    )
    assert streamed.status_code == 413
    assert "larger than the limit" in streamed.json()["detail"]
    assert _stored(api) == (0, 0, 0)


def test_huge_and_deep_json_bodies_are_refused(api: Api) -> None:
    huge = b'{"volumes": {"T1": 1.0, "pad": "' + b"x" * 2_000_000 + b'"}}'
    r = api.post(
        f"{V1}/plans", content=huge, headers=api.write | {"Content-Type": "application/json"}
    )
    assert r.status_code == 413

    def chunks() -> Any:
        for _ in range(300):
            yield b" " * 10_000

    streamed = api.post(
        f"{V1}/runs", content=chunks(), headers=api.write | {"Content-Type": "application/json"}
    )
    assert streamed.status_code == 413
    deep = b"[" * 100_000 + b"]" * 100_000  # 200 KB: under the limit, nested 100,000 deep
    for path in ("/plans", "/runs", "/sweeps"):
        r = api.post(
            f"{V1}{path}", content=deep, headers=api.write | {"Content-Type": "application/json"}
        )
        assert 400 <= r.status_code < 500, (path, r.status_code)
    nested = {"reference_time": "2026-12-13T06:00:00Z", "inflows": {}}
    node: dict[str, Any] = nested["inflows"]
    for _ in range(MAX_JSON_DEPTH + 5):
        node["w1"] = {}
        node = node["w1"]
    r = api.post(
        f"{V1}/forecasts",
        content=json.dumps(nested),
        headers=api.write | {"Content-Type": "application/json"},
    )
    assert r.status_code == 422 and "nested too deeply" in r.text
    assert _stored(api) == (0, 0, 0)


def test_wrong_content_types_are_refused(api: Api) -> None:
    body = json.dumps({"controller": "static"})
    for ctype in ("text/plain", "application/x-www-form-urlencoded", "text/csv", "image/png"):
        r = api.post(f"{V1}/runs", content=body, headers=api.write | {"Content-Type": ctype})
        assert 400 <= r.status_code < 500, (ctype, r.status_code)
    csv_as_json = api.post(
        f"{V1}/forecasts",
        content=forecast_bytes(),
        headers=api.write | {"Content-Type": "application/json"},
    )
    assert csv_as_json.status_code == 422
    png = b"\x89PNG\r\n\x1a\n" + bytes(range(256))
    as_png = api.post(f"{V1}/forecasts", files={"file": ("x.png", png, "image/png")})
    assert as_png.status_code == 422 and "not UTF-8" in as_png.text
    form = api.post(f"{V1}/forecasts", data={"file": "time,w1\n"})  # a field, not a file
    assert form.status_code == 422
    assert _stored(api) == (0, 0, 0)


def test_long_strings_are_refused(api: Api) -> None:
    long = "x" * 100_000
    cases = [
        api.post(
            f"{V1}/forecasts",
            params={"name": "n" * 256},
            files={"file": ("f.csv", forecast_bytes())},
        ),
        api.post(f"{V1}/runs", json={"event": long}),
        api.post(f"{V1}/runs", json={"controller": long}),
        api.post(f"{V1}/sweeps", json={"family": "gamma", "name": "n" * 256}),
        api.post(f"{V1}/plans", json={"volumes": {long: 1.0}}),
        api.get(f"{V1}/runs/1/traces", params={"names": long[:30_000]}),
        api.get(f"{V1}/compare", params={"runs": "9" * 30_000}),
        api.post(f"{V1}/ingestions/{long[:5000]}/run"),
        api.get(f"{V1}/runs", headers={"Authorization": "Bearer " + long}),
    ]
    codes = [r.status_code for r in cases]
    assert all(400 <= c < 500 for c in codes), codes
    assert _stored(api) == (0, 0, 0)


def test_path_like_file_names_are_stored_as_plain_names(api: Api) -> None:
    names = {
        "../../etc/passwd.csv": "passwd.csv",
        "..\\..\\windows\\x.csv": "x.csv",
        "/abs/dir/y.csv": "y.csv",
        "a\x00b\r\nX-Evil: 1.csv": None,  # the client encodes the controls; any plain name
        "x" * 1000 + ".csv": "x" * 200,
    }
    for i, (given_name, stored) in enumerate(names.items()):
        r = api.post(f"{V1}/forecasts", files={"file": (given_name, forecast_bytes(seed=i))})
        assert r.status_code == 201, r.text
        if stored is None:
            stored = r.json()["name"]
            assert re.fullmatch(r"[\w.\- ]+", stored), stored
        assert r.json()["name"] == stored
        raw = api.get(f"{V1}/forecasts/{r.json()['id']}/raw")
        assert raw.headers["content-disposition"] == f'attachment; filename="{stored}"'
    # nothing of an upload is written to the file system: the bytes are in the database
    workdir = api.app.state.settings.work_path
    assert not workdir.exists() or not any(p.is_file() for p in workdir.rglob("*"))
