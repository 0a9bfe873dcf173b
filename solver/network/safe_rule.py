"""The safe rule: the settings in force when no valid plan is (the operations loop's fallback,
the MPC's when a solve fails, what a gateway applies on its own), and the flows it passes.

A description names it in ``[safe_rule]`` (``SafeRuleSpec`` of the description schema):

* ``rule = "computed"``: for each flow limit, the largest common opening ``s`` of the
  controlled outlets whose path crosses its link such that the sum of their outflows with
  every tank full stays within ``max_flow`` (bisection on ``s``; each outlet's flow is the
  internal model's outlet curve at ``s``, its largest value over depths up to the tank's
  maximum, so a curve that is not monotone in the depth is covered too); an outlet under
  several limits takes the smallest of their openings, an outlet under none opens fully.
  Every limit then holds: each of its outlets is at most at the limit's own opening. The
  settings are rounded down to 1e-4;
* ``rule = "settings"``: fixed settings, one per controlled outlet;
* ``rule = "static"`` (fully open) or ``"bc"`` (the base case's settings).

Without ``[safe_rule]``: the base case if the network has one and it holds every limit with
every tank full, else ``computed`` if the network has limits, else fully open; so the default
never breaks a limit. A rule named explicitly may (a warning of ``network check`` says so, with
the numbers). As for the MPC's limits, routing through the pipes and run-off joining below the
tanks are not counted: the flows are the outlets' sums.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from solver.network.description.schema import Loc, Problem, SafeRuleSpec, Severity, line_of
from solver.network.types import FlowLimit, LimitFlow, SafeRule, Tank

_DEPTHS = 65  # points of the depth grid a full-tank flow is the maximum over
_SCALE = 10_000  # settings are rounded down to 1 / _SCALE


def full_tank_flow(tank: Tank, setting: float) -> float:
    """The tank's outflow (m3/s) at ``setting``, at most over every depth up to full."""
    depths = np.linspace(0.0, tank.max_depth, _DEPTHS)
    return max(tank.orifice.flow(setting, float(d)) for d in depths)


def limit_flows(
    tanks: Sequence[Tank], limits: Sequence[FlowLimit], settings: dict[str, float]
) -> tuple[LimitFlow, ...]:
    """Per limit, the sum of the outflows through its link at ``settings`` with every tank
    full."""
    by_name = {t.name: t for t in tanks}
    out = []
    for lim in limits:
        flow = sum(
            full_tank_flow(by_name[n], settings.get(by_name[n].orifice.name, 1.0))
            for n in lim.tanks
        )
        out.append(LimitFlow(lim.link, lim.max_flow, flow))
    return tuple(out)


def _common_opening(tanks: Sequence[Tank], max_flow: float) -> float:
    """The largest ``s`` in [0, 1] with ``sum of full_tank_flow(t, s) <= max_flow``."""

    def total(s: float) -> float:
        return sum(full_tank_flow(t, s) for t in tanks)

    if total(1.0) <= max_flow:
        return 1.0
    lo, hi = 0.0, 1.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if total(mid) <= max_flow:
            lo = mid
        else:
            hi = mid
    return math.floor(lo * _SCALE) / _SCALE


def computed_settings(tanks: Sequence[Tank], limits: Sequence[FlowLimit]) -> dict[str, float]:
    """Per controlled outlet, the smallest of the common openings of the limits it is under
    (fully open under none)."""
    by_name = {t.name: t for t in tanks}
    settings = {t.orifice.name: 1.0 for t in tanks if t.controlled}
    for lim in limits:
        under = [by_name[n] for n in lim.tanks]
        s = _common_opening(under, lim.max_flow)
        for t in under:
            settings[t.orifice.name] = min(settings[t.orifice.name], s)
    return settings


def safe_rule(
    spec: SafeRuleSpec | None,
    tanks: Sequence[Tank],
    limits: Sequence[FlowLimit],
    bc: dict[str, float] | None,
) -> SafeRule:
    """The safe rule of a network from its ``[safe_rule]`` (None: the default, above)."""
    controlled = [t for t in tanks if t.controlled]
    open_ = {t.orifice.name: 1.0 for t in controlled}
    all_open = limit_flows(tanks, limits, open_)

    def make(kind: str, settings: dict[str, float], chosen: bool, note: str = "") -> SafeRule:
        flows = limit_flows(tanks, limits, settings)
        return SafeRule(kind, dict(settings), chosen, flows, all_open, note)

    if spec is None:
        note = ""
        if bc is not None:
            rule = make("bc", open_ | bc, False)
            if not rule.breaks:
                return rule
            note = "; ".join(
                f"the base case passes {f.flow:.3f} m3/s through link {f.link} with every tank "
                f"full, above its limit of {f.max_flow:g} m3/s"
                for f in rule.breaks
            )
            note += ": the safe rule is computed instead"
        if limits:
            return make("computed", computed_settings(tanks, limits), False, note)
        return make("static", open_, False)
    if spec.rule == "computed":
        return make("computed", computed_settings(tanks, limits), True)
    if spec.rule == "settings":
        return make("settings", open_ | dict(spec.settings or {}), True)
    if spec.rule == "bc":
        return make("bc", open_ | dict(bc or {}), True)
    return make("static", open_, True)


def safe_rule_problems(
    rule: SafeRule, limits: Sequence[FlowLimit], lines: dict[Loc, int]
) -> list[Problem]:
    """The warnings of ``network check`` on the safe rule: without ``[safe_rule]``, each limit
    that the outlets break fully open with every tank full (the default then holds it, but the
    description should say so); each limit that the rule in force breaks; a base case that the
    default set aside because it breaks one. A ``[safe_rule]`` that holds every limit is a
    decision made: no warning (the summary shows the numbers)."""
    out: list[Problem] = []
    for i, (lim, f) in enumerate(zip(limits, rule.all_open, strict=True)):
        loc: Loc = ("limits", i, "max_flow")
        if not f.holds and not rule.chosen:
            out.append(
                Problem(
                    f"limits[{i}].max_flow",
                    line_of(lines, loc),
                    f"fully open, the outlets of {', '.join(lim.tanks)} pass {f.flow:.3f} m3/s "
                    f"through link {f.link} with every tank full, above its limit of "
                    f"{f.max_flow:g} m3/s; the safe rule in force: {rule.title}",
                    'a [safe_rule] that holds it (rule = "computed" does)',
                    Severity.WARNING,
                )
            )
    for f in rule.breaks:
        loc = ("safe_rule", "rule") if rule.chosen else ("controllers", "bc")
        out.append(
            Problem(
                ".".join(str(p) for p in loc),
                line_of(lines, loc),
                f"the safe rule ({rule.title}) passes {f.flow:.3f} m3/s through link {f.link} "
                f"with every tank full, above its limit of {f.max_flow:g} m3/s",
                'rule = "computed", or settings within the limit',
                Severity.WARNING,
            )
        )
    if rule.note:
        loc = ("controllers", "bc")
        out.append(Problem("controllers.bc", line_of(lines, loc), rule.note, "", Severity.WARNING))
    return out
