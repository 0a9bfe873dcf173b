"""The index map of the QP (solver/qp/layout.py): its blocks tile z and its row kinds tile Aeq
and G, the rows are where the layout says, and no module of solver/qp reads another module's
private names (the layout is how they share the indices)."""

from __future__ import annotations

import ast
import dataclasses
from dataclasses import replace
from functools import cache
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from solver.model import LinearModel, build_model
from solver.network import load_network
from solver.qp import MPCProblem, MPCSettings, formulation_settings
from solver.qp.layout import Layout

QP = Path(__file__).resolve().parents[2] / "solver" / "qp"
#: a namedtuple's own API: the underscore keeps it apart from the field names, it is public
NAMEDTUPLE_API = frozenset({"_replace", "_asdict", "_fields", "_field_defaults", "_make"})


# ---------------------------------------------------------------------- private names
def private_uses(source: str) -> list[str]:
    """Every ``x._name`` with x not ``self`` or ``cls`` and every ``from m import _name`` in
    ``source``, as "line: text" (dunder names and a namedtuple's API are public)."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Attribute):
            name = node.attr
            if not name.startswith("_") or name.startswith("__") or name in NAMEDTUPLE_API:
                continue
            if isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"):
                continue
            out.append(f"{node.lineno}: {ast.unparse(node)}")
        elif isinstance(node, ast.ImportFrom):
            out += [f"{node.lineno}: import {a.name}" for a in node.names if a.name[0] == "_"]
    return out


def test_the_check_sees_private_uses() -> None:
    """The check below fails on what it is there to find and passes what is public."""
    bad = """
from solver.qp.problem import _Rows
def f(p, self):
    self.p._tail.box()
    return p._idx("x", 0, 0, 3) + self._n
"""
    assert private_uses(bad) == ["2: import _Rows", "4: self.p._tail", "5: p._idx"]
    good = """
class A:
    def f(self, sol, other):
        self._cache = sol._replace(status="x")
        return type(other).__name__, other.__class__, cls._registry
"""
    assert private_uses(good) == []


def test_no_module_of_qp_reads_private_names_of_another() -> None:
    files = sorted(QP.glob("*.py"))
    assert {"layout.py", "problem.py", "tail.py", "lp.py"} <= {f.name for f in files}
    found = {f.name: private_uses(f.read_text(encoding="utf-8")) for f in files}
    assert {name: uses for name, uses in found.items() if uses} == {}


# ---------------------------------------------------------------------- the layout
@cache
def model(network: str) -> LinearModel:
    return build_model(load_network(network))


CASES = [
    (network, formulation, solver, chance, tail)
    for network in ("astlingen", "theta")
    for formulation in ("paper", "priority")
    for solver in ("highs", "piqp")  # highs: the L1 roughness (dp, dm and their rows)
    for chance in (False, True)
    for tail in (0, 2)
]


@cache
def problem(network: str, formulation: str, solver: str, chance: bool, tail: int) -> MPCProblem:
    base = MPCSettings(horizon=6, chance=chance, solver=solver)
    s = replace(formulation_settings(formulation, base), tail_steps=tail, tail_every=3)
    return MPCProblem(model(network), s)


def expected_blocks(p: MPCProblem) -> list[str]:
    names = ["x", "u", "qw"] + ["c", "s"] * p.chance + ["dp", "dm"] * p.l1
    if p.settings.tail_steps:
        names += ["xT", "uT", "qwT"] + ["cT", "sT"] * p.chance
    return names


def kinds(L: Layout) -> list[np.ndarray]:
    """Every inequality row kind of the layout."""
    return [
        L.upper_rows,
        L.lower_rows,
        *L.outflow_rows,
        L.limit_rows,
        L.tail_upper_rows,
        L.tail_lower_rows,
        *L.tail_outflow_rows,
        L.tail_limit_rows,
    ]


def row(G: sp.csr_matrix, r: int) -> dict[int, float]:
    a, b = G.indptr[r], G.indptr[r + 1]
    return dict(zip(G.indices[a:b].tolist(), G.data[a:b].tolist(), strict=True))


@pytest.mark.parametrize(("network", "formulation", "solver", "chance", "tail"), CASES)
def test_blocks_tile_z_and_rows_tile_the_constraints(
    network: str, formulation: str, solver: str, chance: bool, tail: int
) -> None:
    """No gap and no overlap: the blocks, in order, cover 0..nz, nz is the QP's variable count;
    the equality ranges cover Aeq's rows and the row kinds G's, each row once."""
    p = problem(network, formulation, solver, chance, tail)
    L = p.layout
    assert list(L.blocks) == expected_blocks(p)
    stop = 0
    for name, b in L.blocks.items():
        assert b.start == stop and b.size == b.width * b.steps > 0, name
        assert b.steps == (tail if name.endswith("T") else p.N), name
        stop = b.stop
    qp, _ = p.data(*inputs(p))
    assert stop == L.nz == p.nz == qp.n == qp.P.shape[1] == qp.Aeq.shape[1] == qp.G.shape[1]
    assert dict(p.off) == {k: (b.start, b.stop) for k, b in L.blocks.items()}
    eq = [L.eq_dynamics, L.eq_l1, L.eq_tail]
    assert [r.start for r in eq] == [0, L.eq_dynamics.stop, L.eq_l1.stop]
    assert L.eq_l1.stop - L.eq_l1.start == (p.N * p.nu if p.l1 else 0)
    assert L.n_eq == qp.Aeq.shape[0] == qp.beq.size
    assert L.ineq_fine.start == 0 and L.ineq_fine.stop == L.ineq_tail.start
    assert L.n_ineq == qp.G.shape[0] == qp.h.size
    rows = np.concatenate(kinds(L))
    assert np.array_equal(np.sort(rows), np.arange(L.n_ineq))  # each row once
    assert L.upper_rows.size == (p.N * p.nt if chance else 0)
    assert L.tail_upper_rows.size == (tail * p.nt if chance else 0)
    z = np.arange(L.nz)
    for name, b in L.blocks.items():  # at, step, series and of name the same positions
        view = b.of(z)
        assert view.shape == (b.steps, b.width)
        assert (
            view[-1, -1] == b.at(b.steps - 1, b.width - 1) == L.at(name, b.steps - 1, b.width - 1)
        )
        assert np.array_equal(view[:, 0], b.series(0)) and np.array_equal(view[0], z[b.step(0)])
    assert L.state_after(0, 1) == L.at("x", p.N - 1, 1)
    if tail:
        assert L.state_after(tail, 1) == L.at("xT", tail - 1, 1)


@pytest.mark.parametrize(("network", "formulation", "solver", "chance", "tail"), CASES)
def test_rows_are_where_the_layout_says(
    network: str, formulation: str, solver: str, chance: bool, tail: int
) -> None:
    """Each row the layout names holds its constraint: the dynamics' identity on x~[k+1] (xT on
    the tail), the upper limit (11)/(26) on v + qw - c, the lower (10) on -v - s, an outflow
    bound on its outlet's u, a flow limit on the u of its step alone."""
    p = problem(network, formulation, solver, chance, tail)
    L, nx, nt, nu = p.layout, p.nx, p.nt, p.nu
    Aeq, G = sp.csr_matrix(p.Aeq), sp.csr_matrix(p.G)
    for k in range(p.N):
        for r in range(nx):
            assert row(Aeq, L.eq_dynamics.start + k * nx + r)[L.at("x", k, r)] == 1.0
    for t in range(tail):
        for r in range(nx):
            assert row(Aeq, L.eq_tail.start + t * nx + r)[L.at("xT", t, r)] == 1.0
    passive = [i for i in range(nt) if L.passive[i]]
    assert L.lower_rows.size == (p.N * len(passive) if chance else 0)
    fine = (p.N, "", L.upper_rows, L.lower_rows, L.outflow_rows, L.limit_rows)
    coarse = (tail, "T", L.tail_upper_rows, L.tail_lower_rows, L.tail_outflow_rows)
    for steps, end, upper, lower, outflow, limits in (fine, (*coarse, L.tail_limit_rows)):
        x, qw, c, s, u = (name + end for name in ("x", "qw", "c", "s", "u"))
        for k in range(steps if chance else 0):
            for i in range(nt):
                entries = row(G, int(upper[k * nt + i]))
                assert set(entries) == {L.at(x, k, i), L.at(qw, k, i), L.at(c, k, i)}
                assert entries[L.at(x, k, i)] == 1.0 and entries[L.at(c, k, i)] == -1.0
            for n, i in enumerate(passive):
                entries = row(G, int(lower[k * len(passive) + n]))
                assert entries == {L.at(x, k, i): -1.0, L.at(s, k, i): -1.0}
        for jj, rows in enumerate(outflow):
            per_step = rows.size // max(steps, 1)
            for k in range(steps):
                for r in rows[k * per_step : (k + 1) * per_step]:
                    assert row(G, int(r))[L.at(u, k, jj)] == 1.0
        for n, r in enumerate(limits):
            k = n // L.limits
            assert set(row(G, int(r))) <= set(range(L.at(u, k), L.at(u, k) + nu))
    assert len(L.limit_rows) == p.N * len(p.flow_limits)
    assert L.limits == (1 if network == "theta" else 0)  # theta's 0.5 m3/s downstream


def test_the_layout_is_a_value() -> None:
    """Frozen, its arrays read-only; the same sizes give an equal layout, other sizes not."""
    p = problem("astlingen", "priority", "highs", True, 2)
    L = p.layout
    with pytest.raises(dataclasses.FrozenInstanceError):
        L.nz = 0  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        L.upper_rows[0] = 1
    with pytest.raises(TypeError):
        L.blocks["x"] = L.blocks["u"]  # type: ignore[index]
    again = Layout.of(p.settings, p.model, L.lines, L.limits)
    assert again == L and hash(again) == hash(L) and again != replace(L, ends=1)
    assert again.off == L.off and np.array_equal(again.upper_rows, L.upper_rows)
    assert all(
        np.array_equal(a, b)
        for a, b in zip(again.tail_outflow_rows, L.tail_outflow_rows, strict=True)
    )
    with pytest.raises(ValueError, match="one entry per tank"):
        replace(L, passive=L.passive[:-1])


def inputs(p: MPCProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A state and forecast window for ``p``: tanks half full, a steady inflow."""
    m = p.model
    x0 = np.zeros(m.nx)
    x0[: m.nt] = 0.5 * p.vmax * m.dt
    w = np.full((p.Nf, m.nw), 0.2)
    return x0, w, 0.1 * w
