"""Moved to :mod:`solver.experiments` (families, execute, members); the names other modules
still import from here stay until the issue-10 merge."""

from __future__ import annotations

from solver.experiments.execute import (
    Serialized as _Serialized,  # re-export until the issue-10 merge
)
from solver.experiments.execute import (
    serial_executor,  # re-export until the issue-10 merge
)
from solver.experiments.families import (
    describe,  # re-export until the issue-10 merge
    distinct,  # re-export until the issue-10 merge
    families,  # re-export until the issue-10 merge
    grid_family,  # re-export until the issue-10 merge
)
from solver.experiments.members import run_members  # re-export until the issue-10 merge

__all__ = [
    "_Serialized",
    "describe",
    "distinct",
    "families",
    "grid_family",
    "run_members",
    "serial_executor",
]
