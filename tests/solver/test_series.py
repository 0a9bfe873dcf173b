"""Long continuous rain series from the shipped events."""

from __future__ import annotations

from datetime import datetime, timedelta
from pathlib import Path

import pytest

from solver.network import load_network
from solver.plant import RunParams, run
from solver.studies import build_series
from solver.swmm import read_sections


def _series_rows(inp: Path, name: str) -> list[list[str]]:
    return [r for r in read_sections(inp)["TIMESERIES"] if r[0] == name]


def test_series_places_events_with_dry_gaps_and_loads_as_an_event(network, tmp_path) -> None:
    s = build_series(network, 60, 7, tmp_path)
    assert s.days == 60 and len(s.placements) >= 2
    starts = [p.start for p in s.placements]
    assert starts == sorted(starts) and starts[0] >= s.start + timedelta(days=2)
    for a, b in zip(s.placements, s.placements[1:], strict=False):
        ev = network.event(a.event)
        gap = b.start - (a.start + (ev.end - ev.start))
        assert timedelta(days=2) - timedelta(minutes=5) <= gap <= timedelta(days=20, minutes=5)
    net = load_network(str(s.toml))
    ev = net.event(s.name)
    assert ev.start == datetime(2001, 1, 1) and ev.end == s.end - timedelta(minutes=5)
    assert set(net.events) == set(network.events) | {s.name}
    # every gauge's series is in time order (SWMM rejects it otherwise) and holds the rain of
    # the events placed in full
    first = network.event(s.placements[0].event)
    shipped = sum(float(r[3]) for r in _series_rows(network.inp_path, first.series["RG1"]))
    rows = _series_rows(s.inp, ev.series["RG1"])
    times = [datetime.strptime(f"{r[1]} {r[2]}", "%m/%d/%Y %H:%M:%S") for r in rows]
    assert times == sorted(times) and len(set(times)) == len(times)
    end_first = s.placements[0].start + (first.end - first.start)
    placed = sum(
        float(r[3])
        for r, t in zip(rows, times, strict=True)
        if s.placements[0].start <= t <= end_first
    )
    assert placed == pytest.approx(shipped)
    # seeded: the same arguments give the same series, another seed another one
    assert build_series(network, 60, 7, tmp_path / "again").placements == s.placements
    assert build_series(network, 60, 8, tmp_path / "other").placements != s.placements
    with pytest.raises(ValueError, match="days"):
        build_series(network, 0, 1, tmp_path)


def test_a_rain_scale_scales_every_value_and_names_the_series(network, tmp_path) -> None:
    full = build_series(network, 30, 5, tmp_path / "full")
    mild = build_series(network, 30, 5, tmp_path / "mild", rain_scale=0.4)
    assert mild.placements == full.placements and mild.name == "series30d5x0p4"
    ev_full, ev_mild = (load_network(str(s.toml)).event(s.name) for s in (full, mild))
    for g in network.gauges:
        a = [float(r[3]) for r in _series_rows(full.inp, ev_full.series[g])]
        b = [float(r[3]) for r in _series_rows(mild.inp, ev_mild.series[g])]
        assert sum(a) > 0 and b == pytest.approx([0.4 * x for x in a], rel=1e-5)
    with pytest.raises(ValueError, match="rain_scale"):
        build_series(network, 30, 5, tmp_path / "bad", rain_scale=0)


@pytest.mark.slow
def test_closed_loop_on_a_series(network, tmp_path) -> None:
    s = build_series(network, 8, 3, tmp_path / "s", dry_days=(0.5, 1.0))
    res = run(RunParams(network=str(s.toml), event=s.name, controller="static"), tmp_path / "w")
    assert res.timings["steps"] == 8 * 288 - 1
    assert res.kpis.total > 0 and res.kpis.wwtp > 0
