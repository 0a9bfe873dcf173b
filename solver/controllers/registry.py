"""The registry of controllers: each name with its factory and what it needs and does.

``CONTROLLERS`` maps a controller name to its :class:`ControllerSpec`; code that has to know
whether a controller needs a forecast, runs an optimizer or is chance constrained asks the
spec (``CONTROLLERS[name].uses_forecast``) instead of comparing names.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from solver.controllers.base import Controller
from solver.controllers.rules import (
    BaseCaseController,
    ControllerUnavailable,
    EFDController,
    StaticController,
    unavailable,
)
from solver.network import Network


@dataclass(frozen=True)
class ControllerSpec:
    factory: Callable[..., Controller]  # (network, **options) -> Controller
    label: str  # the column label, as the paper writes it
    uses_forecast: bool = False  # acts on an inflow forecast (the rules read only volumes)
    optimizer: bool = False  # solves an optimization problem (MPC); can make a plan
    chance_constrained: bool = False  # tightens its constraints by the forecast uncertainty


def _rule(cls: Callable[[Network], Controller]) -> Callable[..., Controller]:
    """A rule-based controller's factory: it takes no options and ignores the MPC ones."""

    def make(network: Network, **options: Any) -> Controller:
        return cls(network)

    return make


def _mpc(chance: bool) -> Callable[..., Controller]:
    """``options`` are :class:`MPCSettings` fields (horizon, gamma, solver, ...) and
    ``formulation`` ("paper", "priority": :data:`solver.qp.settings.FORMULATIONS`), which sets
    the overflow cost, the tail, the model error and the model (it may not be given together
    with ``overflow_cost``). Without either, the default formulation (``DEFAULT_FORMULATION``);
    an explicit field of ``options`` wins over the formulation's (e.g. ``tail_steps=0``)."""

    def make(network: Network, **options: Any) -> Controller:
        from solver.controllers.mpc import MPCController
        from solver.qp import DEFAULT_FORMULATION, MPCSettings, formulation_settings

        formulation = options.pop("formulation", None)
        if "overflow_cost" in options:
            if formulation is not None:
                raise ValueError("give formulation or overflow_cost, not both")
            return MPCController(network, MPCSettings(chance=chance, **options))
        name = DEFAULT_FORMULATION if formulation is None else str(formulation)
        settings = formulation_settings(name, MPCSettings(chance=chance))
        return MPCController(network, replace(settings, **options))

    return make


CONTROLLERS: dict[str, ControllerSpec] = {
    "static": ControllerSpec(_rule(StaticController), "Static"),
    "bc": ControllerSpec(_rule(BaseCaseController), "BC"),
    "efd": ControllerSpec(_rule(EFDController), "EFD"),
    "mpc": ControllerSpec(_mpc(False), "MPC", uses_forecast=True, optimizer=True),
    "ccmpc": ControllerSpec(
        _mpc(True), "CC-MPC", uses_forecast=True, optimizer=True, chance_constrained=True
    ),
}


def controllers_where(**capabilities: bool) -> tuple[str, ...]:
    """The names whose spec has every given capability (``controllers_where(optimizer=True)``)."""
    return tuple(
        name
        for name, spec in CONTROLLERS.items()
        if all(getattr(spec, key) == value for key, value in capabilities.items())
    )


def make_controller(name: str, network: Network, **options: Any) -> Controller:
    """Build a controller by name: static, bc, efd, mpc, ccmpc.

    ``options`` (horizon, gamma, solver, ... : :class:`MPCSettings` fields, and ``formulation``:
    "paper" or "priority") configure the MPC controllers; the rule-based ones take none and
    ignore them. A controller the network's description does not provide (bc, efd: ``"none"``)
    raises :class:`ControllerUnavailable`.
    """
    spec = CONTROLLERS.get(name)
    if spec is None:
        raise ValueError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")
    reason = unavailable(name, network)
    if reason is not None:
        raise ControllerUnavailable(reason)
    return spec.factory(network, **options)


def available_controllers(network: Network) -> tuple[str, ...]:
    """The controllers that can run on ``network`` (bc and efd only where it has them)."""
    return tuple(name for name in CONTROLLERS if unavailable(name, network) is None)
