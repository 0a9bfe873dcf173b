"""The house's order: each room imports only rooms below it, no modules import each other in a
circle (imports inside functions count; those under ``TYPE_CHECKING`` do not), and code outside
a room of ``solver`` uses only what the room's ``__init__`` exports.

The rooms and their order are docs/architecture.md's "Layout"; a change of order is a change of
that page and of ``LAYERS`` below, together."""

from __future__ import annotations

import ast
from collections.abc import Iterator
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("solver", "storage", "backend")

#: every room, lowest first; a module may import its own room and the rooms before it
LAYERS: tuple[str, ...] = (
    "solver.swmm",
    "solver.network",
    "solver.forecast",
    "solver.model",
    "solver.qp",
    "solver.controllers",
    "solver.uncertainty",
    "solver.evaluation",
    "solver.plant",
    "solver.studies",
    "solver.formats",
    "storage",
    "backend.vocabulary",
    "backend.config",
    "backend.runoff",
    "backend.services",
    "backend.jobs",
    "backend.operations",
    "backend.alarms",
    "backend.ingest",
    "backend.api",
    "backend.app",
    "backend.gateway",
    "backend.cli",
)
#: the rooms of solver, whose insides are private to them
SOLVER_ROOMS = tuple(r for r in LAYERS if r.startswith("solver.") and r != "solver.forecast")


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@cache
def modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in (ROOT / pkg).rglob("*.py"):
            if "migrations" not in path.parts:
                out[_module_name(path)] = path
    return out


def _is_type_checking(node: ast.If) -> bool:
    t = node.test
    return (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
        isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.AST) -> Iterator[ast.Import | ast.ImportFrom]:
    """Every import statement, at module level or inside functions, except under TYPE_CHECKING."""
    stack = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, ast.If) and _is_type_checking(node):
            stack.extend(node.orelse)
            continue
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node
        stack.extend(ast.iter_child_nodes(node))


def _known(name: str) -> str | None:
    """The project module ``name`` names, or the nearest package above it."""
    mods = modules()
    while name and name not in mods:
        name = name.rpartition(".")[0]
    return name or None


@cache
def graph() -> dict[str, set[str]]:
    """module -> the project modules it imports (``from P import m`` names module ``P.m``)."""
    mods = modules()
    out: dict[str, set[str]] = {}
    for name, path in mods.items():
        pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
        targets: set[str] = set()
        for node in _imports(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                base = node.module or ""
                if node.level:
                    up = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                    base = ".".join(up + ([base] if base else []))
                full = [f"{base}.{a.name}" for a in node.names]
                names = [n if n in mods else base for n in full]
            targets.update(t for n in names if (t := _known(n)) and t != name)
        out[name] = targets
    return out


def _room(module: str) -> str | None:
    for room in LAYERS:
        if module == room or module.startswith(room + "."):
            return room
    return None


def circles() -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    g = graph()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in g[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(g):
        if v not in index:
            visit(v)
    return found


def test_every_module_has_a_room() -> None:
    homeless = sorted(m for m in modules() if _room(m) is None and m not in PACKAGES)
    assert not homeless, f"modules outside every room of LAYERS: {homeless}"


def test_no_circle_of_design() -> None:
    assert circles() == []


def test_rooms_import_only_rooms_below_them() -> None:
    rank = {room: i for i, room in enumerate(LAYERS)}
    upward = []
    for module, targets in sorted(graph().items()):
        mine = _room(module)
        if mine is None:
            continue
        for target in sorted(targets):
            theirs = _room(target)
            if theirs is not None and rank[theirs] > rank[mine]:
                upward.append(f"{module} -> {target}")
    assert not upward, "imports that point up the layers:\n" + "\n".join(upward)


def test_solver_rooms_are_used_through_their_init() -> None:
    """Outside a room of solver, only the room itself is imported (its ``__init__`` says what it
    offers), never a module inside it."""
    inside = []
    for module, targets in sorted(graph().items()):
        for target in sorted(targets):
            room = _room(target)
            if room in SOLVER_ROOMS and target != room and _room(module) != room:
                inside.append(f"{module} -> {target}")
    assert not inside, "imports of a room's inside from outside it:\n" + "\n".join(inside)


def test_the_graph_sees_imports_inside_functions() -> None:
    """The test's own premise: a function-level import is an edge (the controllers' lazy
    ``MPCController``), a TYPE_CHECKING one is not (``solver.controllers.mpc`` -> forecast)."""
    g = graph()
    assert "solver.controllers.mpc" in g["solver.controllers"]
    assert "solver.forecast" not in g["solver.controllers.mpc"]
