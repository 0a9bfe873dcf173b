"""Writing a :class:`~solver.network.draft.draft.Draft` as TOML (with its comments) and a
summary."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

from solver.network.draft.hydraulics import FlowPath

if TYPE_CHECKING:
    from solver.network.draft.draft import Draft, InflowDraft, TankDraft
    from solver.network.types import Network

COMMENT_COLUMN = 32
DEFAULT_WEIGHTS = (  # Astlingen's weights, as a starting point
    ("river_creek_flow", 2.0, "per m3/s of overflow to a receiving water, per step"),
    ("wwtp_flow", -1.0, "per m3/s sent to the treatment plant, per step"),
    ("roughness", 0.01, "per (m3/s)^2 of change in each control flow"),
    ("slack", 10.0, "per m3 of chance-constraint slack, CC-MPC only"),
)


def q(s: str) -> str:
    """A TOML basic string (JSON's escapes are TOML's)."""
    return json.dumps(s, ensure_ascii=False)


def num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e15 else f"{x:.6g}"


def strings(items: list[str]) -> str:
    return "[" + ", ".join(q(s) for s in items) + "]"


def line(key: str, value: str, comment: str = "", todo: str = "") -> str:
    text = f"{key} = {value}"
    notes = [c for c in (comment, f"TODO: {todo}" if todo else "") if c]
    if notes:
        text = f"{text:<{COMMENT_COLUMN - 1}} # " + "; ".join(notes)
    return text


def path_text(path: FlowPath | None) -> str:
    if path is None:
        return ""
    return " -> ".join([*(f"{lk.name} -> {lk.dst}" for lk in path.links)]) or path.end


def draft_to_toml(d: Draft, network: Network | None = None) -> str:
    """The description's text; ``network``: the network built from it, whose numbers (volume,
    area, outflow) the tanks' comments give."""
    m = d.model
    out = [
        f"# Network description drafted from {m.path.name} by `ccmpc network init`.",
        "# Physical parameters (storage curves, outlet geometry, topology) stay in the .inp;",
        "# this file names what the model cannot tell. Check every line marked TODO, then run",
        "# `ccmpc network check` on this file.",
    ]
    if not m.units.identity:
        out.append(
            f"# The model is in {m.flow_units} ({m.units.describe()}); every number here is SI"
            " (m, m2, m3, m3/s), converted as the model is read."
        )
    out += [f"# CANNOT HANDLE: {c}" for c in d.cannot]
    out += [
        "",
        line("name", q(d.name)),
        line("inp", q(d.inp), '"pystorms:<network>" or a path to a .inp file'),
        line(
            "dt",
            num(d.dt),
            "sampling time of the internal model, s",
            "choose the control step (a multiple of the routing step)",
        ),
    ]
    if d.wwtp is None:
        out.append(line("wwtp_outfall", q(""), todo="the model has no outfall"))
    else:
        out.append(
            line(
                "wwtp_outfall",
                q(d.wwtp),
                d.wwtp_why,
                "check that this outfall is the treatment plant",
            )
        )
    series = ", ".join(f"{g} reads {s}" for g, s in d.gauge_series.items())
    out.append(line("gauges", strings(d.gauges), series))
    if d.event_series:
        out.append(
            line("event_series", q(d.event_series), f"events in the .inp: {', '.join(d.events)}")
        )
    else:
        out.append(
            '# event_series = "{event}raingage{index}"   '
            "# TODO: optional: how more events' series are named; "
            "without it the model's own period is the only event"
        )
    out += ["", "[weights]"]
    for key, value, comment in DEFAULT_WEIGHTS:
        out.append(line(key, num(value), comment, "Astlingen's value: set your priorities"))
    out += [
        "",
        "# Receiving waters: a weight per m3 of overflow (priorities between them).",
        "[receiving_waters]",
    ]
    for name, why in d.receiving_waters.items():
        todo = (
            "name the water body the flooding reaches"
            if name == "flooding"
            else f"name the water body of outfall {name}"
        )
        out.append(line(q(name), "1.0", why, todo))
    for t in d.tanks:
        built = network.tank(t.name).figures.strip() if network is not None else None
        out += ["", *tank_lines(t, built)]
    for f in d.inflows:
        out += ["", *inflow_lines(f)]
    for node, label, receiving in d.csos:
        weir = label != node
        out += [
            "",
            "[[csos]]",
            line("name", q(node), f"outfall of the overflow weir {label}" if weir else ""),
            line("label", q(label)),
            line(
                "receiving",
                q(receiving),
                todo="name the water body of this outfall"
                if weir
                else "check: a pipe overflow structure?",
            ),
        ]
    for lim in d.limits:
        if lim.refused is not None:
            out += [
                "",
                f"# [[limits]]   # TODO: not a limit check accepts: {lim.refused}",
                f"# link = {q(lim.link)}   # {lim.why}",
                f"# max_flow = {num(lim.max_flow)}",
            ]
            continue
        if lim.max_flow <= 0:
            out += [
                "",
                f"# [[limits]]   # TODO: {lim.why}: fill in its capacity and uncomment",
                f"# link = {q(lim.link)}",
                "# max_flow = ...",
            ]
            continue
        out += [
            "",
            "[[limits]]",
            line("link", q(lim.link), lim.why),
            line("max_flow", num(lim.max_flow), "m3/s", lim.todo or ""),
        ]
    out += [
        "",
        "# The settings in force when no valid plan is (the operations loop's fallback). "
        "`network check`",
        "# prints them and the flow they pass through each limit with every tank full.",
        "[safe_rule]",
        line(
            "rule",
            q("computed"),
            "the largest openings that hold every limit with every tank full",
            'decide: "computed", "settings" (with settings = {outlet = 0..1}), "static" '
            '(fully open) or "bc"',
        ),
    ]
    return "\n".join(out) + "\n"


def tank_lines(t: TankDraft, built: str | None = None) -> list[str]:
    """The tank's table; ``built``: the internal model's numbers (:attr:`Tank.figures`)."""
    s = t.storage
    shape = f"{s.shape} {s.curve}" if s.curve else s.shape
    lines = ["[[tanks]]", line("name", q(t.name), f"{shape}: {built}" if built else shape)]
    if t.outlet is not None:
        via = f" after conduits {', '.join(t.outlet_via)}" if t.outlet_via else ""
        lines.append(
            line(
                "orifice",
                q(t.outlet.name),
                f"{t.outlet.kind.value} {t.outlet.subtype}{via}".strip(),
            )
        )
        lines.append(
            line(
                "controlled",
                "true" if t.controlled else "false",
                t.control_why,
                "decide: is this outlet operated by the controller?",
            )
        )
    else:
        lines.append(line("controlled", "false", t.control_why))
    if t.overflow.kind == "weir":
        why = f"overflow weir {t.overflow.link} -> {t.overflow.reaches}"
        todo = "check the receiving water"
    else:
        why = "overflows by node flooding"
        todo = "name the receiving water the flooding reaches"
    lines.append(line("receiving", q(t.receiving), why, todo))
    lines.append(
        line(
            "overflow_weight",
            "1000",
            "",
            "priority of this tank's overflow (Astlingen: 1000..10000)",
        )
    )
    if t.downstream != "WWTP" and t.path is not None:
        route = path_text(t.path)
        if t.delay is None:
            lines.append(line("delay", "0", route, "a conduit's shape is unknown: set the delay"))
        else:
            assert t.travel_s is not None
            lines.append(
                line(
                    "delay",
                    str(t.delay),
                    f"{route}: {t.travel_s:.0f} s full-flow travel time",
                    "check" if t.todo else "",
                )
            )
    else:
        travel = "" if t.travel_s is None else f": {t.travel_s:.0f} s full-flow travel time"
        lines.append(f"# drains to {t.downstream}: {path_text(t.path)}{travel}")
    lines += [f"# TODO: {x}" for x in t.todo]
    return lines


def inflow_lines(f: InflowDraft) -> list[str]:
    lines = ["[[inflows]]", line("name", q(f.name), f"into {f.tank}")]
    if f.links:
        lines.append(line("links", strings(f.links), f"from {', '.join(f.sources)}"))
    if f.subcatchments:
        lines.append(
            line(
                "subcatchments",
                strings(f.subcatchments),
                "run-off straight onto the tank's flow path",
            )
        )
    if f.delay is None:
        lines.append(line("delay", "0", f"joins at {f.entry}", "set the delay"))
    else:
        assert f.travel_s is not None
        lines.append(
            line("delay", str(f.delay), f"joins at {f.entry}: {f.travel_s:.0f} s to {f.tank}")
        )
    return lines


def draft_summary(d: Draft, network: Network) -> str:
    """What init drafted, with the numbers of the network built from it (those of ``network
    check``)."""
    from solver.network.types import outlet_text

    units = "" if d.model.units.identity else f" (in {d.model.flow_units}, read in SI)"
    out = [f"{d.name}: {len(d.tanks)} tanks from {d.model.path.name}{units}"]
    for t in network.tanks:
        ctrl = " (controlled)" if t.controlled else ""
        delay = f", delay {t.delay}" if t.downstream != "WWTP" else ""
        td = next(x for x in d.tanks if x.name == t.name)
        over = f"weir to {td.overflow.reaches}" if td.overflow.kind == "weir" else "flooding"
        out.append(
            f"  {t.name:<10} {t.figures}\n  {'':<10} {outlet_text(t.orifice)}{ctrl}"
            f" -> {t.downstream}{delay}; overflow: {over}"
        )
    controlled = [t.orifice.name for t in network.controlled]
    out.append(f"  controlled outlets: {', '.join(controlled) or 'none'}")
    out.append(f"  receiving waters: {', '.join(d.receiving_waters) or 'none'}")
    out.append(f"  WWTP (TO CHECK): {d.wwtp} ({d.wwtp_why})")
    gauges = ", ".join(f"{g}<-{s}" for g, s in d.gauge_series.items())
    out.append(f"  gauges: {gauges or 'none (the model has no rain gauge)'}")
    out.append(f"  inflows: {', '.join(f'{f.name}->{f.tank}' for f in d.inflows) or 'none'}")
    for fl in network.limits:
        out.append(f"  limit: link {fl.link} <= {fl.max_flow:g} m3/s ({', '.join(fl.tanks)})")
    for lim in d.limits:
        if lim.refused is not None:
            out.append(f"  not a limit: link {lim.link} ({lim.refused})")
        elif lim.max_flow <= 0:
            out.append(f"  limit to fill in: link {lim.link} ({lim.why})")
    return "\n".join(out)
