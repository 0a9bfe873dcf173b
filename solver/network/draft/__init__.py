"""Drafting a network description (the TOML of :mod:`solver.network`) from any SWMM 5 model.

``draft_network(inp) -> Draft``; ``Draft.to_toml()`` and ``Draft.summary()``. How well the
drafted delays predict is measured by :func:`solver.network.draft.delays.measure_delays`.
"""

from solver.network.draft.draft import Draft, InflowDraft, TankDraft, draft_network
from solver.swmm import InpModel, InpParseError, read_inp

__all__ = [
    "Draft",
    "InflowDraft",
    "InpModel",
    "InpParseError",
    "TankDraft",
    "draft_network",
    "read_inp",
]
