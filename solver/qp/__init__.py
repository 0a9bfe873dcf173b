"""The MPC / CC-MPC quadratic program: its settings, its matrices and the solvers behind it
(and its LP form for HiGHS, with a certificate, solver/qp/lp.py), and the audit of an optimum
against an independent CVXPY formulation (``Auditor``, ``solve_reference``).

Every name is imported from its module when first asked for: ``import solver.qp`` imports
none of them, and the outflow bounds' names (:mod:`solver.qp.vocabulary`, which imports
nothing) are read by the run parameters of a static run without loading scipy, the solvers or
CVXPY.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from solver.qp.audit import Audit, Auditor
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
    from solver.qp.reference import covariance_std, solve_reference
    from solver.qp.settings import (
        DEFAULT_FORMULATION,
        FORMULATIONS,
        MODEL_ERRORS,
        SOLVERS,
        MPCSettings,
        formulation_settings,
    )
    from solver.qp.vocabulary import OUTFLOW_LIMIT_LABELS, OUTFLOW_LIMITS

#: each export's module
_EXPORTS: dict[str, str] = {
    **dict.fromkeys(("Audit", "Auditor"), "audit"),
    **dict.fromkeys(
        ("Backend", "ClarabelBackend", "OsqpBackend", "PiqpBackend", "make_backend"), "backends"
    ),
    **dict.fromkeys(("lp_bound", "relative_gap", "row_bounds"), "bounds"),
    **dict.fromkeys(("Plan", "QPData", "Solution"), "data"),
    "HighsBackend": "highs",
    "polish": "lp",
    "MPCProblem": "problem",
    **dict.fromkeys(("covariance_std", "solve_reference"), "reference"),
    **dict.fromkeys(
        (
            "DEFAULT_FORMULATION",
            "FORMULATIONS",
            "MODEL_ERRORS",
            "SOLVERS",
            "MPCSettings",
            "formulation_settings",
        ),
        "settings",
    ),
    **dict.fromkeys(("OUTFLOW_LIMIT_LABELS", "OUTFLOW_LIMITS"), "vocabulary"),
}


def __getattr__(name: str) -> object:
    """The export ``name``, from its module (imported now if it was not)."""
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)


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
