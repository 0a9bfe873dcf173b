"""The network: SWMM model + its description (TOML) -> everything the controllers need.

Physical parameters are read from the .inp (storage curves, orifice geometry, topology); the
description (typed by :mod:`solver.network.description`) adds what the .inp cannot tell: receiving
waters and weights, delays, inflow measurement points, flow limits, the rule-based baselines,
the figures. A second network is a second TOML file, not new code (``docs/networks.md``).

What the internal model assumes (and :func:`build_network` refuses otherwise): every tank has
a storage curve (constant area, FUNCTIONAL or TABULAR: :mod:`solver.network.curves`) and one outlet,
a rectangular orifice (side or bottom), a rectangular weir (transverse or side flow) or a
pump (curve types 1 to 4), with free outflow, or, uncontrolled, the one conduit draining it;
each outlet drains, through conduits, to another tank or to the treatment plant;
a flow limit applies to the sum of the controlled outflows whose path crosses its link.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from solver.network.build import Builder
from solver.network.description import InvalidDescription, NetworkDescription, parse
from solver.network.types import Network, NetworkError
from solver.swmm import InpError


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

    The description is checked first (:func:`solver.network.description.check`): an invalid one is
    refused with every problem, its key path and line; nothing runs on it.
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
    inp = Path(inp_path) if inp_path else None
    try:
        desc, lines = parse(text, base, inp, source=str(name_or_path))
        return build_network(desc, base, inp, lines)
    except InvalidDescription as exc:
        raise NetworkError(str(exc)) from None
    except InpError as exc:
        raise NetworkError(f"{name_or_path}: {exc}") from exc
