"""The .inp is read once per process and file version: a changed file is read again, and the
one-pass reader gives what the row-by-row readers it replaced gave (rows, tokens, events)."""

from __future__ import annotations

import os
import re
import shutil
from collections import defaultdict
from datetime import datetime
from pathlib import Path

import pytest

from solver.network import load_network, resolve_inp
from solver.swmm import (
    InpParseError,
    find_events,
    inp_events,
    inp_text,
    read_inp,
    read_rows,
    read_sections,
)

GAUGES = ["RG1", "RG2", "RG3", "RG4"]
PATTERN = "{event}raingage{index}"


@pytest.fixture
def model(tmp_path: Path) -> Path:
    """A copy of Astlingen's SWMM model in tmp_path."""
    dst = tmp_path / "astlingen.inp"
    shutil.copyfile(resolve_inp("pystorms:zeta", Path(".")), dst)
    return dst


def rewrite(path: Path, old: str, new: str) -> None:
    """Replace the first ``old`` (same length as ``new``: the size stays) and move the file's
    modification time on by a second, so the change does not hide in the clock's resolution."""
    assert len(old) == len(new)
    text = path.read_text(encoding="utf-8")
    assert old in text
    before = path.stat().st_mtime_ns
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    os.utime(path, ns=(before + 1_000_000_000, before + 1_000_000_000))


def test_a_changed_inp_is_read_again(model: Path) -> None:
    net = load_network("astlingen", inp_path=model)
    assert net.events["aug2000"].start == datetime(2000, 8, 17)
    again = load_network("astlingen", inp_path=model)
    assert again.events["aug2000"].start == datetime(2000, 8, 17)
    assert inp_text(model) is inp_text(model)  # one read while the file stays the same
    first = inp_text(model)

    # the first rain row of the event a day earlier; same size, the next second
    rewrite(model, "aug2000raingage1   08/17/2000", "aug2000raingage1   08/16/2000")
    assert inp_text(model) is not first
    changed = load_network("astlingen", inp_path=model)
    assert changed.events["aug2000"].start == datetime(2000, 8, 16)
    assert inp_events(model, GAUGES, PATTERN)["aug2000"].start == datetime(2000, 8, 16)
    row = next(r for r in read_sections(model)["TIMESERIES"] if r[0] == "aug2000raingage1")
    assert row[1] == "08/16/2000"
    assert read_inp(model).timeseries == read_inp(model).timeseries


def test_a_change_the_description_check_refuses_is_seen(model: Path) -> None:
    load_network("astlingen", inp_path=model)
    rewrite(model, "\nV1 ", "\nX1 ")  # the orifice V1 renamed: its tank has no outlet
    with pytest.raises(ValueError, match="'V1'"):
        load_network("astlingen", inp_path=model)


def test_callers_get_their_own_rows(model: Path) -> None:
    rows = read_sections(model)
    rows["OPTIONS"][0][1] = "changed"
    rows["CONDUITS"].clear()
    again = read_sections(model)
    assert again["OPTIONS"][0][1] != "changed"
    assert again["CONDUITS"]
    events = inp_events(model, GAUGES, PATTERN)
    events["oct2005"].series.clear()
    del events["aug2000"]
    again_events = inp_events(model, GAUGES, PATTERN)
    assert set(again_events) == {"aug2000", "aug2008", "oct2000", "oct2005"}
    assert again_events["oct2005"].series["RG1"] == "oct2005raingage1"


# ----- the readers it replaced, row by row (as they were) ----------------------------------


def reference_sections(path: Path) -> dict[str, list[list[str]]]:
    sections: dict[str, list[list[str]]] = defaultdict(list)
    current = None
    for raw in path.read_text(encoding="utf-8", errors="replace").splitlines():
        m = re.match(r"^\s*\[([^\]]+)\]", raw)
        if m:
            current = m.group(1).strip().upper()
            sections.setdefault(current, [])
            continue
        line = raw.split(";", 1)[0].strip()
        if line and current is not None:
            sections[current].append(line.split())
    return dict(sections)


def reference_tokens(body: str) -> tuple[str, ...]:
    found = re.findall(r'"[^"]*"|\S+', body)
    return tuple(t.strip('"') if t.startswith('"') else t for t in found)


TRICKY = """\
[TITLE]
a title ; with a comment
[OPTIONS]
FLOW_UNITS CMS
START_DATE 01/01/2000
  [timeseries]  ; a lower-case header, indented
s1raingage1  01/01/2000 00:00:00 1.0
s1raingage1  01/01/2000 00:05:00 2.0 ; comment
s1raingage10 01/01/2000 00:00:00 9.0
s1raingage2\t01/01/2000\t00:00:00\t1.0
s1raingage1  short
s1raingage1  01/02/2000 00:10:00 3.0
s1raingage2  01/03/2000 00:00:00 1.0
"quoted name" 01/01/2000 00:00:00 1.0
s1raingage1  01/01/2000
other 01/01/2000 00:00:00 1
s2raingage1 FILE rain.dat

[TIMESERIES]
s2raingage1  02/01/2000 00:00:00 1.0
s2raingage2  02/02/2000 00:00:00 1.0
"""


def test_the_one_pass_reader_matches_the_row_by_row_readers(tmp_path: Path) -> None:
    path = tmp_path / "tricky.inp"
    path.write_text(TRICKY, encoding="utf-8")
    ref = reference_sections(path)
    assert read_sections(path) == ref
    assert read_sections(path, skip=("TIMESERIES",)) == {
        k: v for k, v in ref.items() if k != "TIMESERIES"
    }
    text = inp_text(path)
    rows = read_rows(path)
    assert list(rows) == list(ref)
    for section, body in text.sections.items():
        assert [r.tokens for r in rows[section]] == [reference_tokens(b) for _, b in body]
    assert rows["TIMESERIES"][0].line == 7
    # the series split into several runs: the first and the last rows of each still span it
    gauges = ["RG1", "RG2"]
    assert inp_events(path, gauges, PATTERN) == find_events(ref, gauges, PATTERN)
    s1 = inp_events(path, gauges, PATTERN)["s1"]
    assert (s1.start, s1.end) == (datetime(2000, 1, 1), datetime(2000, 1, 3))
    assert inp_events(path, gauges, PATTERN)["s2"].start == datetime(2000, 2, 1)


def test_series_counts_match_a_row_by_row_count(tmp_path: Path) -> None:
    path = tmp_path / "tricky.inp"
    path.write_text(TRICKY.replace("[TITLE]", "[JUNCTIONS]\nJ1 0 1\n[TITLE]", 1), encoding="utf-8")
    counts: dict[str, int] = {}
    for _, body in inp_text(path).bodies("TIMESERIES"):
        name = reference_tokens(body)[0]
        counts[name] = counts.get(name, 0) + 1
    assert read_inp(path).timeseries == counts
    assert counts["quoted name"] == 1 and counts["s1raingage1"] == 5


def test_unreadable_models_keep_their_messages(tmp_path: Path) -> None:
    orphan = tmp_path / "orphan.inp"
    orphan.write_text("; a comment\nJ1 0 1\n[JUNCTIONS]\n", encoding="utf-8")
    with pytest.raises(InpParseError, match=r"orphan\.inp:2: data before the first \[SECTION\]"):
        read_inp(orphan)
    assert read_sections(orphan) == {"JUNCTIONS": []}
    empty = tmp_path / "empty.inp"
    empty.write_text("; nothing\n", encoding="utf-8")
    with pytest.raises(InpParseError, match=r"empty\.inp:1: no \[SECTION\] headers"):
        read_inp(empty)
    with pytest.raises(InpParseError, match="cannot read the file"):
        read_inp(tmp_path / "missing.inp")
