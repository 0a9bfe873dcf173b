"""The parameters of one closed-loop experiment: their defaults, their bounds, their validation.

:class:`RunParams` is the one owner of the run parameters. Each bounded number carries its bounds
as pydantic ``Field`` metadata on its type (:data:`Gamma`, :data:`Bound`, ...), with the words
of its message beside them (:class:`Must`), so a pydantic model can reuse the very same types
(``gamma: Gamma = 0.9``) and show the bounds in its schema.
:meth:`RunParams.validate` checks the names against the network and the registries, then every
bounded field with a strict pydantic ``TypeAdapter`` (no coercion: ``2.0`` is no horizon), and
raises :class:`ParamError` naming the first field in error. Its message starts with the field's
name (``"gamma must be in (0, 1], got 2.0"``), as the callers that map it to an option expect.

:func:`forecast_for` is the forecast a run's controller steers by, given its parameters.
"""

from __future__ import annotations

import functools
import typing
from dataclasses import asdict, dataclass, fields, replace
from typing import Annotated, Any

import numpy as np
from pydantic import Field, TypeAdapter, ValidationError

from solver.controllers import CONTROLLERS, unavailable
from solver.forecast import InflowForecast, synthetic
from solver.network import Network
from solver.qp import OUTFLOW_LIMITS


@dataclass(frozen=True)
class Must:
    """The words of a field's validation message: ``"<field> must be <text>, got <value>"``.

    Kept beside the bounds it states (tests/solver/test_params.py checks that it names them).
    """

    text: str


Gamma = Annotated[
    float,
    Field(gt=0.0, le=1.0, description="confidence level of the chance constraints"),
    Must("in (0, 1]"),
]
Bound = Annotated[
    float,
    Field(ge=0.0, le=10.0, description="uncertainty bound p: sigma = p * actual / 3"),
    Must("a finite number >= 0 and <= 10"),
]
Scale = Annotated[
    float,
    Field(ge=0.0, le=10.0, description="scaled bias a: E = a * actual"),
    Must("a finite number >= 0 and <= 10"),
]
Offset = Annotated[
    float,
    Field(ge=-10.0, le=10.0, description="offset bias b (m3/s): E = actual + b"),
    Must("a finite number >= -10 and <= 10"),
]
Horizon = Annotated[
    int,
    Field(ge=1, le=288, description="MPC prediction horizon, steps"),
    Must("an integer >= 1 and <= 288"),
]
Seed = Annotated[
    int | None,
    Field(ge=0, description="draw the forecast expectation from the truncated normal"),
    Must("an integer >= 0 or None"),
]


class ParamError(ValueError):
    """A run parameter that cannot be run; ``field`` names it, the message starts with it."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field
        self.message = message


@dataclass(frozen=True)
class RunParams:
    """One closed-loop experiment (defaults: the paper's baseline CC-MPC on the network's own
    default event: Astlingen's oct2005).

    Construction checks nothing (sweeps build members before validating them);
    :meth:`validate` does.
    """

    # None: the network's own default event (its description's ``default_event``, the model's
    # simulation period or the earliest listed event), resolved by :meth:`for_network`
    event: str | None = None
    controller: str = "ccmpc"  # one of solver.controllers.CONTROLLERS
    gamma: Gamma = 0.9
    bound: Bound = 0.5
    scale: Scale = 1.0
    offset: Offset = 0.0
    horizon: Horizon = 24
    seed: Seed = None  # CC-MPC (and MPC): draw the expectation from the truncated normal
    network: str = "astlingen"
    # MPC outflow bound: "orifice" (piecewise-linear orifice curve) or "linear" (the paper's
    # beta V, eq. 19); see solver/qp/problem.py
    outflow_limit: str = "linear"
    # the optimization back end of mpc and ccmpc (solver.qp.settings.SOLVERS) and their cost
    # (solver.qp.settings.FORMULATIONS: "paper", eqs. 43-50, or "priority"); None: the
    # project's default (solver.qp.settings.DEFAULT_FORMULATION, HiGHS). Left None, not
    # resolved: the parameters are the key of stored sweep members, which must not change for
    # runs that do not name them
    solver: str | None = None
    formulation: str | None = None
    # what the MPC controllers take the forecast's uncertainty from: "paper" (the forecast as
    # given: its mean, and the bound p's sigma) or "learned" (solver.uncertainty: the bias and
    # spread learned online from the inflows that came). Left out of to_dict() when "paper",
    # so the keys of stored members of every run before it existed do not change
    uncertainty: str = "paper"

    def for_network(self, network: Network) -> RunParams:
        """These parameters with the event resolved: left at None, it becomes ``network``'s
        default event (Astlingen: oct2005, theta: "model"). The one place that resolves it;
        what is stored and reported is the resolved event."""
        if self.event is None:
            return replace(self, event=network.default_event)
        return self

    def event_on(self, network: Network) -> str:
        """The event this run simulates on ``network`` (:meth:`for_network`)."""
        return self.event if self.event is not None else network.default_event

    def validate(self, network: Network) -> None:
        """Raise :class:`ParamError` naming the first field whose value cannot be run on
        ``network`` (fields in their order). The event is the one of :meth:`for_network`."""
        event = self.event_on(network)
        if event not in network.events:
            known = ", ".join(sorted(network.events))
            raise ParamError("event", f"event: unknown event {event!r}; known: {known}")
        reason = unavailable(self.controller, network)
        if reason is not None:
            raise ParamError("controller", f"controller: {reason}")
        self.check()

    def check(self) -> None:
        """The network-free part of :meth:`validate`: the controller, the bounds, the outflow
        limit."""
        if self.controller not in CONTROLLERS:
            raise ParamError(
                "controller",
                f"controller: unknown controller {self.controller!r}; known: "
                + ", ".join(CONTROLLERS),
            )
        for name, rule in rules().items():
            value = getattr(self, name)
            try:
                rule.adapter.validate_python(value, strict=True)
            except ValidationError:
                msg = f"{name} must be {rule.requirement}, got {value!r}"
                raise ParamError(name, msg) from None
        for name in ("outflow_limit", "formulation", "solver", "uncertainty"):
            value = getattr(self, name)
            if value is None and name in ("formulation", "solver"):
                continue  # the project's default (these two only)
            allowed = _choices(name)
            if value not in allowed:
                raise ParamError(name, f"{name} must be one of {', '.join(allowed)}, got {value!r}")

    def to_dict(self) -> dict[str, Any]:
        """The fields as a dict; ``uncertainty`` only when not the default ("paper")."""
        d = asdict(self)
        if d["uncertainty"] == "paper":
            del d["uncertainty"]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunParams:
        """The known fields of ``d`` (others, e.g. a stored ``forecast_id``, are ignored)."""
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


def _choices(name: str) -> tuple[str, ...]:
    """The allowed values of a named choice; the solver's two are imported only when asked
    for (solver.qp brings scipy.sparse and the back ends, which a static run never needs)."""
    if name == "outflow_limit":
        return OUTFLOW_LIMITS
    if name == "uncertainty":
        from solver.uncertainty import UNCERTAINTIES

        return UNCERTAINTIES
    from solver.qp import FORMULATIONS, SOLVERS

    return tuple(FORMULATIONS) if name == "formulation" else tuple(SOLVERS)


@dataclass(frozen=True)
class Rule:
    """How one bounded field is checked (strictly: no coercion), and its :class:`Must` words."""

    adapter: TypeAdapter[Any]
    requirement: str


@functools.cache
def rules() -> dict[str, Rule]:
    """One :class:`Rule` per bounded (``Annotated``) field of :class:`RunParams`, in order."""
    hints = typing.get_type_hints(RunParams, include_extras=True)
    out: dict[str, Rule] = {}
    for f in fields(RunParams):
        hint = hints[f.name]
        if typing.get_origin(hint) is Annotated:
            must = next(m for m in hint.__metadata__ if isinstance(m, Must))
            out[f.name] = Rule(TypeAdapter(hint), must.text)
    return out


def forecast_for(
    params: RunParams, actual: InflowForecast, given: InflowForecast | None = None
) -> InflowForecast | None:
    """The forecast the controller of ``params`` steers by; ``actual`` is the perfect forecast.

    ``given`` (an uploaded forecast) replaces the synthetic one of the MPC controllers; scale,
    offset, bound and seed then do not apply. Rule-based controllers get none. MPC with a seed
    takes the same seeded draw of the expectation as CC-MPC, without the deviation.
    """
    spec = CONTROLLERS[params.controller]
    if not spec.uses_forecast:
        return None
    if given is not None:
        return given
    if spec.chance_constrained:
        return synthetic(
            actual, scale=params.scale, offset=params.offset, bound=params.bound, seed=params.seed
        )
    if params.seed is None:
        return synthetic(actual, scale=params.scale, offset=params.offset, bound=0.0)
    drawn = synthetic(
        actual, scale=params.scale, offset=params.offset, bound=params.bound, seed=params.seed
    )
    return InflowForecast(
        drawn.names, drawn.mean, np.zeros_like(drawn.std), drawn.dt, drawn.t0, drawn.meta
    )
