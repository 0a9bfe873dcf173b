"""The network: SWMM model + its description (TOML) -> everything the controllers need.

Physical parameters are read from the .inp (storage curves, orifice geometry, topology); the
description (typed by :mod:`solver.network.description`) adds what the .inp cannot tell: receiving
waters and weights, delays, inflow measurement points, flow limits, the rule-based baselines,
the figures. A second network is a second TOML file, not new code (``docs/networks.md``).

What the internal model assumes (and :func:`build_network` refuses otherwise): every tank has
a storage curve (constant area, FUNCTIONAL or TABULAR: :mod:`solver.network.curves`) and one outlet,
a rectangular orifice (side or bottom), a rectangular weir (transverse or side flow) or a
pump (curve types 1 to 4), with free outflow, leaving the tank or after a chain of single
conduits, or, uncontrolled, the one conduit draining it; each outlet drains, along one path, to
another tank or to the treatment plant;
a flow limit applies to the sum of the controlled outflows whose path crosses its link.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

from solver.network.build import Builder
from solver.network.description import (
    InvalidDescription,
    NetworkDescription,
    Problem,
    errors,
    key_lines,
)
from solver.network.description.checks import checked, order
from solver.network.refusals import model_problems
from solver.network.types import Network, NetworkError
from solver.swmm import InpError


def check_text(text: str, base: Path, inp_path: Path | None = None) -> list[Problem]:
    """Every problem of a description given as text, in one list by line: the description's
    own (:func:`solver.network.description.check_text`: syntax, schema, names in the model)
    and what the builder refuses (:func:`solver.network.refusals.model_problems`: where each
    outlet drains, what the internal model cannot represent). ``base`` resolves a relative
    ``inp``."""
    found = checked(text, base, inp_path)
    problems = list(found.problems)
    if found.parts is not None:
        problems += model_problems(found.parts, base, inp_path, found.lines or {}, problems)
    return sorted(problems, key=order)


def check(path: str | Path, inp_path: str | Path | None = None) -> list[Problem]:
    """Every problem of the description file at ``path`` (errors and warnings, by line):
    exactly what :func:`load_network` refuses it for."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        return [Problem("", None, f"cannot read {path}: {exc.strerror}")]
    return check_text(text, path.parent, Path(inp_path) if inp_path else None)


def available_networks() -> list[str]:
    return sorted(
        p.name.removesuffix(".toml")
        for p in resources.files("solver.network.shipped").iterdir()
        if p.name.endswith(".toml")
    )


def build_network(
    description: NetworkDescription,
    base: Path,
    inp_path: Path | None = None,
    lines: dict[tuple[str | int, ...], int] | None = None,
) -> Network:
    """Build a :class:`Network` from a typed description and its SWMM model."""
    return Builder(description, base, inp_path, lines or {}).network()


def load_network(name_or_path: str = "astlingen", inp_path: str | Path | None = None) -> Network:
    """Load a shipped description by name, or a description file by path.

    The description is checked first (:func:`check_text`): an invalid one is refused with every
    problem, its key path and line; nothing runs on it.
    """
    path = Path(name_or_path)
    if path.suffix == ".toml" and path.exists():
        base = path.parent
        text = path.read_text(encoding="utf-8")
    else:
        res = resources.files("solver.network.shipped") / f"{name_or_path}.toml"
        if not res.is_file():
            raise NetworkError(
                f"unknown network {name_or_path!r}; shipped: {', '.join(available_networks())}"
            )
        base = Path(str(res)).parent
        text = res.read_text(encoding="utf-8")
    return network_from_text(text, base, Path(inp_path) if inp_path else None, str(name_or_path))


def network_from_text(
    text: str, base: Path, inp_path: Path | None = None, source: str = "description"
) -> Network:
    """The network of a description's text, checked first (:func:`check_text`): an invalid
    one is refused with every problem; ``base`` resolves a relative ``inp``."""
    try:
        problems = errors(check_text(text, base, inp_path))
        if problems:
            raise NetworkError(str(InvalidDescription(source, problems)))
        desc = NetworkDescription.model_validate(tomllib.loads(text))
        return build_network(desc, base, inp_path, key_lines(text))
    except InpError as exc:
        raise NetworkError(f"{source}: {exc}") from exc
