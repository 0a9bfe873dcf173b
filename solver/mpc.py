"""Moved: the QP is :mod:`solver.qp`, the controller :mod:`solver.controllers.mpc`."""

from solver.controllers.mpc import MPCController  # re-export until the issue-10 merge

__all__ = ["MPCController"]
