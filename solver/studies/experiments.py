"""Scenario families (the paper's experiments) and generic grids over :class:`RunParams`.

The paper changes one parameter at a time from the baseline CC-MPC (gamma 0.9, bound p 0.5,
scale a 1.0, offset b 0) and compares against the deterministic MPC with a perfect forecast (the
reference, the first member of every family here). Members per family:

========  =====  =============================================================================
family    count  members (after the reference "MPC": controller mpc, scale 1, offset 0)
========  =====  =============================================================================
gamma     6      CC-MPC gamma 1.0, 0.9, 0.8, 0.7, 0.6
bound     4      CC-MPC p 0.25, 0.5, 0.75
scale     10     MPC and CC-MPC for a 0.8, 0.9, 1.1, 1.2, and CC-MPC a 1.0. The MPC with a 1.0
                 *is* the reference, so it is not run twice: 5 x 2 scenarios = 10 members. The
                 paper's Table 7 prints "MPC 0%" in the middle; here it is the first column.
offset    8      CC-MPC b 0, then MPC and CC-MPC for b 0.005, 0.02, 0.1 (MPC b 0 = reference)
paper     22     the four families share the reference and the baseline CC-MPC (gamma 0.9 = p 0.5
                 = a 1.0 = b 0): 28 members, 22 distinct runs, each run once
========  =====  =============================================================================

Parameters not varied by a family (event, horizon, seed, network, and the baseline gamma, bound,
scale and offset) come from a ``base`` :class:`RunParams`; its defaults are the paper's baseline.
Running them: :mod:`solver.studies.members`.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import Any

from solver.evaluation import controller_label
from solver.plant import RunParams

FAMILY_NAMES: tuple[str, ...] = ("gamma", "bound", "scale", "offset")
ALL_FAMILIES: tuple[str, ...] = (*FAMILY_NAMES, "paper")

GAMMAS: tuple[float, ...] = (1.0, 0.9, 0.8, 0.7, 0.6)
BOUNDS: tuple[float, ...] = (0.25, 0.5, 0.75)
SCALES: tuple[float, ...] = (0.8, 0.9, 1.0, 1.1, 1.2)
OFFSETS: tuple[float, ...] = (0.0, 0.005, 0.02, 0.1)

TITLES = {
    "gamma": "CC-MPC with various probability confidence levels gamma",
    "bound": "CC-MPC with various uncertainty bounds p",
    "scale": "MPC and CC-MPC with scaled forecast bias a (E = a * actual)",
    "offset": "MPC and CC-MPC with offset forecast bias b (E = actual + b, m3/s)",
}


@dataclass(frozen=True)
class Member:
    """One scenario of a family: its column label and the run behind it."""

    label: str
    params: RunParams


@dataclass(frozen=True)
class Family:
    name: str
    title: str
    members: tuple[Member, ...]  # members[0] is the reference

    @property
    def reference(self) -> Member:
        return self.members[0]

    @property
    def params(self) -> list[RunParams]:
        return [m.params for m in self.members]


def _pct(x: float) -> str:
    return f"{round(x * 100.0, 6):g}%"


def reference_params(base: RunParams) -> RunParams:
    """The deterministic MPC with a perfect forecast: scale 1, offset 0."""
    return replace(base, controller="mpc", scale=1.0, offset=0.0)


def _scale_members(ref: RunParams, cc: RunParams) -> list[Member]:
    members = [Member(f"MPC {_pct(0.0)}", ref)]
    for a in SCALES:
        tag = _pct(a - 1.0)
        if a != 1.0:
            members.append(Member(f"MPC {tag}", replace(ref, scale=a)))
        members.append(Member(f"CC-MPC {tag}", replace(cc, scale=a, offset=0.0)))
    return members


def _offset_members(ref: RunParams, cc: RunParams) -> list[Member]:
    members = [Member("MPC", ref)]
    for b in OFFSETS:
        if b != 0.0:
            members.append(Member(f"MPC {b:g}", replace(ref, offset=b)))
        members.append(Member(f"CC-MPC {b:g}", replace(cc, scale=1.0, offset=b)))
    return members


def family(name: str, base: RunParams | None = None) -> Family:
    """One of the paper's experiment families (``gamma``, ``bound``, ``scale``, ``offset``)."""
    base = base if base is not None else RunParams()
    ref = reference_params(base)
    cc = replace(base, controller="ccmpc")
    members: list[Member]
    if name == "gamma":
        members = [Member("MPC", ref)]
        members += [Member(f"CC-MPC {_pct(g)}", replace(cc, gamma=g)) for g in GAMMAS]
    elif name == "bound":
        members = [Member("MPC", ref)]
        members += [Member(f"CC-MPC {_pct(p)}", replace(cc, bound=p)) for p in BOUNDS]
    elif name == "scale":
        members = _scale_members(ref, cc)
    elif name == "offset":
        members = _offset_members(ref, cc)
    else:
        raise ValueError(f"unknown family {name!r}; choose one of {', '.join(ALL_FAMILIES)}")
    return Family(name, TITLES[name], tuple(members))


def families(name: str, base: RunParams | None = None) -> list[Family]:
    """``[family(name)]``, or all four families for ``"paper"``."""
    if name == "paper":
        return [family(n, base) for n in FAMILY_NAMES]
    return [family(name, base)]


def distinct(params: Sequence[RunParams]) -> list[RunParams]:
    """The runs in first-seen order, each identical parameter set once."""
    return list(dict.fromkeys(params))


def grid(base: RunParams, **axes: Sequence[Any]) -> list[RunParams]:
    """The Cartesian product of ``axes`` (RunParams fields) over ``base``; last axis fastest.

    >>> len(grid(RunParams(), controller=["mpc", "ccmpc"], scale=[0.8, 1.0, 1.2]))
    6
    """
    names = {f.name for f in fields(RunParams)}
    for key, values in axes.items():
        if key not in names:
            raise ValueError(f"unknown grid axis {key!r}; RunParams fields: {', '.join(names)}")
        if isinstance(values, str) or not isinstance(values, Sequence):
            raise ValueError(f"grid axis {key!r} must be a list of values, got {values!r}")
        if len(values) == 0:
            raise ValueError(f"grid axis {key!r} is empty")
    keys = list(axes)
    return [
        replace(base, **dict(zip(keys, combo, strict=True)))
        for combo in itertools.product(*(axes[k] for k in keys))
    ]


def describe(params: RunParams, vary: Sequence[str] = ()) -> str:
    """A column label for any run: controller plus the named fields, e.g. ``CC-MPC a=0.8``."""
    short = {"bound": "p", "scale": "a", "offset": "b", "horizon": "N"}
    parts = [controller_label(params.controller)]
    parts += [f"{short.get(k, k)}={getattr(params, k)}" for k in vary if k != "controller"]
    return " ".join(parts)


def grid_family(base: RunParams, name: str = "grid", **axes: Sequence[Any]) -> Family:
    """A user-defined :func:`grid` as a family: the reference MPC first, then the grid members
    labelled by the axes they vary (the reference is not repeated if the grid contains it)."""
    ref = reference_params(base)
    runs = distinct([ref, *grid(base, **axes)])
    members = [Member("MPC (perfect)", ref)]
    members += [Member(describe(p, list(axes)), p) for p in runs[1:]]
    return Family(name, f"Grid over {', '.join(axes) or 'nothing'}", tuple(members))
