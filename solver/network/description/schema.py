"""The network description's typed schema, where its keys are in the text, and schema problems.

One schema for the whole project: :class:`NetworkDescription` is what ``network check`` validates
and what :func:`solver.network.load_network` builds the network from.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import StrEnum
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictInt, ValidationError
from pydantic_core import ErrorDetails

DEFAULT_RECEIVING = ("river", "creek")  # without [receiving_waters]: Astlingen's two, weight 1
MODEL_EVENT = "model"  # the model's own simulation period, always an event


class Severity(StrEnum):
    ERROR = "error"
    WARNING = "warning"


@dataclass(frozen=True)
class Problem:
    """One problem of a description: where (key path and line), what, and what is allowed."""

    path: str  # TOML key path, e.g. "tanks[2].orifice"; "" for the whole file
    line: int | None
    message: str
    allowed: str = ""
    severity: Severity = Severity.ERROR

    def __str__(self) -> str:
        where = f"line {self.line}: " if self.line else ""
        key = f"{self.path}: " if self.path else ""
        allowed = f" (allowed: {self.allowed})" if self.allowed else ""
        return f"{self.severity.value}: {where}{key}{self.message}{allowed}"


# ----- the schema -----------------------------------------------------------------------------

_STRICT = ConfigDict(extra="forbid", strict=True)
Name = Field(min_length=1)
Setting = Annotated[float, Field(ge=0, le=1)]
NONE = Literal["none"]


class WeightsSpec(BaseModel):
    model_config = _STRICT
    river_creek_flow: float  # per m3/s of overflow (times the receiving water's weight), per step
    wwtp_flow: float
    roughness: float = Field(ge=0)
    slack: float = Field(ge=0)


class TankSpec(BaseModel):
    model_config = _STRICT
    name: str = Name
    orifice: str | None = Field(default=None, min_length=1)  # the outlet link (any structure)
    controlled: StrictBool
    receiving: str = Name
    overflow_weight: float = Field(ge=0)
    delay: StrictInt = Field(default=0, ge=0)
    # the internal model's volume-flow coefficient (1/s), identified against SWMM
    # (solver/studies/identify.py); absent: the outlet's max outflow / max volume
    model_beta: float | None = Field(default=None, gt=0)
    # the internal model's one-step error (m3 per step, a standard deviation) identified against
    # SWMM (python -m solver.studies.calibration); CC-MPC widens the tank's upper chance
    # constraints by
    # it (MPCSettings.model_error "identified"); absent: none
    model_error: float | None = Field(default=None, ge=0)
    # the cost of this tank's chance-constraint slacks (per m3; absent: [weights] slack), e.g.
    # higher for a tank spilling to a sensitive water
    slack_weight: float | None = Field(default=None, ge=0)


class InflowSpec(BaseModel):
    model_config = _STRICT
    name: str = Name
    links: list[str] = Field(default_factory=list)
    subcatchments: list[str] = Field(default_factory=list)
    delay: StrictInt = Field(default=0, ge=0)


class CSOSpec(BaseModel):
    model_config = _STRICT
    name: str = Name
    label: str | None = None
    receiving: str = Name


class LimitSpec(BaseModel):
    model_config = _STRICT
    link: str = Name
    max_flow: float = Field(gt=0)


class BCSpec(BaseModel):
    """The base case: fixed settings of the controlled outlets."""

    model_config = _STRICT
    settings: dict[str, Setting] = Field(min_length=1)


class EFDSpec(BaseModel):
    """Equal filling degree: above ``trigger_depth`` (m) in any controlled tank, the fullest
    tank's outlet opens fully and the emptiest one's is set to ``throttle``; else ``base``
    (default: the base case's settings)."""

    model_config = _STRICT
    throttle: dict[str, Setting] = Field(min_length=1)
    trigger_depth: float = Field(gt=0)
    base: dict[str, Setting] | None = None


class ControllersSpec(BaseModel):
    """The rule-based baselines of this network; "none": that controller is unavailable."""

    model_config = _STRICT
    bc: BCSpec | NONE = "none"
    efd: EFDSpec | NONE = "none"


#: what ``[safe_rule] rule`` may name besides "computed" and "settings": the rule-based
#: controllers whose settings do not depend on the tanks' levels (solver.controllers.rules), so
#: that a gateway can apply the rule on its own when it cannot reach the service
SAFE_RULE_CONTROLLERS = ("static", "bc")
SAFE_RULES = ("computed", "settings", *SAFE_RULE_CONTROLLERS)


class SafeRuleSpec(BaseModel):
    """The settings in force when no valid plan is: ``rule = "computed"`` (the largest
    openings that hold every flow limit with every tank full, computed from the outlets'
    curves), ``"settings"`` (the table's ``settings``, one per controlled outlet), or a
    rule-based controller with fixed settings (:data:`SAFE_RULE_CONTROLLERS`)."""

    model_config = _STRICT
    rule: str = Name
    settings: dict[str, Setting] | None = None


class FiguresSpec(BaseModel):
    """The tank-volume figures: which tanks, and per event the days shown (default: all)."""

    model_config = _STRICT
    tanks: list[str] = Field(min_length=1)
    windows: dict[str, Annotated[list[float], Field(min_length=2, max_length=2)]] = Field(
        default_factory=dict
    )


class NetworkDescription(BaseModel):
    """The whole file. Floats accept TOML integers (``dt = 300``), as in strict JSON mode."""

    model_config = _STRICT
    name: str = Field(pattern=r"^[A-Za-z0-9_.-]+$")
    inp: str = Name
    dt: float = Field(gt=0)
    wwtp_outfall: str = Name
    gauges: list[str]  # may be empty: a model without rain gauges (constant inflows)
    event_series: str | None = Field(default=None, pattern=r"\{event\}")
    # default: "model" without event_series, else the earliest of the events it names
    default_event: str | None = Field(default=None, min_length=1)
    weights: WeightsSpec
    receiving_waters: dict[str, Annotated[float, Field(ge=0)]] | None = None
    tanks: list[TankSpec] = Field(min_length=1)
    inflows: list[InflowSpec] = Field(default_factory=list)
    csos: list[CSOSpec] = Field(default_factory=list)
    limits: list[LimitSpec] = Field(default_factory=list)
    controllers: ControllersSpec = Field(default_factory=ControllersSpec)
    # absent: the base case if it holds every limit with every tank full, else computed where
    # the network has limits, else fully open (solver.network.safe_rule)
    safe_rule: SafeRuleSpec | None = None
    figures: FiguresSpec | None = None
    # the units the report tables, the API's unit fields and the dashboard show ("us": ft,
    # ft3, cfs); what is computed and stored is SI either way
    display_units: Literal["si", "us"] = "si"

    def receiving(self) -> dict[str, float]:
        """The receiving waters and their weights, in the file's order."""
        if self.receiving_waters is None:
            return dict.fromkeys(DEFAULT_RECEIVING, 1.0)
        return dict(self.receiving_waters)


_SPECS = {
    m.__name__
    for m in (WeightsSpec, TankSpec, InflowSpec, CSOSpec, LimitSpec, BCSpec, EFDSpec)
    + (ControllersSpec, SafeRuleSpec, FiguresSpec)
}

# ----- where keys are in the text -------------------------------------------------------------

_HEADER = re.compile(r"^\s*(\[\[?)\s*([A-Za-z0-9_.\"' -]+?)\s*\]\]?\s*(#.*)?$")
_KEY = re.compile(
    r"^\s*((?:[A-Za-z0-9_-]+|\"[^\"]*\"|'[^']*')(?:\s*\.\s*(?:[A-Za-z0-9_-]+|\"[^\"]*\"|'[^']*'))*)\s*="
)
Loc = tuple[str | int, ...]


def _split_key(key: str) -> list[str]:
    parts = re.findall(r"\"[^\"]*\"|'[^']*'|[A-Za-z0-9_-]+", key)
    return [p[1:-1] if p[:1] in "\"'" else p for p in parts]


def key_lines(text: str) -> dict[Loc, int]:
    """``{key path: line}`` for every table header and key of a TOML text (1-based lines)."""
    lines: dict[Loc, int] = {}
    table: Loc = ()
    counts: dict[Loc, int] = {}
    for lineno, raw in enumerate(text.splitlines(), start=1):
        h = _HEADER.match(raw)
        if h:
            name = tuple(_split_key(h.group(2)))
            if h.group(1) == "[[":
                counts[name] = counts.get(name, -1) + 1
                table = (*name, counts[name])
            else:
                table = name
            lines.setdefault(table, lineno)
            continue
        k = _KEY.match(raw)
        if k:
            lines.setdefault((*table, *_split_key(k.group(1))), lineno)
    return lines


def line_of(lines: dict[Loc, int], loc: Loc) -> int | None:
    """The line of ``loc``, or of its nearest enclosing key or table that is in the file."""
    for n in range(len(loc), 0, -1):
        if loc[:n] in lines:
            return lines[loc[:n]]
    return None


def path_text(loc: Loc) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


# ----- schema errors ---------------------------------------------------------------------------

_ALLOWED = {
    "missing": "a value for this required key",
    "bool_type": "true or false",
    "int_type": "an integer",
    "float_type": "a number",
    "string_type": "a string",
    "list_type": "an array",
    "dict_type": "a table",
    "model_type": "a table",
    "literal_error": '"none"',
}


def _fields_at(loc: Loc) -> list[str]:
    model: type[BaseModel] | None = NetworkDescription
    for part in loc:
        if model is None or isinstance(part, int):
            continue
        field = model.model_fields.get(part)
        if field is None:
            return []
        ann = field.annotation
        args = getattr(ann, "__args__", ())
        model = next(
            (a for a in (ann, *args) if isinstance(a, type) and issubclass(a, BaseModel)), None
        )
    return list(model.model_fields) if model else []


def _branch(part: str | int) -> bool:
    """A pydantic union-branch marker in a location (``BCSpec``, ``literal['none']``)."""
    return isinstance(part, str) and (part in _SPECS or part.startswith("literal["))


def _clean_loc(loc: Loc) -> Loc:
    """Drop pydantic's union-branch markers (``bc.BCSpec.settings`` -> ``bc.settings``)."""
    return tuple(p for p in loc if not _branch(p))


def _noise(err: ErrorDetails) -> bool:
    """The error of the union branch that does not apply (a table given: not "none")."""
    raw = tuple(err["loc"])
    if err["type"] == "literal_error":
        return isinstance(err.get("input"), dict)
    return bool(raw) and _branch(raw[-1]) and err["type"] in ("model_type", "dict_type")


def schema_problems(exc: ValidationError, lines: dict[Loc, int]) -> list[Problem]:
    """The problems of a failed :class:`NetworkDescription` validation, with paths and lines."""
    out: list[Problem] = []
    seen: set[tuple[str, str]] = set()
    for err in exc.errors():
        if _noise(err):
            continue
        loc = _clean_loc(tuple(err["loc"]))
        kind, ctx = err["type"], err.get("ctx", {})
        if kind == "extra_forbidden":
            allowed = ", ".join(_fields_at(loc[:-1]))
            msg = "unknown key"
        elif "ge" in ctx or "gt" in ctx or "le" in ctx:
            bounds = [f">= {ctx['ge']}" if "ge" in ctx else ""]
            bounds += [f"> {ctx['gt']}" if "gt" in ctx else ""]
            bounds += [f"<= {ctx['le']}" if "le" in ctx else ""]
            allowed = " and ".join(b for b in bounds if b)
            msg = err["msg"]
        elif "pattern" in ctx:
            allowed = f"text matching {ctx['pattern']}"
            msg = "does not match the required form"
        elif "min_length" in ctx or "max_length" in ctx:
            n = ctx.get("min_length", ctx.get("max_length"))
            allowed = f"{n} item(s) or character(s)" + ("" if "max_length" in ctx else " at least")
            msg = "wrong length"
        else:
            allowed = _ALLOWED.get(kind, "")
            msg = err["msg"] if kind != "missing" else "required key missing"
        if kind == "literal_error" and loc == ("display_units",):
            allowed, msg = '"si" or "us"', "unknown display units"
        elif kind == "literal_error":  # "none" or a table: say both
            allowed, msg = '"none" or a table', 'neither "none" nor a table'
        if kind != "missing" and "input" in err and not isinstance(err["input"], dict | list):
            msg += f", got {err['input']!r}"
        key = (path_text(loc), msg)
        if key in seen:
            continue
        seen.add(key)
        out.append(Problem(path_text(loc), line_of(lines, loc), msg, allowed))
    return out
