"""The data that passes between the QP, its back ends and the controller: QPData and Plan."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp


@dataclass
class QPData:
    """min 1/2 z'Pz + q'z  s.t.  Aeq z = beq,  G z <= h,  lb <= z <= ub."""

    P: sp.csc_matrix
    q: np.ndarray
    Aeq: sp.csc_matrix
    beq: np.ndarray
    G: sp.csc_matrix
    h: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    const: float = 0.0  # constant part of the cost (u_prev' R u_prev)

    @property
    def n(self) -> int:
        """Number of variables."""
        return int(self.lb.size)

    def objective(self, z: np.ndarray) -> float:
        return float(0.5 * z @ (self.P @ z) + self.q @ z + self.const)

    def violation(self, z: np.ndarray) -> float:
        """Largest constraint violation (in the scaled units of z)."""
        parts = [
            np.abs(self.Aeq @ z - self.beq).max(initial=0.0),
            np.maximum(self.G @ z - self.h, 0.0).max(initial=0.0),
            np.maximum(self.lb - z, 0.0).max(initial=0.0),
            np.maximum(z - self.ub, 0.0).max(initial=0.0),
        ]
        return float(max(parts))


@dataclass
class Plan:
    """One solve: the plan over the horizon in physical units."""

    status: str
    ok: bool
    objective: float
    solve_time: float
    iterations: int
    u: np.ndarray  # (N, nu) control flows, m3/s
    qw: np.ndarray  # (N, nt) overflows, m3/s
    x: np.ndarray  # (N, nx) predicted states x[1..N] (volumes m3, cells m3/s)
    std: np.ndarray  # (N, nt) standard deviation of predicted tank volumes, m3
    c: np.ndarray | None = None  # (N, nt) m3
    s: np.ndarray | None = None  # (N, nt)
    z: np.ndarray | None = field(default=None, repr=False)
    retried: bool = False  # solved by the retry solver after the first one failed
    # an LP back end's certificate: a rigorous lower bound of the LP objective (the L1 form,
    # not ``objective``, which is the cost of eq. 43) and (f_LP - bound) / max(1, |f_LP|)
    bound: float | None = None
    gap: float | None = None


class Solution(NamedTuple):
    z: np.ndarray | None  # the solver's point (scaled units), None when it returned none
    status: str  # the solver's own status text
    ok: bool  # solved to the tolerance
    iterations: int
    # row multipliers of [Aeq; G] (c - A'y = reduced costs) from an LP back end, for the
    # certificate of solver/qp/lp.py; None from the QP back ends
    y: np.ndarray | None = None
