"""The controllers behind one interface (:class:`Controller`: measured state and forecast in,
settings out), the registry that states what each one needs and does (``CONTROLLERS``), and the
operational plan: one solve from a measured state (``make_plan``, ``plan_of``).

The MPC controller and the plan are imported when first used: the QP back ends take a while to
import."""

from __future__ import annotations

from typing import TYPE_CHECKING

from solver.controllers.base import Action, Controller, Prediction, SolverInfo
from solver.controllers.registry import (
    CONTROLLERS,
    ControllerSpec,
    available_controllers,
    controllers_where,
    make_controller,
)
from solver.controllers.rules import (
    BaseCaseController,
    ControllerUnavailable,
    EFDController,
    StaticController,
    unavailable,
)

if TYPE_CHECKING:
    from solver.controllers.mpc import MPCController
    from solver.controllers.plan import (
        PLAN_CONTROLLERS,
        PlanChoice,
        PlanControllers,
        make_plan,
        plan_controller,
        plan_of,
        plan_rows,
        previous_flows,
        state_vector,
        volumes_from_depths,
    )

_PLAN = frozenset(
    {
        "PLAN_CONTROLLERS",
        "PlanChoice",
        "PlanControllers",
        "make_plan",
        "plan_controller",
        "plan_of",
        "plan_rows",
        "previous_flows",
        "state_vector",
        "volumes_from_depths",
    }
)


def __getattr__(name: str) -> object:
    if name == "MPCController":
        from solver.controllers.mpc import MPCController

        return MPCController
    if name in _PLAN:
        from solver.controllers import plan

        return getattr(plan, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "CONTROLLERS",
    "PLAN_CONTROLLERS",
    "Action",
    "BaseCaseController",
    "Controller",
    "ControllerSpec",
    "ControllerUnavailable",
    "EFDController",
    "MPCController",
    "PlanChoice",
    "PlanControllers",
    "Prediction",
    "SolverInfo",
    "StaticController",
    "available_controllers",
    "controllers_where",
    "make_controller",
    "make_plan",
    "plan_controller",
    "plan_of",
    "plan_rows",
    "previous_flows",
    "state_vector",
    "unavailable",
    "volumes_from_depths",
]
