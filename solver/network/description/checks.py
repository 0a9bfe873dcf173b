"""``check``: every problem of a description with its key path and line, without building it.

:func:`check` reports:

* TOML syntax errors (with the parser's line);
* schema errors (:mod:`solver.network.description.schema`): a missing key, a wrong type, a value
  out of range, an unknown key, each with its TOML key path (``tanks[2].orifice``), the line of
  that key in the file (or of the table it is missing from) and what is allowed;
* consistency errors: duplicated names, a receiving water that is not declared, rule-based
  settings for outlets that are not controlled, figure tanks that are not tanks, a
  ``[safe_rule]`` that names an unknown rule, a controller that is no fixed-setting rule, or
  settings for outlets that are not controlled;
* model errors: a name that must exist in the .inp (storage nodes, outlets, outfalls, gauges,
  links, subcatchments, junctions) and does not, or an outlet that does not drain the tank, an
  unknown default event;
* warnings: ``# TODO:`` comments left from ``network init``, an event pattern matching nothing.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from solver.network.description.model_checks import ModelChecker, resolve_inp
from solver.network.description.schema import (
    DEFAULT_RECEIVING,
    SAFE_RULES,
    ControllersSpec,
    CSOSpec,
    FiguresSpec,
    InflowSpec,
    LimitSpec,
    Loc,
    NetworkDescription,
    Problem,
    SafeRuleSpec,
    Severity,
    TankSpec,
    key_lines,
    line_of,
    path_text,
    schema_problems,
)
from solver.swmm import InpParseError, read_inp


@dataclass
class Parts:
    """The parts of a description that are valid on their own (None where an item is not), so
    that consistency and model checks run even when the schema check found problems."""

    inp: str | None
    wwtp_outfall: str | None
    gauges: list[str | None]
    event_series: str | None
    receiving_waters: dict[str, float] | None
    tanks: list[TankSpec | None]
    inflows: list[InflowSpec | None]
    csos: list[CSOSpec | None]
    limits: list[LimitSpec | None]
    controllers: ControllersSpec | None
    safe_rule: SafeRuleSpec | None
    figures: FiguresSpec | None
    default_event: str | None
    raw: dict[str, Any]

    def raw_text(self, key: str, i: int, field: str) -> str | None:
        """``raw[key][i][field]`` if it is a string (for items that failed validation)."""
        items = self.raw.get(key)
        item = items[i] if isinstance(items, list) and i < len(items) else None
        value = item.get(field) if isinstance(item, dict) else None
        return value if isinstance(value, str) else None

    def names(self, key: str) -> list[str]:
        items = self.raw.get(key)
        n = len(items) if isinstance(items, list) else 0
        return [x for i in range(n) if (x := self.raw_text(key, i, "name"))]

    @classmethod
    def of(cls, raw: dict[str, Any]) -> Parts:
        def text(key: str) -> str | None:
            v = raw.get(key)
            return v if isinstance(v, str) and v else None

        def items(key: str, model: type[BaseModel]) -> list[Any]:
            value = raw.get(key, [])
            out: list[Any] = []
            for item in value if isinstance(value, list) else []:
                try:
                    out.append(model.model_validate(item))
                except ValidationError:
                    out.append(None)
            return out

        def table(key: str, model: type[BaseModel]) -> Any:
            try:
                return model.model_validate(raw.get(key, {}))
            except ValidationError:
                return None

        gauges = raw.get("gauges", [])
        rw = raw.get("receiving_waters")
        de = raw.get("default_event")
        return cls(
            inp=text("inp"),
            wwtp_outfall=text("wwtp_outfall"),
            gauges=[g if isinstance(g, str) else None for g in gauges]
            if isinstance(gauges, list)
            else [],
            event_series=text("event_series"),
            receiving_waters=rw if isinstance(rw, dict) else None,
            tanks=items("tanks", TankSpec),
            inflows=items("inflows", InflowSpec),
            csos=items("csos", CSOSpec),
            limits=items("limits", LimitSpec),
            controllers=table("controllers", ControllersSpec),
            safe_rule=table("safe_rule", SafeRuleSpec) if "safe_rule" in raw else None,
            figures=table("figures", FiguresSpec) if "figures" in raw else None,
            default_event=de if isinstance(de, str) and de else None,
            raw=raw,
        )


def _consistency(d: Parts, lines: dict[Loc, int]) -> list[Problem]:
    out = []

    def dup(items: list[str | None], key: str, field: str) -> None:
        seen: set[str] = set()
        for i, n in enumerate(items):
            if n is None:
                continue
            if n in seen:
                loc: Loc = (key, i, field)
                out.append(
                    Problem(
                        path_text(loc),
                        line_of(lines, loc),
                        f"duplicate {n!r}",
                        "names unique within the list",
                    )
                )
            seen.add(n)

    dup([t.name if t else None for t in d.tanks], "tanks", "name")
    dup([f.name if f else None for f in d.inflows], "inflows", "name")
    dup([t.orifice if t else None for t in d.tanks], "tanks", "orifice")
    allowed = list(d.receiving_waters) if d.receiving_waters is not None else DEFAULT_RECEIVING
    receivers: list[tuple[str, int, str]] = [
        (key, i, r)
        for key, n in (("tanks", len(d.tanks)), ("csos", len(d.csos)))
        for i in range(n)
        if (r := d.raw_text(key, i, "receiving")) is not None
    ]
    for key, i, receiving in receivers:
        if receiving not in allowed:
            loc: Loc = (key, i, "receiving")
            out.append(
                Problem(
                    path_text(loc),
                    line_of(lines, loc),
                    f"receiving water {receiving!r} is not declared",
                    ", ".join(allowed)
                    + (
                        ""
                        if d.receiving_waters is not None
                        else " (or declare them in [receiving_waters])"
                    ),
                )
            )
    for i, t in enumerate(d.tanks):
        if t and t.controlled and t.orifice is None:
            loc = ("tanks", i, "controlled")
            out.append(
                Problem(
                    path_text(loc),
                    line_of(lines, loc),
                    "a controlled tank needs its outlet in `orifice`",
                    "controlled = false, or an orifice",
                )
            )
    for i, f in enumerate(d.inflows):
        if f and not f.links and not f.subcatchments:
            loc = ("inflows", i)
            out.append(
                Problem(
                    path_text(loc),
                    line_of(lines, loc),
                    "measures nothing",
                    "non-empty links or subcatchments",
                )
            )
    out += _rule_problems(d, lines) + _safe_rule_problems(d, lines) + _figure_problems(d, lines)
    return out


def _rule_problems(d: Parts, lines: dict[Loc, int]) -> list[Problem]:
    """The rule-based settings name exactly the outlets of the controlled tanks."""
    out: list[Problem] = []
    c = d.controllers
    if c is None or any(t is None for t in d.tanks):
        return out
    outlets = [t.orifice for t in d.tanks if t and t.controlled and t.orifice]

    def cover(loc: Loc, settings: dict[str, float]) -> None:
        for name in settings:
            if name not in outlets:
                where = (*loc, name)
                out.append(
                    Problem(
                        path_text(where),
                        line_of(lines, where),
                        f"{name!r} is not the outlet of a controlled tank",
                        ", ".join(outlets) or "none",
                    )
                )
        missing = [o for o in outlets if o not in settings]
        if missing:
            out.append(
                Problem(
                    path_text(loc),
                    line_of(lines, loc),
                    f"no setting for {', '.join(missing)}",
                    "a setting (0..1) for every controlled outlet",
                )
            )

    if not isinstance(c.bc, str):
        cover(("controllers", "bc", "settings"), c.bc.settings)
    if not isinstance(c.efd, str):
        cover(("controllers", "efd", "throttle"), c.efd.throttle)
        if c.efd.base is not None:
            cover(("controllers", "efd", "base"), c.efd.base)
        elif isinstance(c.bc, str):
            loc: Loc = ("controllers", "efd")
            out.append(
                Problem(
                    path_text(loc),
                    line_of(lines, loc),
                    "equal filling degree needs its base settings",
                    "`base = {...}`, or a [controllers.bc] whose settings it takes",
                )
            )
    return out


#: why a controller that is not a fixed-setting rule cannot be the safe rule
_NOT_SAFE = {
    "efd": "equal filling degree acts on the tanks' levels; the safe rule must hold without "
    "them (a gateway applies it when it cannot reach the service)",
    "mpc": "an optimizer, not a rule: the safe rule is what holds when no plan is available",
    "ccmpc": "an optimizer, not a rule: the safe rule is what holds when no plan is available",
}


def _safe_rule_problems(d: Parts, lines: dict[Loc, int]) -> list[Problem]:
    """``[safe_rule]`` names a known rule, its settings name exactly the controlled outlets."""
    out: list[Problem] = []
    s = d.safe_rule
    if s is None:
        return out
    allowed = ", ".join(SAFE_RULES)

    def add(loc: Loc, msg: str, allowed: str) -> None:
        out.append(Problem(path_text(loc), line_of(lines, loc), msg, allowed))

    if s.rule not in SAFE_RULES:
        why = _NOT_SAFE.get(s.rule)
        msg = f"{s.rule!r} cannot be the safe rule: {why}" if why else f"unknown rule {s.rule!r}"
        add(("safe_rule", "rule"), msg, allowed)
    elif s.rule == "settings" and s.settings is None:
        add(("safe_rule",), 'rule = "settings" needs its `settings`', "settings = {outlet = 0..1}")
    elif s.rule != "settings" and s.settings is not None:
        add(
            ("safe_rule", "settings"),
            f'settings are for rule = "settings", not {s.rule!r}',
            'rule = "settings", or no settings',
        )
    elif s.rule == "bc":
        c = d.controllers
        if c is not None and isinstance(c.bc, str):
            add(
                ("safe_rule", "rule"),
                'the base case is the safe rule, but [controllers.bc] is "none"',
                "a [controllers.bc] table, or another rule: " + allowed,
            )
    if s.rule == "settings" and s.settings is not None and all(t for t in d.tanks):
        outlets = [t.orifice for t in d.tanks if t and t.controlled and t.orifice]
        for name in s.settings:
            if name not in outlets:
                add(
                    ("safe_rule", "settings", name),
                    f"{name!r} is not the outlet of a controlled tank",
                    ", ".join(outlets) or "none",
                )
        missing = [o for o in outlets if o not in s.settings]
        if missing:
            add(
                ("safe_rule", "settings"),
                f"no setting for {', '.join(missing)}",
                "a setting (0..1) for every controlled outlet",
            )
    return out


def _figure_problems(d: Parts, lines: dict[Loc, int]) -> list[Problem]:
    out: list[Problem] = []
    f = d.figures
    if f is None:
        return out
    names = d.names("tanks")
    for i, t in enumerate(f.tanks):
        if t not in names:
            loc: Loc = ("figures", "tanks", i)
            msg = f"{t!r} is not a tank"
            out.append(Problem(path_text(loc), line_of(lines, loc), msg, ", ".join(names)))
    for event, (a, b) in f.windows.items():
        if not 0 <= a < b:
            loc = ("figures", "windows", event)
            out.append(
                Problem(
                    path_text(loc),
                    line_of(lines, loc),
                    f"window [{a:g}, {b:g}] is empty or negative",
                    "[first day, last day] from the start, 0 <= first < last",
                )
            )
    return out


# ----- against the model -----------------------------------------------------------------------


def _todo_warnings(text: str) -> list[Problem]:
    out = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        m = re.search(r"#.*?\b(?:TODO|CANNOT HANDLE):\s*(.*)$", raw)
        if m:
            out.append(
                Problem(
                    "",
                    lineno,
                    f"TODO left from `network init`: {m.group(1)}",
                    severity=Severity.WARNING,
                )
            )
    return out


def check_text(text: str, base: Path, inp_path: Path | None = None) -> list[Problem]:
    """Every problem of a description given as text; ``base`` resolves a relative ``inp``."""
    return checked(text, base, inp_path).problems


@dataclass
class Checked:
    """What :func:`checked` found: the problems, the typed description (None: not valid
    against the schema), the lines of the keys and the parts valid on their own."""

    problems: list[Problem]
    description: NetworkDescription | None = None
    lines: dict[Loc, int] | None = None
    parts: Parts | None = None


def checked(text: str, base: Path, inp_path: Path | None) -> Checked:
    """The problems of :func:`check_text`, with the typed description and the key lines."""
    try:
        raw: dict[str, Any] = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        return Checked(
            [
                Problem(
                    "",
                    int(m.group(1)) if m else None,
                    f"not valid TOML: {exc}",
                    "TOML syntax (https://toml.io)",
                )
            ]
        )
    lines = key_lines(text)
    problems = _todo_warnings(text)
    desc: NetworkDescription | None = None
    try:
        desc = NetworkDescription.model_validate(raw)
    except ValidationError as exc:
        problems += schema_problems(exc, lines)
    d = Parts.of(raw)
    problems += _consistency(d, lines)
    if d.inp is None and inp_path is None:
        return Checked(sorted(problems, key=order), desc, lines, d)
    problems += _model_problems(d, base, inp_path, lines)
    return Checked(sorted(problems, key=order), desc, lines, d)


def _model_problems(
    d: Parts, base: Path, inp_path: Path | None, lines: dict[Loc, int]
) -> list[Problem]:
    """The problems of ``d`` against its SWMM model (or the one reason it cannot be read)."""
    problems: list[Problem] = []
    try:
        inp = inp_path or resolve_inp(d.inp or "", base)
        if not inp.exists():
            raise FileNotFoundError(inp)
        model = read_inp(inp)
    except InpParseError as exc:
        problems.append(
            Problem(
                "inp", line_of(lines, ("inp",)), f"the model: {exc}", "a readable SWMM 5 .inp file"
            )
        )
    except FileNotFoundError as exc:
        problems.append(
            Problem(
                "inp",
                line_of(lines, ("inp",)),
                f"SWMM model not found: {exc.args[0]}",
                '"pystorms:<network>" or a path to a .inp file (relative to this file)',
            )
        )
    except (ValueError, ImportError) as exc:
        problems.append(
            Problem(
                "inp",
                line_of(lines, ("inp",)),
                str(exc),
                '"pystorms:<network>" or a path to a .inp file',
            )
        )
    else:
        problems += ModelChecker(d, model, lines).run()
    return problems


def check(path: str | Path, inp_path: str | Path | None = None) -> list[Problem]:
    """Every problem of the description file at ``path`` (errors and warnings, by line)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        return [Problem("", None, f"cannot read {path}: {exc.strerror}")]
    return check_text(text, path.parent, Path(inp_path) if inp_path else None)


def errors(problems: list[Problem]) -> list[Problem]:
    return [p for p in problems if p.severity is Severity.ERROR]


class InvalidDescription(ValueError):
    """A description with errors; ``problems`` lists them (with their keys and lines)."""

    def __init__(self, source: str, problems: list[Problem]) -> None:
        self.source, self.problems = source, problems
        listing = "".join(f"\n  {p}" for p in problems)
        super().__init__(f"{source}: {len(problems)} problem(s) in the description:{listing}")


def parse(
    text: str, base: Path, inp_path: Path | None = None, source: str = "description"
) -> tuple[NetworkDescription, dict[Loc, int]]:
    """The typed description of ``text`` and the lines of its keys; raises
    :class:`InvalidDescription` with every error of :func:`check_text` (warnings pass)."""
    found = checked(text, base, inp_path)
    problems = errors(found.problems)
    if problems:
        raise InvalidDescription(source, problems)
    if found.description is None or found.lines is None:  # no error, yet not valid
        return NetworkDescription.model_validate(tomllib.loads(text)), key_lines(text)
    return found.description, found.lines


def order(p: Problem) -> tuple[int, str]:
    return (p.line or 0, p.path)
