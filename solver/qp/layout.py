"""The index map of the QP of :class:`~solver.qp.problem.MPCProblem`: where each block of the
decision vector z sits, and which rows of ``Aeq`` and ``G`` hold which constraints.

Decision vector, stacked by step (k = 0..N-1 on the fine horizon, t = 0..M-1 on the coarse
tail, :mod:`solver.qp.tail`)::

    z = [ x~ | u | qw | c~ | s~ | dp | dm | xT | uT | qwT | cT | sT ]

c~ and s~ (and cT, sT) only for CC-MPC, dp and dm only with the L1 roughness
(:mod:`solver.qp.lp`), the tail's blocks only with ``tail_steps`` > 0. Each block is ``steps``
groups of ``width`` elements: nx for the states, nu for the controls and the L1 differences,
nt for the overflows and the slacks.

Equality rows: the dynamics (N nx), the L1 differences (N nu), the tail's lifted steps (M nx).

Inequality rows, fine steps first, per step k in this order:

1. CC-MPC only, per tank i: its upper limit (11)/(26), then for a passive tank its lower limit
   (10);
2. per controlled outlet, per line of its outflow bound: (19)/(29);
3. per flow limit of the description: ``sum u <= max_flow``.

then the tail's, per coarse step t in the same order, with each line of an outflow bound once
per volume it holds at (``ends``: the step's start and end volume, or its start only). The
builders (:class:`~solver.qp.problem.MPCProblem`, :class:`~solver.qp.tail.Tail`) add their rows
in this order, so the row of each constraint is known from the sizes alone, before any matrix.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from solver.model import LinearModel
    from solver.qp.settings import MPCSettings

#: the blocks of the coarse tail in z, in order (cT and sT only for CC-MPC)
TAIL_BLOCKS = ("xT", "uT", "qwT", "cT", "sT")


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Block:
    """One block of z: ``steps`` groups of ``width`` elements from position ``start``."""

    start: int
    width: int
    steps: int

    @property
    def size(self) -> int:
        return self.width * self.steps

    @property
    def stop(self) -> int:
        return self.start + self.size

    @property
    def span(self) -> slice:
        """The positions of the whole block."""
        return slice(self.start, self.stop)

    def at(self, k: int, i: int = 0) -> int:
        """Position in z of element ``i`` at step ``k``."""
        return self.start + k * self.width + i

    def step(self, k: int) -> slice:
        """The positions of step ``k``'s ``width`` elements."""
        a = self.at(k)
        return slice(a, a + self.width)

    def series(self, i: int) -> np.ndarray:
        """The positions of element ``i`` at every step."""
        return self.start + np.arange(self.steps) * self.width + i

    def of(self, z: np.ndarray) -> np.ndarray:
        """This block of ``z`` as a (steps, width) view."""
        return z[self.span].reshape(self.steps, self.width)


@dataclass(frozen=True)
class Layout:
    """The blocks of z and the rows of each kind of constraint (the module text), from the
    problem's sizes (the fields given; two layouts of the same sizes are equal). Built once by
    :class:`~solver.qp.problem.MPCProblem`; its arrays are read-only."""

    N: int  # fine steps
    nx: int
    nu: int
    nt: int
    chance: bool  # CC-MPC: the slack blocks and the chance rows
    l1: bool  # the L1 roughness: the dp, dm blocks and their equality rows
    passive: tuple[bool, ...]  # per tank: no controlled outlet (the lower row (10), s bound (13))
    lines: tuple[int, ...]  # per controlled outlet: the lines of its outflow bound
    limits: int  # flow limits of the description (one row per step each)
    M: int = 0  # coarse tail steps
    ends: int = 2  # volumes a tail outflow line holds at: 2 (start and end) or 1 (start)

    blocks: Mapping[str, Block] = field(init=False, compare=False, repr=False)
    off: Mapping[str, tuple[int, int]] = field(
        init=False, compare=False, repr=False
    )  # each block's (start, stop) in z
    nz: int = field(init=False, compare=False, repr=False)
    passive_mask: np.ndarray = field(
        init=False, compare=False, repr=False
    )  # ``passive`` as a bool array (nt,)
    eq_dynamics: slice = field(init=False, compare=False, repr=False)
    eq_l1: slice = field(init=False, compare=False, repr=False)
    eq_tail: slice = field(init=False, compare=False, repr=False)
    ineq_fine: slice = field(init=False, compare=False, repr=False)
    ineq_tail: slice = field(init=False, compare=False, repr=False)
    #: rows of each kind: fine (k major) and tail (t major); upper and lower in the order of
    #: the tanks (upper: the order of the c block), outflow per controlled outlet in (step,
    #: line) order, in the tail (step, line, end)
    upper_rows: np.ndarray = field(init=False, compare=False, repr=False)
    lower_rows: np.ndarray = field(init=False, compare=False, repr=False)
    outflow_rows: tuple[np.ndarray, ...] = field(init=False, compare=False, repr=False)
    limit_rows: np.ndarray = field(init=False, compare=False, repr=False)
    tail_upper_rows: np.ndarray = field(init=False, compare=False, repr=False)
    tail_lower_rows: np.ndarray = field(init=False, compare=False, repr=False)
    tail_outflow_rows: tuple[np.ndarray, ...] = field(init=False, compare=False, repr=False)
    tail_limit_rows: np.ndarray = field(init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        if len(self.passive) != self.nt or len(self.lines) != self.nu:
            raise ValueError("passive needs one entry per tank, lines one per controlled outlet")
        if self.ends not in (1, 2):
            raise ValueError(f"ends must be 1 or 2, got {self.ends}")
        N, M, nx, nu, nt = self.N, self.M, self.nx, self.nu, self.nt
        sizes: list[tuple[str, int, int]] = [("x", nx, N), ("u", nu, N), ("qw", nt, N)]
        if self.chance:
            sizes += [("c", nt, N), ("s", nt, N)]
        if self.l1:
            sizes += [("dp", nu, N), ("dm", nu, N)]
        if M:
            width = {"xT": nx, "uT": nu, "qwT": nt, "cT": nt, "sT": nt}
            names = TAIL_BLOCKS if self.chance else TAIL_BLOCKS[:3]
            sizes += [(name, width[name], M) for name in names]
        blocks: dict[str, Block] = {}
        n = 0
        for name, width_, steps in sizes:
            blocks[name] = Block(n, width_, steps)
            n += width_ * steps
        put = object.__setattr__
        put(self, "blocks", MappingProxyType(blocks))
        put(self, "off", MappingProxyType({k: (b.start, b.stop) for k, b in blocks.items()}))
        put(self, "nz", n)
        put(self, "passive_mask", _frozen(np.array(self.passive, dtype=bool)))
        n_l1 = N * nu if self.l1 else 0
        put(self, "eq_dynamics", slice(0, N * nx))
        put(self, "eq_l1", slice(N * nx, N * nx + n_l1))
        put(self, "eq_tail", slice(N * nx + n_l1, N * nx + n_l1 + M * nx))
        fine = self._rows(0, N, 1)
        tail = self._rows(fine[4], M, self.ends)
        put(self, "ineq_fine", slice(0, fine[4]))
        put(self, "ineq_tail", slice(fine[4], tail[4]))
        for prefix, rows in (("", fine), ("tail_", tail)):
            put(self, prefix + "upper_rows", rows[0])
            put(self, prefix + "lower_rows", rows[1])
            put(self, prefix + "outflow_rows", rows[2])
            put(self, prefix + "limit_rows", rows[3])

    def _rows(
        self, r0: int, steps: int, ends: int
    ) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...], np.ndarray, int]:
        """Upper, lower, outflow (per outlet) and limit rows of ``steps`` steps from row ``r0``
        (the module text's order), and the row after them."""
        upper: list[int] = []
        lower: list[int] = []
        outflow: list[list[int]] = [[] for _ in self.lines]
        limit: list[int] = []
        r = r0
        for _ in range(steps):
            if self.chance:
                for passive in self.passive:
                    upper.append(r)
                    r += 1
                    if passive:
                        lower.append(r)
                        r += 1
            for jj, n in enumerate(self.lines):
                outflow[jj] += range(r, r + n * ends)
                r += n * ends
            limit += range(r, r + self.limits)
            r += self.limits

        def arr(rows: list[int]) -> np.ndarray:
            return _frozen(np.array(rows, dtype=int))

        return arr(upper), arr(lower), tuple(arr(o) for o in outflow), arr(limit), r

    @classmethod
    def of(
        cls, settings: MPCSettings, model: LinearModel, lines: Sequence[int], limits: int
    ) -> Layout:
        """The layout of the problem of ``settings`` on ``model``, with ``lines`` per controlled
        outlet in its outflow bound and ``limits`` flow limits."""
        s = settings
        return cls(
            N=s.horizon,
            nx=model.nx,
            nu=model.nu,
            nt=model.nt,
            chance=s.chance,
            l1=s.l1,
            passive=tuple(not t.controlled for t in model.network.tanks),
            lines=tuple(lines),
            limits=limits,
            M=s.tail_steps,
            ends=2 if s.tail_outflow == "both" else 1,
        )

    # ------------------------------------------------------------------ helpers
    @property
    def n_eq(self) -> int:
        """Rows of Aeq."""
        return self.eq_tail.stop

    @property
    def n_ineq(self) -> int:
        """Rows of G."""
        return self.ineq_tail.stop

    def at(self, name: str, k: int, i: int = 0) -> int:
        """Position in z of element ``i`` of block ``name`` at step ``k``."""
        return self.blocks[name].at(k, i)

    def state_after(self, t: int, i: int = 0) -> int:
        """Position in z of element ``i`` of the state after the fine steps and ``t`` coarse
        steps (the start of coarse step ``t``; ``t = M``: the end of the horizon)."""
        return self.at("x", self.N - 1, i) if t == 0 else self.at("xT", t - 1, i)
