"""The MPC / CC-MPC quadratic program: its settings, its matrices and the solvers behind it
(and its LP form for HiGHS, with a certificate, solver/qp/lp.py; the audit, solver/qp/audit.py)."""

from solver.qp.backends import (
    Backend,
    ClarabelBackend,
    OsqpBackend,
    PiqpBackend,
    Solution,
    make_backend,
)
from solver.qp.data import Plan, QPData
from solver.qp.highs import HighsBackend
from solver.qp.problem import MPCProblem
from solver.qp.settings import SOLVERS, MPCSettings

__all__ = [
    "SOLVERS",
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
    "make_backend",
]
