"""SWMM models written for the tests of ``network init`` and ``network check``: the test
networks with their outlets reached through a conduit, and a pump into a dead end."""

from __future__ import annotations

import importlib.util
from pathlib import Path

DATA = Path(__file__).parent / "data"


def pyswmm_model(name: str) -> Path:
    """One of pyswmm's test models (pyswmm/tests/data/<name>.inp)."""
    spec = importlib.util.find_spec("pyswmm")
    assert spec is not None and spec.submodule_search_locations
    return Path(spec.submodule_search_locations[0]) / "tests" / "data" / f"{name}.inp"


def _edit(text: str, edits: tuple[tuple[str, str], ...]) -> str:
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    return text


def weirtank_chained(folder: Path) -> Path:
    """weirtank with both outlets reached through a conduit: T1 -> C4 -> J4 -> weir W1, and
    T2 -> C3 -> J3 -> orifice O2 (T1 keeps its overflow weir OW1 beside the conduit)."""
    text = _edit(
        (DATA / "weirtank.inp").read_text(),
        (
            ("O2      T2   J2  SIDE", "O2      J3   J2  SIDE"),
            ("W1      T1   J1    TRANSVERSE", "W1      J4   J1    TRANSVERSE"),
            ("[OUTFALLS]", "J3  92.8  2.7  0  0  0\nJ4  97.9  3.1  0  0  0\n\n[OUTFALLS]"),
            ("[ORIFICES]", "C3 T2 J3 10 0.013 0 0 0 0\nC4 T1 J4 10 0.013 0 0 0 0\n\n[ORIFICES]"),
            (
                "[CURVES]",
                "C3  CIRCULAR  1.0  0  0  0  1\nC4  RECT_CLOSED  3.0  1.5  0  0  1\n\n[CURVES]",
            ),
        ),
    )
    out = folder / "chained.inp"
    out.write_text(text)
    return out


def pumptank_chained(folder: Path) -> Path:
    """pumptank with its pump P1 reached from T1 through conduit C5 (T1 -> C5 -> J5 -> P1)."""
    text = _edit(
        (DATA / "pumptank.inp").read_text(),
        (
            ("P1      T1   J1 PC1", "P1      J5   J1 PC1"),
            ("[OUTFALLS]", "J5  94.8  3.5  0  0  0\n\n[OUTFALLS]"),
            ("[PUMPS]", "C5  T1  J5  10  0.013  0  0  0  0\n\n[PUMPS]"),
            ("[CURVES]", "C5  CIRCULAR  1.0  0  0  0  1\n\n[CURVES]"),
        ),
    )
    out = folder / "pumpchained.inp"
    out.write_text(text)
    return out


def pump_into_dead_end(folder: Path) -> Path:
    """pyswmm's model_storage_pump in CMS: pump P1 fills storage SU1, which nothing drains."""
    text = _edit(
        pyswmm_model("model_storage_pump").read_text(),
        (("FLOW_UNITS           CFS", "FLOW_UNITS           CMS"),),
    )
    out = folder / "deadend.inp"
    out.write_text(text)
    return out


def relabelled_cms(name: str, folder: Path) -> Path:
    """pystorms' US network ``name`` with FLOW_UNITS CMS: its structure (the issue's failures:
    gamma's tabular tanks, epsilon's weirs after a conduit and an inflow at weir ISD009), its
    numbers read as SI (they are ft and cfs: for the structure only)."""
    spec = importlib.util.find_spec("pystorms")
    assert spec is not None and spec.submodule_search_locations
    src = Path(spec.submodule_search_locations[0]) / "networks" / f"{name}.inp"
    text = _edit(src.read_text(), (("FLOW_UNITS           CFS", "FLOW_UNITS           CMS"),))
    out = folder / f"{name}_cms.inp"
    out.write_text(text)
    return out
