"""The reproduction's findings and files, on constructed results (the real runs take minutes;
``ccmpc reproduce`` is run for docs/results.md)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from solver.evaluation import KPIs, to_html
from solver.plant import RunParams, SimulationResult
from solver.studies import (
    FamilyResult,
    MemberResult,
    families,
    figure_tanks,
    figure_window,
    findings,
    results_markdown,
    volumes_csv,
)

N = 200


def _result(p: RunParams, total: float, wwtp: float, creek: float, fill: float) -> MemberResult:
    traces = {f"V_{t}": np.full(N, fill) for t in ("T1", "T2", "T3", "T4", "T5", "T6")}
    kpis = KPIs(cso={"T1": total}, river=total - creek, creek=creek, total=total, wwtp=wwtp)
    return MemberResult(p, SimulationResult(p.to_dict(), kpis, traces, {"steps": N}))


def _paper_like(p: RunParams) -> MemberResult:
    """Numbers that behave as the paper describes."""
    total, wwtp, creek, fill = 1000.0, 500.0, 100.0, 100.0
    if p.controller == "ccmpc":
        total -= 2.0 * p.gamma + 4.0 * p.bound  # close to MPC; more conservative, less CSO
        fill += 10 * (1 - p.gamma) - 20 * p.bound
    if p.scale != 1.0:
        over = p.scale - 1.0
        total += 100 * over if over > 0 else (-60 * over if p.controller == "mpc" else -2 * over)
        wwtp -= 5 * over if over > 0 else 0  # Table 8: the WWTP volume falls slightly
        creek += 30 * -over if (over < 0 and p.controller == "ccmpc") else 0
    if p.offset:
        total += 200 * p.offset + 5
        wwtp -= 100 * p.offset
    return _result(p, total, wwtp, creek, fill)


def _fams(make) -> dict[str, FamilyResult]:
    base = RunParams(event="oct2005")
    return {
        f.name: FamilyResult(f, [make(m.params) for m in f.members])
        for f in families("paper", base)
    }


def test_paper_like_numbers_show_every_finding(network) -> None:
    found = findings({"oct2005": _fams(_paper_like)}, network)
    assert len(found) == 11
    assert all(f.verdict == "shown (1 of 1 events)" for f in found), [
        (f.key, f.evidence) for f in found if not f.evidence[0].shown
    ]
    text = results_markdown(found, ["oct2005"], {"oct2005": 12.0}, "local")
    assert "| oct2005 | 12 s |" in text and text.count("(yes)") == 11


def test_contrary_numbers_are_reported_as_not_shown(network) -> None:
    def flat(p: RunParams) -> MemberResult:  # every scenario the same: nothing to see
        return _result(p, 1000.0, 500.0, 100.0, 100.0)

    found = {f.key: f for f in findings({"oct2005": _fams(flat)}, network)}
    assert found["gamma_close"].evidence[0].shown  # equal is close
    for key in (
        "gamma_peaks",
        "bound_conservative",
        "scale_over",
        "scale_under_mpc",
        "scale_under_creek",
        "offset_large",
        "offset_small",
        "only_biases",
    ):
        assert not found[key].evidence[0].shown, key
        assert found[key].verdict == "not shown (0 of 1 events)"
    # a failed member leaves the event out instead of inventing numbers
    fams = _fams(_paper_like)
    fams["gamma"].results[2] = MemberResult(fams["gamma"].results[2].params, error="boom")
    assert all(f.verdict == "not tested" for f in findings({"oct2005": fams}, network))


def _scale_case(cc: dict[float, float], wwtp_up: bool = False):
    """Paper-like numbers, with the CC-MPC's total CSO of the scale family at a 1, 1.1, 1.2
    set to ``cc`` (and the WWTP volume rising with a when ``wwtp_up``: the paper's text)."""

    def make(p: RunParams) -> MemberResult:
        r = _paper_like(p)
        assert r.result is not None
        k = r.result.kpis
        if (
            p.controller == "ccmpc"
            and p.offset == 0.0
            and p.scale in cc
            and p.bound == 0.5
            and p.gamma == 0.9
        ):
            k.total = cc[p.scale]
        if wwtp_up and p.scale > 1.0:
            k.wwtp = 500.0 + 10 * (p.scale - 1.0)
        return r

    return make


def test_scale_over_judges_each_controller_against_its_own_baseline(network) -> None:
    def scale_over(make) -> bool:
        found = {f.key: f for f in findings({"oct2005": _fams(make)}, network)}
        return found["scale_over"].evidence[0].shown

    # the CC-MPC gets worse with a (its own a 1: 980) while staying below the MPC's 1000:
    # against the MPC reference a 1.1 would look better than perfect; against its own, shown
    assert scale_over(_scale_case({1.0: 980.0, 1.1: 990.0, 1.2: 999.0}))
    # above the MPC's reference but better than its own a 1 (1050): no deterioration
    assert not scale_over(_scale_case({1.0: 1050.0, 1.1: 1030.0, 1.2: 1040.0}))
    # Table 8 over the text: a WWTP volume that rises with overestimation is not the finding
    assert not scale_over(_scale_case({}, wwtp_up=True))


def test_tables_and_volume_csv(network) -> None:
    fr = _fams(_paper_like)["bound"]
    page = to_html(fr.report(), "bound")
    assert page.count("<table>") == 2 and "Tank &amp; Pipes" in page and "1,000" in page
    text = volumes_csv(fr, 300.0, (0.0, 3000.0), figure_tanks(network))
    lines = text.splitlines()
    assert lines[0].startswith("time_h,MPC T2 (m3)") and len(lines) == 1 + 11
    assert figure_tanks(network) == ("T2", "T3", "T4", "T6")  # from [figures] of the file
    assert figure_window(network, "aug2000", 13 * 86400) == (9 * 86400, 11 * 86400)
    assert figure_window(network, "aug2000", 10 * 86400) == (0.0, 10 * 86400)
    assert figure_window(network, "oct2005", 4 * 86400) == (0.0, 4 * 86400)


def test_reproduce_rejects_an_unknown_event(tmp_path: Path) -> None:
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "backend.cli",
            "reproduce",
            "--events",
            "oct2005,jan1999",
            "--out",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert r.returncode == 2 and "jan1999" in r.stderr and "--events" in r.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("bad", ["foo", "http://x"])
def test_reproduce_rejects_a_bad_executor(tmp_path: Path, bad: str) -> None:
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "backend.cli",
            "reproduce",
            "--events",
            "oct2005",
            "--executor",
            bad,
            "--out",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert r.returncode == 2 and "--executor" in r.stderr
