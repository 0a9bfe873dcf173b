"""Spill counting under the 12/24 rule on constructed series, the report's new tables, and the
volume balance of a real SWMM run closing within SWMM's continuity error."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from solver.evaluation import (
    KPIs,
    Report,
    Scenario,
    build_report,
    count_events,
    count_spills,
    spill_intervals,
)
from solver.plant import RunParams, run

DT = 300.0  # s
PER_H = 12  # steps per hour


def series(*spells: tuple[float, float], hours: float = 120.0, rate: float = 0.5) -> np.ndarray:
    """A rate series (m3/s per 5-min step) spilling over each ``(start_h, end_h)``."""
    r = np.zeros(int(hours * PER_H))
    for a, b in spells:
        r[int(a * PER_H) : int(b * PER_H)] = rate
    return r


def test_one_short_spill_is_one_event_and_its_hours() -> None:
    c = count_spills(series((2.0, 3.5)), DT)
    assert c.events == 1
    assert c.hours == pytest.approx(1.5)


def test_two_spills_within_12_hours_are_one_event() -> None:
    assert count_spills(series((0.0, 1.0), (10.0, 11.0)), DT).events == 1


def test_a_spill_crossing_the_first_block_boundary_counts_twice() -> None:
    # starts at 0: block [0, 12) is one event; it still spills after 12 h: block [12, 36)
    assert count_spills(series((0.0, 13.0)), DT).events == 2
    # ending exactly at the boundary does not reach the next block
    assert count_spills(series((0.0, 12.0)), DT).events == 1


def test_each_24_hour_block_with_spilling_is_one_more_event() -> None:
    # blocks [0,12) [12,36) [36,60): spills in all three, the last one at 40-41 h
    assert count_spills(series((0.0, 1.0), (20.0, 21.0), (40.0, 41.0)), DT).events == 3
    # a spill of 50 h from 0: [0,12) [12,36) [36,60) -> 3
    assert count_spills(series((0.0, 50.0)), DT).events == 3


def test_a_dry_block_of_exactly_24_hours_ends_the_sequence() -> None:
    # [0,12) counted; [12,36) dry (exactly 24 h); a spill at 36 starts a new 12 h block
    # [36,48), so the spill at 49.5 h falls in [48,72): three events. Continuing the old
    # block grid instead ([36,60)) would count two.
    s = series((0.0, 1.0), (36.0, 37.0), (49.5, 50.0))
    assert count_spills(s, DT).events == 3
    assert count_events([(0.0, 1.0), (36.0, 37.0)]) == 2
    # a dry block of a little less than 24 h does not end it: the spill at 35.9 is in [12,36)
    assert count_events([(0.0, 1.0), (35.9, 36.5)]) == 3  # [12,36) and [36,60)


def test_threshold_and_nan() -> None:
    r = series((0.0, 1.0), rate=5e-4)  # below 1 L/s: not spilling
    assert count_spills(r, DT).events == 0
    r[3] = np.nan
    assert spill_intervals(r, DT) == []
    assert count_spills(r, DT, threshold=1e-4).events == 1


def _kpis(total: float) -> KPIs:
    return KPIs(
        cso={"A": total},
        river=total,
        creek=0.0,
        total=total,
        wwtp=100.0,
        spill_events={"A": 2.0},
        spill_hours={"A": 3.5},
    )


def test_report_keeps_the_paper_tables_and_adds_spills_and_floor() -> None:
    rep = build_report(
        [Scenario("Static", "static", _kpis(1000.0)), Scenario("MPC", "mpc", _kpis(900.0))],
        floor=850.0,
    )
    assert [t.name for t in rep.tables] == ["cso", "wwtp", "spills", "floor"]
    assert rep.table("spills").value("Events", "MPC") == 2.0
    assert rep.table("spills").value("A h", "Static") == 3.5
    assert rep.table("floor").value("To floor", "Static") == 150.0
    assert rep.table("floor").value("To floor %", "MPC") == pytest.approx(100 * 50 / 850)
    md = rep.to_markdown()
    assert "| To floor | 150 | 50 |" in md
    assert "| A h | 3.5 | 3.5 |" in md
    assert Report.from_json(rep.to_json()) == rep
    assert "spills,Events,2.0,2.0" in rep.to_csv()


def test_mass_balance_of_a_real_run_closes_within_swmm_continuity(tmp_path: Path) -> None:
    r = run(RunParams(network="astlingen", event="oct2005", controller="static"), tmp_path)
    k = r.kpis
    mb = k.mass_balance()
    assert mb is not None
    assert k.other_flooding.get("J15", 0.0) > 500.0  # J15 floods on this event
    assert mb.total_spill == pytest.approx(k.total + sum(k.other_flooding.values()))
    assert mb.stored_end == k.stored_end and mb.stored_end > 0.0
    # SWMM's report rounds volumes to 1 m3 (10^-3 10^6 ltr) and converts with a factor 0.011 %
    # off the toolkit's; within that the residual is SWMM's own continuity error
    swmm_err = abs(mb.continuity_error_pct) / 100.0 * mb.inflow
    assert abs(mb.residual) <= swmm_err + 1e-3 * mb.inflow
    assert abs(mb.residual_pct) <= abs(mb.continuity_error_pct) + 0.1
    # spills were counted from the run's traces: every structure that spilled has >= 1 event
    for label, vol in k.cso.items():
        assert (k.spill_events[label] >= 1) == (vol > 10.0), label
    rep = build_report([Scenario("Static", "static", k)])
    assert rep.table("balance").value("Other flooding", 0) == pytest.approx(mb.other_flooding)
    again = KPIs.from_dict(json.loads(json.dumps(k.to_dict())))
    assert again.spill_events == k.spill_events
