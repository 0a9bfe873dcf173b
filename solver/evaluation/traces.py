"""The trace names of a closed-loop run: the one owner of that contract.

A run's traces are equal-length float arrays, one value per control step k (t = k dt). Their
names are stored with every run and read by the dashboard, the paper pipeline and the tests, so
they must not change. Each trace belongs to a :class:`Family` (``V_{tank}``, ``setting_{orifice}``
...); families over the same objects form a :class:`Group`, and a run's traces come in group
order, object by object (``setting_V2, planned_V2, realized_V2, realized_mean_V2, setting_V3,
...``).

:class:`TraceNames` gives the names for one network (``names.volume("T1") == "V_T1"``), every
name a run has (:meth:`TraceNames.all`), the family and unit of a name
(:meth:`TraceNames.family_of`, :meth:`TraceNames.unit`), a JSON-friendly description of every
family (:meth:`TraceNames.catalogue`, served by ``GET /api/v1/network`` and, restricted to the
names a run has, by ``GET /api/v1/runs/{id}``), and builds a run's traces dict from per-family
arrays (:meth:`TraceNames.assemble`).

Units are SI as the solver computes them: ``m3`` (volume), ``m3/s`` (flow), ``s`` (time), ``1``
(dimensionless: a setting, a flag).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from solver.controllers import controllers_where
from solver.network import Network

Over = Literal["tank", "orifice", "structure", "inflow"]

#: The controllers whose runs also carry the one-step-ahead predictions (``pred_*``).
PREDICTING = controllers_where(optimizer=True)


@dataclass(frozen=True)
class Family:
    """Traces of one kind: ``prefix + object name``, or just ``prefix`` when over nothing."""

    key: str  # the family's name in assemble() and the catalogue
    prefix: str  # "V_"; the whole name when the family is over no objects ("time")
    unit: str  # "1": dimensionless
    description: str

    def name(self, item: str | None = None) -> str:
        return self.prefix if item is None else f"{self.prefix}{item}"


@dataclass(frozen=True)
class Group:
    """Families over the same objects (``None``: one trace each), and whether every run has
    them or only the runs of the :data:`PREDICTING` controllers."""

    over: Over | None
    families: tuple[Family, ...]
    predicting_only: bool = False


TIME = Family("time", "time", "s", "start of step k: k dt seconds after the simulation start")
VOLUME = Family(
    "volume", "V_", "m3", "tank volume at the start of step k (what the controller saw)"
)
SETTING = Family(
    "setting", "setting_", "1", "orifice setting applied over step k (0 closed, 1 fully open)"
)
PLANNED = Family(
    "planned",
    "planned_",
    "m3/s",
    "orifice outflow the controller planned for step k (NaN: no plan)",
)
REALIZED = Family("realized", "realized_", "m3/s", "orifice flow SWMM reports at the end of step k")
REALIZED_MEAN = Family(
    "realized_mean",
    "realized_mean_",
    "m3/s",
    "mean orifice flow over step "
    "k from the tank balance (NaN where the orifice is not the tank's only "
    "outlet)",
)
CSO = Family("cso", "cso_", "m3/s", "mean overflow (flooding) rate of the structure over step k")
W_MEAN = Family(
    "w_mean",
    "w_mean_",
    "m3/s",
    "forecast mean inflow of step k given to the controller (0 for rule-based controllers)",
)
W_STD = Family(
    "w_std",
    "w_std_",
    "m3/s",
    "forecast standard deviation of the inflow of step k (0 for rule-based controllers)",
)
W_ACTUAL = Family(
    "w_actual",
    "w_actual_",
    "m3/s",
    "actual mean inflow of step k (the perfect forecast; NaN when none was given)",
)
SOLVE_TIME = Family("solve_time", "solve_time", "s", "time spent in the optimizer at step k")
SOLVED = Family("solved", "solved", "1", "1 where an optimization ran at step k")
FALLBACK = Family(
    "fallback",
    "fallback",
    "1",
    "1 where the controller fell back (e.g. to the base case) at step k",
)
PRED_VOLUME = Family(
    "pred_volume",
    "pred_V_",
    "m3",
    "volume the MPC expected at the end of step k (one step ahead; NaN when it did not solve)",
)
PRED_UPPER = Family(
    "pred_upper",
    "pred_upper_",
    "m3",
    "upper bound of that prediction the "
    "chance constraints were set on (CC-MPC; equals pred_V for MPC)",
)
PRED_CSO = Family(
    "pred_cso", "pred_cso_", "m3/s", "overflow of the tank the MPC planned for step k"
)

#: A run's traces, in this order.
GROUPS: tuple[Group, ...] = (
    Group(None, (TIME,)),
    Group("tank", (VOLUME,)),
    Group("orifice", (SETTING, PLANNED, REALIZED, REALIZED_MEAN)),
    Group("structure", (CSO,)),
    Group("inflow", (W_MEAN, W_STD, W_ACTUAL)),
    Group(None, (SOLVE_TIME, SOLVED, FALLBACK)),
    Group("tank", (PRED_VOLUME, PRED_UPPER, PRED_CSO), predicting_only=True),
)
FAMILIES: dict[str, Family] = {f.key: f for g in GROUPS for f in g.families}
_GROUP_OF = {f.key: g for g in GROUPS for f in g.families}


class TraceNames:
    """The trace names of runs on ``network``."""

    def __init__(self, network: Network) -> None:
        self.items: dict[Over, tuple[str, ...]] = {
            "tank": tuple(t.name for t in network.tanks),
            "orifice": tuple(t.orifice.name for t in network.controlled),
            "structure": tuple(label for _, label, _ in network.structures()),
            "inflow": tuple(w.name for w in network.inflows),
        }
        self._family_of = {name: key for name, key, _ in self._layout(predictions=True)}

    # --- single names (static: a name needs no network)

    @staticmethod
    def volume(tank: str) -> str:
        return VOLUME.name(tank)

    @staticmethod
    def setting(orifice: str) -> str:
        return SETTING.name(orifice)

    @staticmethod
    def planned(orifice: str) -> str:
        return PLANNED.name(orifice)

    @staticmethod
    def realized(orifice: str) -> str:
        return REALIZED.name(orifice)

    @staticmethod
    def realized_mean(orifice: str) -> str:
        return REALIZED_MEAN.name(orifice)

    @staticmethod
    def cso(label: str) -> str:
        return CSO.name(label)

    @staticmethod
    def w_mean(inflow: str) -> str:
        return W_MEAN.name(inflow)

    @staticmethod
    def w_std(inflow: str) -> str:
        return W_STD.name(inflow)

    @staticmethod
    def w_actual(inflow: str) -> str:
        return W_ACTUAL.name(inflow)

    @staticmethod
    def pred_volume(tank: str) -> str:
        return PRED_VOLUME.name(tank)

    @staticmethod
    def pred_upper(tank: str) -> str:
        return PRED_UPPER.name(tank)

    @staticmethod
    def pred_cso(tank: str) -> str:
        return PRED_CSO.name(tank)

    # --- all of them

    def family(self, key: str) -> list[str]:
        """Every name of family ``key`` (``"volume"`` -> ``["V_T1", ..., "V_T6"]``)."""
        fam, over = FAMILIES[key], _GROUP_OF[key].over
        return [fam.name()] if over is None else [fam.name(i) for i in self.items[over]]

    def all(self, predictions: bool = True) -> list[str]:
        """Every trace name of a run, in its order; ``predictions``: a run of one of the
        :data:`PREDICTING` controllers."""
        return [name for name, _, _ in self._layout(predictions)]

    def family_of(self, name: str) -> Family | None:
        """The family of trace ``name`` (None: not a name of a run on this network). Exact: a
        prefix test would take ``realized_mean_V2`` for a ``realized_`` trace."""
        key = self._family_of.get(name)
        return None if key is None else FAMILIES[key]

    def unit(self, name: str) -> str | None:
        """The unit of trace ``name`` (``"V_T1"`` -> ``"m3"``); None: not a name of a run on
        this network."""
        fam = self.family_of(name)
        return None if fam is None else fam.unit

    def catalogue(self, have: Iterable[str] | None = None) -> list[dict[str, Any]]:
        """Every family as JSON-friendly data: key, pattern, object kind, names, the name of
        each object (``by_object``, None for a family over no objects), unit, what it is, and
        the controllers whose runs alone have it (None: every run).

        ``have``: only these names (a stored run's): families with none of them are left out
        and the others list only the names in ``have``."""
        keep = None if have is None else set(have)
        out: list[dict[str, Any]] = []
        for g in GROUPS:
            for fam in g.families:
                if g.over is None:
                    pairs: list[tuple[str | None, str]] = [(None, fam.name())]
                else:
                    pairs = [(item, fam.name(item)) for item in self.items[g.over]]
                if keep is not None:
                    pairs = [(item, name) for item, name in pairs if name in keep]
                    if not pairs:
                        continue
                out.append(
                    {
                        "family": fam.key,
                        "pattern": fam.prefix if g.over is None else f"{fam.prefix}{{{g.over}}}",
                        "over": g.over,
                        "names": [name for _, name in pairs],
                        "by_object": None
                        if g.over is None
                        else {item: name for item, name in pairs if item is not None},
                        "unit": fam.unit,
                        "description": fam.description,
                        "controllers": list(PREDICTING) if g.predicting_only else None,
                    }
                )
        return out

    def assemble(
        self, series: Mapping[str, np.ndarray], predictions: bool
    ) -> dict[str, np.ndarray]:
        """A run's traces from per-family arrays: ``series[key]`` has one row per step, and a
        column per object (in the network's order) for families over objects. Each trace is
        a copy of its column; the order is the one of :meth:`all`."""
        out: dict[str, np.ndarray] = {}
        for name, key, col in self._layout(predictions):
            values = series[key]
            out[name] = values.copy() if col is None else values[:, col].copy()
        return out

    def _layout(self, predictions: bool) -> list[tuple[str, str, int | None]]:
        """(name, family key, column or None) of every trace, in order."""
        layout: list[tuple[str, str, int | None]] = []
        for g in GROUPS:
            if g.predicting_only and not predictions:
                continue
            if g.over is None:
                layout += [(f.name(), f.key, None) for f in g.families]
                continue
            for j, item in enumerate(self.items[g.over]):
                layout += [(f.name(item), f.key, j) for f in g.families]
        return layout
