"""What a network is: the description (its typed schema and checks, with the key path and line
of every problem), its outlets, pumps, storage curves and catchments, building a
:class:`Network` from a description and its SWMM model, loading a shipped description by name
(``shipped/*.toml``) or one by path, and drafting a description from any SWMM model.
"""

from solver.network.catchments import (
    Catchments,
    Subcatchment,
    clip_to_box,
    gauge_weights,
    polygon_area,
    read_catchments,
)
from solver.network.curves import constant, functional, tabular
from solver.network.description import Severity, errors, key_lines, resolve_inp
from solver.network.draft import draft_network
from solver.network.draft.delays import measure_delays
from solver.network.load import (
    available_networks,
    build_network,
    check,
    check_text,
    load_network,
)
from solver.network.outlets import SIDEFLOW, Chained, FreeConduit, Orifice, Pump, Weir
from solver.network.safe_rule import full_tank_flow, limit_flows, safe_rule_problems
from solver.network.types import (
    CSOStructure,
    EFDParams,
    FlowLimit,
    Inflow,
    LimitFlow,
    Network,
    NetworkError,
    SafeRule,
    Tank,
    Weights,
)

__all__ = [
    "CSOStructure",
    "Catchments",
    "Chained",
    "EFDParams",
    "FlowLimit",
    "FreeConduit",
    "Inflow",
    "LimitFlow",
    "Network",
    "NetworkError",
    "Orifice",
    "Pump",
    "SIDEFLOW",
    "SafeRule",
    "Severity",
    "Subcatchment",
    "Tank",
    "Weights",
    "Weir",
    "available_networks",
    "build_network",
    "check",
    "check_text",
    "clip_to_box",
    "constant",
    "draft_network",
    "errors",
    "full_tank_flow",
    "functional",
    "gauge_weights",
    "key_lines",
    "limit_flows",
    "load_network",
    "measure_delays",
    "polygon_area",
    "read_catchments",
    "resolve_inp",
    "safe_rule_problems",
    "tabular",
]
