"""The tank-volume figures of a family (like the paper's Figures 2-5) and their CSV.

Which tanks, and which days of which event, come from the network's description
(``[figures]``; without it: the controlled tanks, whole events). Astlingen's: T2, T3, T4 and T6,
and days 10 and 11 of aug2000 (13 days) as in the paper; the shorter events in full.
"""

from __future__ import annotations

import csv
import io
import re
from typing import Any

import numpy as np

from solver.evaluation import TraceNames
from solver.network import Network
from solver.studies.members import FamilyResult

#: Colours per scenario position, the same in every figure (Okabe-Ito, colour-blind safe).
COLOURS = (
    "#000000",
    "#E69F00",
    "#56B4E9",
    "#009E73",
    "#D55E00",
    "#0072B2",
    "#CC79A7",
    "#F0E442",
    "#999999",
    "#882255",
)


def figure_tanks(network: Network) -> tuple[str, ...]:
    """The tanks of the volume figures: ``[figures] tanks``, else the controlled tanks."""
    return network.figure_tanks or tuple(t.name for t in network.controlled)


def figure_window(network: Network, event: str, duration_s: float) -> tuple[float, float]:
    """The seconds of ``event`` shown: its ``[figures] windows`` entry (days from the start)
    when the event lasts past the window's end, else the whole event."""
    window = network.figure_windows.get(event)
    if window is not None and duration_s > window[1] * 86400:
        return window[0] * 86400.0, window[1] * 86400.0
    return 0.0, duration_s


def _title(tank: str) -> str:
    """The paper's panel titles: "Tank 2" for T2."""
    return f"Tank {tank[1:]}" if re.fullmatch(r"T\d+", tank) else f"Tank {tank}"


def window_index(n: int, dt: float, window: tuple[float, float]) -> np.ndarray:
    """The indices of the steps (``n`` of ``dt`` s) inside ``window`` (s from the start)."""
    t = np.arange(n) * dt
    return np.flatnonzero((t >= window[0]) & (t <= window[1]))


def volumes_csv(
    fr: FamilyResult, dt: float, window: tuple[float, float], tanks: tuple[str, ...]
) -> str:
    """The figure's volumes in the window: ``time_h`` and one column per member and tank."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    cols = [(m.label, t) for m in fr.family.members for t in tanks]
    w.writerow(["time_h"] + [f"{label} {t} (m3)" for label, t in cols])
    series = []
    n = 0
    for res in fr.results:
        for t in tanks:
            v = res.result.traces[TraceNames.volume(t)] if res.result is not None else np.array([])
            series.append(v)
            n = max(n, len(v))
    idx = window_index(n, dt, window)
    for k in idx:
        row = [f"{k * dt / 3600:.4f}"]
        row += [f"{s[k]:.3f}" if k < len(s) else "" for s in series]
        w.writerow(row)
    return buf.getvalue()


def volumes_figure(
    fr: FamilyResult, network: Network, event: str, window: tuple[float, float]
) -> Any:
    """A plotly figure, one panel per tank of :func:`figure_tanks`, one line per member (the
    reference dotted) and the tank's maximum volume dashed."""
    from plotly.subplots import make_subplots

    tanks = figure_tanks(network)
    cols = min(2, len(tanks))
    rows = -(-len(tanks) // cols)
    fig = make_subplots(
        rows=rows,
        cols=cols,
        subplot_titles=[_title(t) for t in tanks],
        shared_xaxes=True,
        vertical_spacing=0.1,
    )
    dt = float(network.dt)
    for j, (member, res) in enumerate(zip(fr.family.members, fr.results, strict=True)):
        if res.result is None:
            continue
        colour = COLOURS[j % len(COLOURS)]
        for p, tank in enumerate(tanks):
            v = res.result.traces[TraceNames.volume(tank)]
            idx = window_index(len(v), dt, window)
            fig.add_scatter(
                x=idx * dt / 86400.0,
                y=v[idx],
                mode="lines",
                name=member.label,
                legendgroup=member.label,
                showlegend=(p == 0),
                line={"color": colour, "width": 1.5, "dash": "dot" if j == 0 else "solid"},
                row=p // cols + 1,
                col=p % cols + 1,
            )
    for p, tank in enumerate(tanks):
        vmax = network.tank(tank).max_volume
        fig.add_hline(
            y=vmax,
            line={"color": "#b00", "width": 1, "dash": "dash"},
            annotation_text=f"max {vmax:,.0f} m3",
            annotation_position="top left",
            row=p // cols + 1,
            col=p % cols + 1,
        )
        fig.update_yaxes(title_text="Volume (m3)", row=p // cols + 1, col=p % cols + 1)
        fig.update_xaxes(title_text="Time since start (days)", row=p // cols + 1, col=p % cols + 1)
    fig.update_layout(
        title=f"{fr.family.title}: tank volumes, {event}",
        height=375 * rows,
        template="plotly_white",
        legend={"orientation": "h", "y": -0.12},
    )
    return fig
