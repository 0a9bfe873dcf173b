"""The paper reproduced: all four experiment families on the shipped events, their tables
(like Tables 3-10), the tank-volume figures (like Figures 2-5) and a ``results.md`` that checks
each of the paper's qualitative findings against our runs, with the numbers.

Output layout (``--out DIR``)::

    DIR/results.md                      the findings, event by event
    DIR/summary.json                    wall time, executor, every member's KPIs
    DIR/<event>/<family>.md|.csv|.json|.html   the CSO and WWTP tables
    DIR/<event>/<family>-volumes.html|.csv     T2, T3, T4, T6 volumes, one line per scenario
    DIR/<event>/plotly.min.js           the figures' JavaScript (from the plotly package)

The paper shows days 10 and 11 of its series in the figures; for aug2000 (13 days) the figures
show the same two days, for the shorter events the whole event.
"""

from __future__ import annotations

import csv
import html
import io
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from solver.network import Network
from solver.report import Report, format_percent, format_volume
from solver.simulation import RunParams
from solver.sweep import Executor, FamilyResult, families, run_families

FIG_TANKS = ("T2", "T3", "T4", "T6")
DEFAULT_EVENTS = ("aug2000", "oct2000", "oct2005", "aug2008")
#: Colours per scenario position, the same in every figure (Okabe-Ito, colour-blind safe).
COLOURS = ("#000000", "#E69F00", "#56B4E9", "#009E73", "#D55E00", "#0072B2", "#CC79A7",
           "#F0E442", "#999999", "#882255")


def figure_window(event: str, duration_s: float) -> tuple[float, float]:
    """Days 10 and 11 of aug2000 as in the paper's figures; other events in full."""
    if event == "aug2000" and duration_s > 11 * 86400:
        return 9 * 86400.0, 11 * 86400.0
    return 0.0, duration_s


# --- tables and figures ---------------------------------------------------------------------------


def report_html(report: Report, title: str) -> str:
    """Both tables as a standalone HTML page (thousands separators, percents as the paper)."""
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title>",
        "<style>body{font-family:sans-serif}table{border-collapse:collapse;margin:1em 0}"
        "td,th{border:1px solid #999;padding:2px 8px;text-align:right}"
        "th:first-child,td:first-child{text-align:left}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
    ]
    for table in report.tables:
        parts.append(f"<h2>{html.escape(table.title)}</h2><table><tr>")
        parts.append(f"<th>{html.escape(table.corner)}</th>")
        parts += [f"<th>{html.escape(c)}</th>" for c in table.columns]
        parts.append("</tr>")
        for row in table.rows:
            fmt = format_percent if row.kind == "percent" else format_volume
            cells = "".join(f"<td>{fmt(v)}</td>" for v in row.values)
            parts.append(f"<tr><td>{html.escape(row.label)}</td>{cells}</tr>")
        parts.append("</table>")
    parts.append("</body></html>")
    return "\n".join(parts)


def _window_index(n: int, dt: float, window: tuple[float, float]) -> np.ndarray:
    t = np.arange(n) * dt
    return np.flatnonzero((t >= window[0]) & (t <= window[1]))


def volumes_csv(fr: FamilyResult, dt: float, window: tuple[float, float]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    cols = [(m.label, t) for m in fr.family.members for t in FIG_TANKS]
    w.writerow(["time_h"] + [f"{label} {t} (m3)" for label, t in cols])
    series = []
    n = 0
    for res in fr.results:
        for t in FIG_TANKS:
            v = res.result.traces[f"V_{t}"] if res.result is not None else np.array([])
            series.append(v)
            n = max(n, len(v))
    idx = _window_index(n, dt, window)
    for k in idx:
        row = [f"{k * dt / 3600:.4f}"]
        row += [f"{s[k]:.3f}" if k < len(s) else "" for s in series]
        w.writerow(row)
    return buf.getvalue()


def volumes_figure(
    fr: FamilyResult, network: Network, event: str, window: tuple[float, float]
) -> Any:
    from plotly.subplots import make_subplots

    fig = make_subplots(rows=2, cols=2, subplot_titles=[f"Tank {t[1:]}" for t in FIG_TANKS],
                        shared_xaxes=True, vertical_spacing=0.1)
    dt = float(network.dt)
    for j, (member, res) in enumerate(zip(fr.family.members, fr.results, strict=True)):
        if res.result is None:
            continue
        colour = COLOURS[j % len(COLOURS)]
        for p, tank in enumerate(FIG_TANKS):
            v = res.result.traces[f"V_{tank}"]
            idx = _window_index(len(v), dt, window)
            fig.add_scatter(
                x=idx * dt / 86400.0, y=v[idx], mode="lines", name=member.label,
                legendgroup=member.label, showlegend=(p == 0),
                line={"color": colour, "width": 1.5, "dash": "dot" if j == 0 else "solid"},
                row=p // 2 + 1, col=p % 2 + 1,
            )
    for p, tank in enumerate(FIG_TANKS):
        vmax = network.tank(tank).max_volume
        fig.add_hline(y=vmax, line={"color": "#b00", "width": 1, "dash": "dash"},
                      annotation_text=f"max {vmax:,.0f} m3", annotation_position="top left",
                      row=p // 2 + 1, col=p % 2 + 1)
        fig.update_yaxes(title_text="Volume (m3)", row=p // 2 + 1, col=p % 2 + 1)
        fig.update_xaxes(title_text="Time since start (days)", row=p // 2 + 1, col=p % 2 + 1)
    fig.update_layout(title=f"{fr.family.title}: tank volumes, {event}", height=750,
                      template="plotly_white", legend={"orientation": "h", "y": -0.12})
    return fig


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


def _members(fr: FamilyResult) -> list[tuple[RunParams, Any]]:
    return [(m.params, r.result) for m, r in zip(fr.family.members, fr.results, strict=True)]


def _pct(value: float, ref: float) -> float:
    """Change against the reference in percent (positive = more)."""
    return 100.0 * (value - ref) / ref if ref else math.nan


def _stored(result: Any, dt: float, window: tuple[float, float]) -> float:
    """Mean over the figure window of the volume stored in T2, T3, T4 and T6 together (m3).

    The paper reads its figures at the peaks; on these events every controller fills the four
    tanks to the brim at the storm's peak (equal maxima), so the mean stored volume is the
    measure that can tell the scenarios apart."""
    total = 0.0
    for t in FIG_TANKS:
        v = result.traces[f"V_{t}"]
        total += float(v[_window_index(len(v), dt, window)].mean())
    return total


def _corr_sign(x: Sequence[float], y: Sequence[float]) -> float:
    """Spearman rank correlation (ties ranked equally); nan if either side is constant."""
    from scipy.stats import spearmanr

    if len(x) < 3 or len(set(x)) < 2 or len(set(y)) < 2:
        return math.nan
    return float(spearmanr(x, y).statistic)


def findings(
    by_event: dict[str, dict[str, FamilyResult]], network: Network
) -> list[Finding]:
    dt = float(network.dt)
    F = {
        "gamma_close": Finding(
            "gamma_close", "4.1 (Tables 3, 4)",
            "CSO and WWTP volumes of the CC-MPC stay close to the deterministic MPC whatever "
            "the confidence level (checked: within 1 % for gamma 0.6-1.0)"),
        "gamma_peaks": Finding(
            "gamma_peaks", "4.1 (Figure 2)",
            "the smaller the confidence level, the larger the tank volumes "
            "(checked: rank correlation of gamma with the mean volume stored in T2, T3, T4 and "
            "T6 over the figure window < 0)"),
        "bound_close": Finding(
            "bound_close", "4.2 (Tables 5, 6)",
            "deviations from the deterministic MPC are negligible, up to a few hundred m3, for "
            "bounds of 25, 50 and 75 % (checked: total CSO within 1 %)"),
        "bound_conservative": Finding(
            "bound_conservative", "4.2 (Figure 3, Table 5)",
            "the larger the uncertainty bound, the smaller the tank volumes and the less CSO "
            "(checked: the mean stored volume in T2, T3, T4, T6 and the total CSO both fall from "
            "p 0.25 to 0.75)"),
        "scale_over": Finding(
            "scale_over", "4.3 (Tables 7, 8)",
            "with an overestimating forecast (a > 1) both MPC types get worse in CSO as the "
            "overestimation grows, with a slightly larger WWTP volume (checked: total CSO at "
            "a 1.2 > a 1.1 > perfect for MPC and CC-MPC, WWTP at a 1.2 >= perfect)"),
        "scale_under_mpc": Finding(
            "scale_under_mpc", "4.3 (Table 7)",
            "with an underestimating forecast the deterministic MPC is clearly worse in CSO "
            "than with a perfect one (checked: total CSO at a 0.8 more than 0.1 % above)"),
        "scale_under_cc": Finding(
            "scale_under_cc", "4.3, Conclusion",
            "with an underestimating forecast the CC-MPC stays close to the perfect-forecast "
            "MPC, and closer than the MPC does (checked: |change| at a 0.8 below 1 % and below "
            "the MPC's)"),
        "scale_under_creek": Finding(
            "scale_under_creek", "4.3 (Table 7)",
            "the CC-MPC with an underestimating forecast sends more of its CSO to the creek "
            "(checked: creek CSO at a 0.8 above the reference)"),
        "offset_large": Finding(
            "offset_large", "4.4 (Tables 9, 10)",
            "an offset of 0.1 m3/s (10 times the dry-weather inflow) makes CSO clearly worse, "
            "the worst of the offsets, and the WWTP volume worse too (checked for MPC and "
            "CC-MPC: total CSO at b 0.1 more than 0.5 % above the reference and the largest, "
            "WWTP below)"),
        "offset_small": Finding(
            "offset_small", "4.4 (Tables 9, 10)",
            "the small offsets 0.005 and 0.02 m3/s make CSO worse too (checked for MPC and "
            "CC-MPC: total CSO at both above the reference)"),
        "only_biases": Finding(
            "only_biases", "Conclusion",
            "only the biases affect the CC-MPC's performance: the confidence level and the "
            "bound change it less than the scaled and offset biases (checked: largest |change| "
            "of total CSO over the gamma and bound families below that over scale and offset)"),
    }
    for event, fams in sorted(by_event.items()):
        duration = max(
            (len(r.result.traces["V_T1"]) for fr in fams.values() for r in fr.results
             if r.result is not None), default=0) * dt
        window = figure_window(event, duration)
        ok = all(r.ok for fr in fams.values() for r in fr.results)
        if not ok:
            continue
        g = _members(fams["gamma"])
        ref = g[0][1].kpis
        devs = [(p.gamma, _pct(r.kpis.total, ref.total), _pct(r.kpis.wwtp, ref.wwtp))
                for p, r in g[1:]]
        worst = max(max(abs(d[1]), abs(d[2])) for d in devs)
        F["gamma_close"].evidence.append(Evidence(
            event, worst <= 1.0,
            "largest change against MPC " + f"{worst:.2f} % ("
            + ", ".join(f"gamma {gm:g}: CSO {c:+.2f} %, WWTP {w:+.2f} %" for gm, c, w in devs)
            + ")"))
        stored = [(p.gamma, _stored(r, dt, window)) for p, r in g[1:]]
        rho = _corr_sign([x for x, _ in stored], [y for _, y in stored])
        F["gamma_peaks"].evidence.append(Evidence(
            event, bool(rho < 0),
            f"rank correlation {rho:+.2f}; mean stored volume "
            + ", ".join(f"gamma {gm:g}: {v:,.0f} m3" for gm, v in stored)))
        b = _members(fams["bound"])
        ref_b = b[0][1].kpis
        bd = [(p.bound, r.kpis.total - ref_b.total, _pct(r.kpis.total, ref_b.total))
              for p, r in b[1:]]
        F["bound_close"].evidence.append(Evidence(
            event, max(abs(x[2]) for x in bd) <= 1.0,
            ", ".join(f"p {bb:g}: {d:+,.0f} m3 ({pc:+.2f} %)" for bb, d, pc in bd)))
        bp = sorted((p.bound, _stored(r, dt, window), r.kpis.total) for p, r in b[1:])
        cons = bp[-1][1] < bp[0][1] and bp[-1][2] < bp[0][2]
        F["bound_conservative"].evidence.append(Evidence(
            event, cons,
            ", ".join(f"p {x:g}: mean stored {pk:,.0f} m3, CSO {c:,.0f} m3" for x, pk, c in bp)))
        s = _members(fams["scale"])
        ref_s = s[0][1].kpis

        def at(
            ctrl: str, a: float, members: list[tuple[RunParams, Any]] = s, ref: Any = ref_s
        ) -> Any:
            for p, r in members:
                if p.controller == ctrl and abs(p.scale - a) < 1e-9:
                    return r.kpis
            return ref if ctrl == "mpc" and a == 1.0 else None

        over = []
        shown_over = True
        for ctrl in ("mpc", "ccmpc"):
            k11, k12 = at(ctrl, 1.1), at(ctrl, 1.2)
            shown_over &= k12.total > k11.total > ref_s.total and k12.wwtp >= ref_s.wwtp
            over.append(f"{ctrl} a 1.1: CSO {_pct(k11.total, ref_s.total):+.2f} %, a 1.2: "
                        f"{_pct(k12.total, ref_s.total):+.2f} % (WWTP "
                        f"{_pct(k12.wwtp, ref_s.wwtp):+.2f} %)")
        F["scale_over"].evidence.append(Evidence(event, shown_over, "; ".join(over)))
        m08, c08 = at("mpc", 0.8), at("ccmpc", 0.8)
        dm, dc = _pct(m08.total, ref_s.total), _pct(c08.total, ref_s.total)
        F["scale_under_mpc"].evidence.append(Evidence(
            event, dm > 0.1, f"MPC a 0.8: total CSO {dm:+.2f} % against the perfect forecast "
            f"({m08.total:,.0f} vs {ref_s.total:,.0f} m3)"))
        F["scale_under_cc"].evidence.append(Evidence(
            event, abs(dc) < 1.0 and abs(dc) < abs(dm),
            f"CC-MPC a 0.8: {dc:+.2f} %, MPC a 0.8: {dm:+.2f} %"))
        F["scale_under_creek"].evidence.append(Evidence(
            event, c08.creek > ref_s.creek,
            f"creek CSO CC-MPC a 0.8 {c08.creek:,.0f} m3 vs reference {ref_s.creek:,.0f} m3 "
            f"({_pct(c08.creek, ref_s.creek):+.2f} %)"))
        o = _members(fams["offset"])
        ref_o = o[0][1].kpis
        large = small = True
        parts = []
        for ctrl in ("mpc", "ccmpc"):
            ks = {p.offset: r.kpis for p, r in o if p.controller == ctrl}
            ks.setdefault(0.0, ref_o)
            t01 = ks[0.1].total
            large &= (_pct(t01, ref_o.total) > 0.5
                      and t01 == max(k.total for k in ks.values())
                      and ks[0.1].wwtp < ref_o.wwtp)
            small &= ks[0.005].total > ref_o.total and ks[0.02].total > ref_o.total
            parts.append(f"{ctrl}: b 0.005 {_pct(ks[0.005].total, ref_o.total):+.2f} %, "
                         f"0.02 {_pct(ks[0.02].total, ref_o.total):+.2f} %, 0.1 "
                         f"{_pct(t01, ref_o.total):+.2f} % (WWTP at 0.1 "
                         f"{_pct(ks[0.1].wwtp, ref_o.wwtp):+.2f} %)")
        F["offset_large"].evidence.append(Evidence(event, large, "; ".join(parts)))
        F["offset_small"].evidence.append(Evidence(event, small, "; ".join(parts)))
        cc_noise = [abs(_pct(r.kpis.total, ref.total)) for p, r in g[1:]]
        cc_noise += [abs(_pct(r.kpis.total, ref_b.total)) for p, r in b[1:]]
        cc_bias = [abs(_pct(r.kpis.total, ref_s.total)) for p, r in s if p.controller == "ccmpc"]
        cc_bias += [abs(_pct(r.kpis.total, ref_o.total)) for p, r in o if p.controller == "ccmpc"]
        F["only_biases"].evidence.append(Evidence(
            event, max(cc_noise) < max(cc_bias),
            f"CC-MPC: largest |change| over gamma and bound {max(cc_noise):.2f} %, over the "
            f"biases {max(cc_bias):.2f} %"))
    return list(F.values())


def results_markdown(
    found: list[Finding], events: Sequence[str], wall: dict[str, float], executor: str,
    commit: str = "",
) -> str:
    lines = [
        "# The paper reproduced",
        "",
        f"`ccmpc reproduce --events {' '.join(events)}` ({executor}"
        + (f", commit {commit}" if commit else "") + "): the paper's four experiment "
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
) -> tuple[list[Finding], dict[str, float]]:
    out.mkdir(parents=True, exist_ok=True)
    by_event: dict[str, dict[str, FamilyResult]] = {}
    wall: dict[str, float] = {}
    summary: dict[str, Any] = {"executor": executor_name, "horizon": horizon, "events": {}}
    for event in events:
        base = replace(RunParams(), event=event, horizon=horizon, network=network.name)
        fams = families("paper", base)
        t0 = time.perf_counter()

        def prog(done: int, total: int, ev: str = event) -> None:
            if progress is not None:
                progress(ev, done, total)

        results = run_families(fams, workdir, progress=prog, executor=executor)
        wall[event] = time.perf_counter() - t0
        by_event[event] = {fr.family.name: fr for fr in results}
        edir = out / event
        edir.mkdir(parents=True, exist_ok=True)
        duration = network.event(event).duration_s
        window = figure_window(event, duration)
        members: dict[str, Any] = {}
        for fr in results:
            rep = fr.report()
            name = fr.family.name
            (edir / f"{name}.md").write_text(rep.to_markdown(), encoding="utf-8")
            (edir / f"{name}.csv").write_text(rep.to_csv(), encoding="utf-8")
            (edir / f"{name}.json").write_text(rep.to_json() + "\n", encoding="utf-8")
            (edir / f"{name}.html").write_text(
                report_html(rep, f"{fr.family.title} ({event})"), encoding="utf-8")
            (edir / f"{name}-volumes.csv").write_text(
                volumes_csv(fr, float(network.dt), window), encoding="utf-8")
            fig = volumes_figure(fr, network, event, window)
            fig.write_html(edir / f"{name}-volumes.html", include_plotlyjs="directory")
            for m, r in zip(fr.family.members, fr.results, strict=True):
                members.setdefault(m.label + f" [{name}]", {
                    "params": m.params.to_dict(),
                    "kpis": r.result.kpis.to_dict() if r.result is not None else None,
                    "error": r.error,
                })
        summary["events"][event] = {"wall_s": wall[event], "members": members}
    found = findings(by_event, network)
    (out / "results.md").write_text(
        results_markdown(found, events, wall, executor_name, commit), encoding="utf-8")
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    return found, wall
