"""A SWMM model in other flow units than CMS is refused, never misread: SWMM reads every
length of a CFS, GPM or MGD model in ft and every volume in ft3 (and a model without FLOW_UNITS
in CFS), and gives the flows of an LPS model in L/s; read as m3 and m3/s, a tank of 28,270 ft3
would have been taken for 28,270 m3."""

from __future__ import annotations

from pathlib import Path

import pytest

from solver.network import NetworkError, build_network, check, draft_network, load_network
from solver.network.description import parse
from solver.swmm import flow_units_of, read_inp, read_sections

THETA_TOML = (Path(__file__).resolve().parents[2] / "solver/network/shipped/theta.toml").read_text()


def _theta_in(tmp_path: Path, units: str | None) -> Path:
    """pystorms' theta (CMS) with FLOW_UNITS set to ``units`` (None: the line removed)."""
    inp = Path(load_network("theta").inp_path)
    lines = []
    for line in inp.read_text().splitlines():
        if line.split()[:1] == ["FLOW_UNITS"]:
            if units is None:
                continue
            line = f"FLOW_UNITS           {units}"
        lines.append(line)
    out = tmp_path / "theta_us.inp"
    out.write_text("\n".join(lines) + "\n")
    desc = tmp_path / "theta_us.toml"
    text = THETA_TOML.replace('inp = "pystorms:theta"', f'inp = "{out.name}"')
    assert text != THETA_TOML  # the shipped description names its model this way
    desc.write_text(text)
    return desc


@pytest.mark.parametrize("units", ["CFS", "GPM", "MGD", "LPS", "MLD", None])
def test_a_us_model_is_refused_by_check_and_load(tmp_path: Path, units: str | None) -> None:
    desc = _theta_in(tmp_path, units)
    problems = [p for p in check(desc) if p.severity.name == "ERROR"]
    [unit] = [p for p in problems if p.path == "inp"]
    assert f"flow units are {units or 'CFS'}" in unit.message
    assert "CMS only" in unit.message and unit.allowed == "a model with FLOW_UNITS CMS"
    if units in (None, "CFS", "GPM", "MGD"):
        assert "volumes in ft3" in unit.message
    with pytest.raises(NetworkError, match=f"flow units are {units or 'CFS'}"):
        load_network(str(desc))


def test_the_builder_refuses_a_us_model_without_check(tmp_path: Path) -> None:
    """The build itself refuses, for callers that skip the check: theta's valid description
    built on the CFS copy of its model."""
    _theta_in(tmp_path, "CFS")
    shipped = Path(load_network("theta").inp_path).parent
    parsed, lines = parse(THETA_TOML, shipped, None)
    with pytest.raises(NetworkError, match="flow units are CFS"):
        build_network(parsed, shipped, tmp_path / "theta_us.inp", lines)


def test_a_cms_model_passes_and_the_default_is_swmms(tmp_path: Path) -> None:
    assert not [p for p in check(_theta_in(tmp_path, "CMS")) if p.path == "inp"]
    inp = tmp_path / "theta_us.inp"
    assert flow_units_of(read_sections(inp)) == "CMS"
    _theta_in(tmp_path, None)
    assert flow_units_of(read_sections(inp)) == "CFS"  # SWMM 5's default
    assert read_inp(inp).us_units


def test_the_draft_of_a_us_model_says_it_cannot(tmp_path: Path) -> None:
    _theta_in(tmp_path, "CFS")
    draft = draft_network(tmp_path / "theta_us.inp")
    assert any("flow units are CFS" in c and "ft3" in c for c in draft.cannot)
