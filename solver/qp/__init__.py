"""The MPC / CC-MPC quadratic program: its settings, its matrices and the solvers behind it."""

from solver.qp.backends import (
    Backend,
    ClarabelBackend,
    OsqpBackend,
    PiqpBackend,
    Solution,
    make_backend,
)
from solver.qp.data import Plan, QPData
from solver.qp.problem import MPCProblem
from solver.qp.settings import SOLVERS, MPCSettings

__all__ = [
    "SOLVERS",
    "Backend",
    "ClarabelBackend",
    "MPCProblem",
    "MPCSettings",
    "OsqpBackend",
    "PiqpBackend",
    "Plan",
    "QPData",
    "Solution",
    "make_backend",
]
