"""The paper reproduced: all four experiment families on the shipped events, their tables
(like Tables 3-10), the tank-volume figures (like Figures 2-5) and a ``results.md`` that checks
each of the paper's qualitative findings against our runs, with the numbers.

Output layout (``--out DIR``)::

    DIR/results.md                      the findings, event by event
    DIR/summary.json                    wall time, executor, every member's KPIs
    DIR/<event>/<family>.md|.csv|.json|.html   the CSO and WWTP tables
    DIR/<event>/<family>-volumes.html|.csv     T2, T3, T4, T6 volumes, one line per scenario
    DIR/<event>/plotly.min.js           the figures' JavaScript (from the plotly package)

The figures: :mod:`solver.studies.figures`.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from solver.evaluation import KPIs, TraceNames, to_html
from solver.network import Network
from solver.plant import RunParams, SimulationResult
from solver.studies.execute import Executor
from solver.studies.experiments import families
from solver.studies.figures import (
    figure_tanks,
    figure_window,
    volumes_csv,
    volumes_figure,
    window_index,
)
from solver.studies.members import FamilyResult, run_families

DEFAULT_EVENTS = ("aug2000", "oct2000", "oct2005", "aug2008")


# --- findings -------------------------------------------------------------------------------------


@dataclass
class Evidence:
    event: str
    shown: bool
    numbers: str


@dataclass
class Finding:
    key: str
    section: str
    claim: str
    evidence: list[Evidence] = field(default_factory=list)

    @property
    def verdict(self) -> str:
        n, k = len(self.evidence), sum(e.shown for e in self.evidence)
        if n == 0:
            return "not tested"
        if k == n:
            return f"shown ({k} of {n} events)"
        if k == 0:
            return f"not shown (0 of {n} events)"
        return f"partly ({k} of {n} events)"


#: The paper's findings, ``key: (section, claim)``, in the order of results.md.
CLAIMS: dict[str, tuple[str, str]] = {
    "gamma_close": (
        "4.1 (Tables 3, 4)",
        "CSO and WWTP volumes of the CC-MPC stay close to the deterministic MPC whatever "
        "the confidence level (checked: within 1 % for gamma 0.6-1.0)",
    ),
    "gamma_peaks": (
        "4.1 (Figure 2)",
        "the smaller the confidence level, the larger the tank volumes "
        "(checked: rank correlation of gamma with the mean volume stored in T2, T3, T4 and "
        "T6 over the figure window < 0)",
    ),
    "bound_close": (
        "4.2 (Tables 5, 6)",
        "deviations from the deterministic MPC are negligible, up to a few hundred m3, for "
        "bounds of 25, 50 and 75 % (checked: total CSO within 1 %)",
    ),
    "bound_conservative": (
        "4.2 (Figure 3, Table 5)",
        "the larger the uncertainty bound, the smaller the tank volumes and the less CSO "
        "(checked: the mean stored volume in T2, T3, T4, T6 and the total CSO both fall from "
        "p 0.25 to 0.75)",
    ),
    "scale_over": (
        "4.3 (Tables 7, 8)",
        "with an overestimating forecast (a > 1) both MPC types get worse in CSO as the "
        "overestimation grows, and the WWTP volume falls slightly (Table 8; the text says "
        "a slight improvement, its table a fall: the table is followed) (checked for each "
        "controller against its own a 1 run: total CSO at a 1.2 > a 1.1 > a 1, WWTP at "
        "a 1.2 <= a 1)",
    ),
    "scale_under_mpc": (
        "4.3 (Table 7)",
        "with an underestimating forecast the deterministic MPC is clearly worse in CSO "
        "than with a perfect one (checked: total CSO at a 0.8 more than 0.1 % above)",
    ),
    "scale_under_cc": (
        "4.3, Conclusion",
        "with an underestimating forecast the CC-MPC stays close to the perfect-forecast "
        "MPC, and closer than the MPC does (checked: |change| at a 0.8 below 1 % and below "
        "the MPC's)",
    ),
    "scale_under_creek": (
        "4.3 (Table 7)",
        "the CC-MPC with an underestimating forecast sends more of its CSO to the creek "
        "(checked: creek CSO at a 0.8 above the reference)",
    ),
    "offset_large": (
        "4.4 (Tables 9, 10)",
        "an offset of 0.1 m3/s (10 times the dry-weather inflow) makes CSO clearly worse, "
        "the worst of the offsets, and the WWTP volume worse too (checked for MPC and "
        "CC-MPC: total CSO at b 0.1 more than 0.5 % above the MPC reference and above the "
        "controller's own b 0 run, and the largest; WWTP below its own b 0 run)",
    ),
    "offset_small": (
        "4.4 (Tables 9, 10)",
        "the small offsets 0.005 and 0.02 m3/s make CSO worse too (checked for MPC and "
        "CC-MPC: total CSO at both above the controller's own b 0 run)",
    ),
    "only_biases": (
        "Conclusion",
        "only the biases affect the CC-MPC's performance: the confidence level and the "
        "bound change it less than the scaled and offset biases (checked: largest |change| "
        "of total CSO over the gamma and bound families below that over scale and offset)",
    ),
}

#: A family's members with their results, the reference first.
Members = list[tuple[RunParams, SimulationResult]]


@dataclass(frozen=True)
class EventRuns:
    """One event's four families, every member with its result, and the figure window."""

    event: str
    gamma: Members
    bound: Members
    scale: Members
    offset: Members
    dt: float
    window: tuple[float, float]
    tanks: tuple[str, ...]  # the figure tanks (Astlingen: T2, T3, T4, T6)


def _members(fr: FamilyResult) -> Members:
    """The members with their results (all of them succeeded: see :func:`event_runs`)."""
    return [
        (m.params, r.result)
        for m, r in zip(fr.family.members, fr.results, strict=True)
        if r.result is not None
    ]


def event_runs(event: str, fams: dict[str, FamilyResult], network: Network) -> EventRuns | None:
    """The event's runs, or ``None`` if a member failed (the event is then left out instead of
    inventing numbers)."""
    dt = float(network.dt)
    first = TraceNames.volume(network.tanks[0].name)
    duration = (
        max(
            (
                len(r.result.traces[first])
                for fr in fams.values()
                for r in fr.results
                if r.result is not None
            ),
            default=0,
        )
        * dt
    )
    if not all(r.ok for fr in fams.values() for r in fr.results):
        return None
    return EventRuns(
        event,
        _members(fams["gamma"]),
        _members(fams["bound"]),
        _members(fams["scale"]),
        _members(fams["offset"]),
        dt,
        figure_window(network, event, duration),
        figure_tanks(network),
    )


def _pct(value: float, ref: float) -> float:
    """Change against the reference in percent (positive = more)."""
    return 100.0 * (value - ref) / ref if ref else math.nan


def _stored(result: SimulationResult, ev: EventRuns) -> float:
    """Mean over the figure window of the volume stored in the figure tanks together (m3;
    Astlingen: T2, T3, T4 and T6).

    The paper reads its figures at the peaks; on these events every controller fills the four
    tanks to the brim at the storm's peak (equal maxima), so the mean stored volume is the
    measure that can tell the scenarios apart."""
    total = 0.0
    for t in ev.tanks:
        v = result.traces[TraceNames.volume(t)]
        total += float(v[window_index(len(v), ev.dt, ev.window)].mean())
    return total


def _corr_sign(x: Sequence[float], y: Sequence[float]) -> float:
    """Spearman rank correlation (ties ranked equally); nan if either side is constant."""
    from scipy.stats import spearmanr

    if len(x) < 3 or len(set(x)) < 2 or len(set(y)) < 2:
        return math.nan
    return float(spearmanr(x, y).statistic)


def gamma_evidence(ev: EventRuns) -> dict[str, Evidence]:
    """Close to the MPC whatever gamma; the smaller gamma, the more stored (section 4.1)."""
    g = ev.gamma
    ref = g[0][1].kpis
    devs = [(p.gamma, _pct(r.kpis.total, ref.total), _pct(r.kpis.wwtp, ref.wwtp)) for p, r in g[1:]]
    worst = max(max(abs(d[1]), abs(d[2])) for d in devs)
    close = Evidence(
        ev.event,
        worst <= 1.0,
        "largest change against MPC "
        + f"{worst:.2f} % ("
        + ", ".join(f"gamma {gm:g}: CSO {c:+.2f} %, WWTP {w:+.2f} %" for gm, c, w in devs)
        + ")",
    )
    stored = [(p.gamma, _stored(r, ev)) for p, r in g[1:]]
    rho = _corr_sign([x for x, _ in stored], [y for _, y in stored])
    peaks = Evidence(
        ev.event,
        bool(rho < 0),
        f"rank correlation {rho:+.2f}; mean stored volume "
        + ", ".join(f"gamma {gm:g}: {v:,.0f} m3" for gm, v in stored),
    )
    return {"gamma_close": close, "gamma_peaks": peaks}


def bound_evidence(ev: EventRuns) -> dict[str, Evidence]:
    """Close to the MPC for every bound; the larger p, the less stored and CSO (section 4.2)."""
    b = ev.bound
    ref = b[0][1].kpis
    bd = [(p.bound, r.kpis.total - ref.total, _pct(r.kpis.total, ref.total)) for p, r in b[1:]]
    close = Evidence(
        ev.event,
        max(abs(x[2]) for x in bd) <= 1.0,
        ", ".join(f"p {bb:g}: {d:+,.0f} m3 ({pc:+.2f} %)" for bb, d, pc in bd),
    )
    bp = sorted((p.bound, _stored(r, ev), r.kpis.total) for p, r in b[1:])
    cons = bp[-1][1] < bp[0][1] and bp[-1][2] < bp[0][2]
    conservative = Evidence(
        ev.event,
        cons,
        ", ".join(f"p {x:g}: mean stored {pk:,.0f} m3, CSO {c:,.0f} m3" for x, pk, c in bp),
    )
    return {"bound_close": close, "bound_conservative": conservative}


def _kpis_at(members: Members, controller: str, a: float, ref: KPIs) -> KPIs:
    """The KPIs of ``controller`` at scale ``a`` (the reference is the MPC at a 1)."""
    for p, r in members:
        if p.controller == controller and abs(p.scale - a) < 1e-9:
            return r.kpis
    if controller == "mpc" and a == 1.0:
        return ref
    raise KeyError(f"no {controller} member at scale {a:g}")


def scale_evidence(ev: EventRuns) -> dict[str, Evidence]:
    """Overestimation worsens both; underestimation the MPC more than the CC-MPC (4.3).

    Each controller's overestimation is judged against its own perfect-forecast run (the
    CC-MPC against the CC-MPC at a 1, not the MPC: against the MPC a CC-MPC that starts better
    could hide its own deterioration); the WWTP direction is Table 8's (it falls)."""
    s = ev.scale
    ref = s[0][1].kpis
    over = []
    shown_over = True
    for ctrl in ("mpc", "ccmpc"):
        own = _kpis_at(s, ctrl, 1.0, ref)
        k11, k12 = _kpis_at(s, ctrl, 1.1, ref), _kpis_at(s, ctrl, 1.2, ref)
        shown_over &= k12.total > k11.total > own.total and k12.wwtp <= own.wwtp
        over.append(
            f"{ctrl} against its own a 1: a 1.1 CSO {_pct(k11.total, own.total):+.2f} %, "
            f"a 1.2 {_pct(k12.total, own.total):+.2f} % (WWTP "
            f"{_pct(k12.wwtp, own.wwtp):+.2f} %; against the MPC reference: a 1.2 CSO "
            f"{_pct(k12.total, ref.total):+.2f} %)"
        )
    m08, c08 = _kpis_at(s, "mpc", 0.8, ref), _kpis_at(s, "ccmpc", 0.8, ref)
    dm, dc = _pct(m08.total, ref.total), _pct(c08.total, ref.total)
    return {
        "scale_over": Evidence(ev.event, shown_over, "; ".join(over)),
        "scale_under_mpc": Evidence(
            ev.event,
            dm > 0.1,
            f"MPC a 0.8: total CSO {dm:+.2f} % against the perfect forecast "
            f"({m08.total:,.0f} vs {ref.total:,.0f} m3)",
        ),
        "scale_under_cc": Evidence(
            ev.event,
            abs(dc) < 1.0 and abs(dc) < abs(dm),
            f"CC-MPC a 0.8: {dc:+.2f} %, MPC a 0.8: {dm:+.2f} %",
        ),
        "scale_under_creek": Evidence(
            ev.event,
            c08.creek > ref.creek,
            f"creek CSO CC-MPC a 0.8 {c08.creek:,.0f} m3 vs reference {ref.creek:,.0f} m3 "
            f"({_pct(c08.creek, ref.creek):+.2f} %)",
        ),
    }


def offset_evidence(ev: EventRuns) -> dict[str, Evidence]:
    """The large offset is the worst for CSO and WWTP; the small ones worsen CSO (4.4)."""
    o = ev.offset
    ref = o[0][1].kpis
    large = small = True
    parts = []
    for ctrl in ("mpc", "ccmpc"):
        ks = {p.offset: r.kpis for p, r in o if p.controller == ctrl}
        ks.setdefault(0.0, ref)
        own = ks[0.0]  # the controller's own b 0 run (the CC-MPC's, not the MPC's)
        t01 = ks[0.1].total
        large &= (
            _pct(t01, own.total) > 0.5
            and _pct(t01, ref.total) > 0.5
            and t01 == max(k.total for k in ks.values())
            and ks[0.1].wwtp < own.wwtp
        )
        small &= ks[0.005].total > own.total and ks[0.02].total > own.total
        parts.append(
            f"{ctrl} against its own b 0: b 0.005 {_pct(ks[0.005].total, own.total):+.2f}"
            f" %, 0.02 {_pct(ks[0.02].total, own.total):+.2f} %, 0.1 "
            f"{_pct(t01, own.total):+.2f} % (WWTP at 0.1 "
            f"{_pct(ks[0.1].wwtp, own.wwtp):+.2f} %; against the MPC reference: 0.1 "
            f"{_pct(t01, ref.total):+.2f} %)"
        )
    return {
        "offset_large": Evidence(ev.event, large, "; ".join(parts)),
        "offset_small": Evidence(ev.event, small, "; ".join(parts)),
    }


def _changes(members: Members, controller: str | None = None) -> list[float]:
    """|change of total CSO| against the family's reference, of the members after it (or of
    every member of ``controller``)."""
    ref = members[0][1].kpis
    chosen = (
        members[1:]
        if controller is None
        else [(p, r) for p, r in members if p.controller == controller]
    )
    return [abs(_pct(r.kpis.total, ref.total)) for _, r in chosen]


def only_biases_evidence(ev: EventRuns) -> dict[str, Evidence]:
    """gamma and the bound change the CC-MPC less than the biases do (Conclusion)."""
    cc_noise = _changes(ev.gamma) + _changes(ev.bound)
    cc_bias = _changes(ev.scale, "ccmpc") + _changes(ev.offset, "ccmpc")
    return {
        "only_biases": Evidence(
            ev.event,
            max(cc_noise) < max(cc_bias),
            f"CC-MPC: largest |change| over gamma and bound {max(cc_noise):.2f} %, over the "
            f"biases {max(cc_bias):.2f} %",
        )
    }


#: Each check reads one event's runs and gives evidence for some of the :data:`CLAIMS`.
CHECKS: tuple[Callable[[EventRuns], dict[str, Evidence]], ...] = (
    gamma_evidence,
    bound_evidence,
    scale_evidence,
    offset_evidence,
    only_biases_evidence,
)


def findings(by_event: dict[str, dict[str, FamilyResult]], network: Network) -> list[Finding]:
    """Every claim of :data:`CLAIMS` with its evidence from each event whose runs all
    succeeded."""
    found = {key: Finding(key, section, claim) for key, (section, claim) in CLAIMS.items()}
    for event, fams in sorted(by_event.items()):
        ev = event_runs(event, fams, network)
        if ev is None:
            continue
        for check in CHECKS:
            for key, evidence in check(ev).items():
                found[key].evidence.append(evidence)
    return list(found.values())


def results_markdown(
    found: list[Finding],
    events: Sequence[str],
    wall: dict[str, float],
    executor: str,
    commit: str = "",
) -> str:
    lines = [
        "# The paper reproduced",
        "",
        f"`ccmpc reproduce --events {' '.join(events)}` ({executor}"
        + (f", commit {commit}" if commit else "")
        + "): the paper's four experiment "
        "families (22 distinct closed-loop runs per event) on the shipped rain events, "
        "horizon 24. The paper reports one long rain series; these are single events, so the "
        "absolute volumes differ and the comparison is of the qualitative findings. Tables "
        "and figures are written next to this file by the command (not committed).",
        "",
        "| event | wall time |",
        "| --- | ---: |",
    ]
    lines += [f"| {e} | {wall[e]:.0f} s |" for e in events if e in wall]
    lines += ["", "| finding (paper section) | verdict |", "| --- | --- |"]
    for f in found:
        lines.append(f"| {f.claim} ({f.section}) | {f.verdict} |")
    lines.append("")
    for f in found:
        lines += [f"## {f.section}: {f.verdict}", "", f"*{f.claim}.*", ""]
        for e in f.evidence:
            mark = "yes" if e.shown else "no"
            lines.append(f"- **{e.event}** ({mark}): {e.numbers}")
        lines.append("")
    return "\n".join(lines)


# --- the whole run --------------------------------------------------------------------------------


def write_event(
    out: Path, event: str, results: Sequence[FamilyResult], network: Network
) -> dict[str, Any]:
    """``out/<event>/``: each family's tables (md, csv, json, html) and its volume figure and
    CSV; returns every member's parameters, KPIs and error for ``summary.json``."""
    edir = out / event
    edir.mkdir(parents=True, exist_ok=True)
    window = figure_window(network, event, network.event(event).duration_s)
    members: dict[str, Any] = {}
    for fr in results:
        rep = fr.report()
        name = fr.family.name
        (edir / f"{name}.md").write_text(rep.to_markdown(), encoding="utf-8")
        (edir / f"{name}.csv").write_text(rep.to_csv(), encoding="utf-8")
        (edir / f"{name}.json").write_text(rep.to_json() + "\n", encoding="utf-8")
        (edir / f"{name}.html").write_text(
            to_html(rep, f"{fr.family.title} ({event})"), encoding="utf-8"
        )
        (edir / f"{name}-volumes.csv").write_text(
            volumes_csv(fr, float(network.dt), window, figure_tanks(network)), encoding="utf-8"
        )
        fig = volumes_figure(fr, network, event, window)
        fig.write_html(edir / f"{name}-volumes.html", include_plotlyjs="directory")
        for m, r in zip(fr.family.members, fr.results, strict=True):
            members.setdefault(
                m.label + f" [{name}]",
                {
                    "params": m.params.to_dict(),
                    "kpis": r.result.kpis.to_dict() if r.result is not None else None,
                    "error": r.error,
                },
            )
    return members


def reproduce(
    network: Network,
    events: Sequence[str],
    out: Path,
    workdir: Path,
    *,
    executor: Executor,
    executor_name: str = "local",
    horizon: int = 24,
    progress: Callable[[str, int, int], None] | None = None,
    commit: str = "",
    network_ref: str | None = None,
    uncertainty: str = "paper",
) -> tuple[list[Finding], dict[str, float]]:
    """Run the paper's families on every event, write the files (see the module docstring) and
    return the findings and each event's wall time (s). ``network_ref``: how the runs name the
    network (a shipped name or a .toml path; default ``network.name``). ``uncertainty``: the
    runs' (``RunParams.uncertainty``; "paper", the paper's CC-MPC, by default)."""
    out.mkdir(parents=True, exist_ok=True)
    by_event: dict[str, dict[str, FamilyResult]] = {}
    wall: dict[str, float] = {}
    summary: dict[str, Any] = {"executor": executor_name, "horizon": horizon, "events": {}}
    for event in events:
        # the paper's controller (its cost, sigma and model, no tail), not the project's default
        base = replace(
            RunParams(),
            event=event,
            horizon=horizon,
            network=network_ref or network.name,
            formulation="paper",
            uncertainty=uncertainty,
        )
        fams = families("paper", base)
        t0 = time.perf_counter()

        def prog(done: int, total: int, ev: str = event) -> None:
            if progress is not None:
                progress(ev, done, total)

        results = run_families(fams, workdir, progress=prog, executor=executor)
        wall[event] = time.perf_counter() - t0
        by_event[event] = {fr.family.name: fr for fr in results}
        members = write_event(out, event, results, network)
        summary["events"][event] = {"wall_s": wall[event], "members": members}
    found = findings(by_event, network)
    (out / "results.md").write_text(
        results_markdown(found, events, wall, executor_name, commit), encoding="utf-8"
    )
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return found, wall
