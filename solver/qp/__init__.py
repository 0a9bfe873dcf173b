"""The MPC / CC-MPC quadratic program: its settings, its matrices and the solvers behind it
(and its LP form for HiGHS, with a certificate, solver/qp/lp.py), and the audit of an optimum
against an independent CVXPY formulation (``Auditor``, ``solve_reference``; imported when first
used: CVXPY takes a while to import)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from solver.qp.backends import (
    Backend,
    ClarabelBackend,
    OsqpBackend,
    PiqpBackend,
    make_backend,
)
from solver.qp.bounds import lp_bound, relative_gap, row_bounds
from solver.qp.data import Plan, QPData, Solution
from solver.qp.highs import HighsBackend
from solver.qp.lp import polish
from solver.qp.problem import MPCProblem
from solver.qp.settings import (
    DEFAULT_FORMULATION,
    FORMULATIONS,
    MODEL_ERRORS,
    OUTFLOW_LIMIT_LABELS,
    OUTFLOW_LIMITS,
    SOLVERS,
    MPCSettings,
    formulation_settings,
)

if TYPE_CHECKING:
    from solver.qp.audit import Audit, Auditor
    from solver.qp.reference import covariance_std, solve_reference


def __getattr__(name: str) -> object:
    if name in ("Audit", "Auditor"):
        from solver.qp import audit

        return getattr(audit, name)
    if name in ("covariance_std", "solve_reference"):
        from solver.qp import reference

        return getattr(reference, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "DEFAULT_FORMULATION",
    "FORMULATIONS",
    "MODEL_ERRORS",
    "OUTFLOW_LIMIT_LABELS",
    "OUTFLOW_LIMITS",
    "SOLVERS",
    "Audit",
    "Auditor",
    "Backend",
    "ClarabelBackend",
    "HighsBackend",
    "MPCProblem",
    "MPCSettings",
    "OsqpBackend",
    "PiqpBackend",
    "Plan",
    "QPData",
    "Solution",
    "covariance_std",
    "formulation_settings",
    "lp_bound",
    "make_backend",
    "polish",
    "relative_gap",
    "row_bounds",
    "solve_reference",
]
