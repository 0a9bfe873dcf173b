"""The SWMM engine and its files, behind one unit boundary (:mod:`solver.swmm.units`: what
crosses it is SI inside): reading a .inp (its sections, events, a copy pointed at one
event; and the typed model with the line of every row, for messages), the engine adapter that
steps a simulation and reads and writes by index, and SWMM's report file.

Nothing here knows what a network description is; :mod:`solver.network` builds on it.
"""

from solver.swmm.engine import (
    Reader,
    SimulationError,
    Swmm,
    SwmmFailure,
    advance,
    open_swmm,
    report_error,
    toolkit,
)
from solver.swmm.inp import (
    Event,
    InpError,
    find_events,
    inp_events,
    inp_text,
    read_sections,
    write_event_copy,
)
from solver.swmm.inpfile import (
    InpModel,
    InpParseError,
    Link,
    LinkKind,
    NodeKind,
    Storage,
    read_inp,
    read_rows,
)
from solver.swmm.report import Report, ReportError, parse_report, read_report
from solver.swmm.units import (
    DEFAULT_FLOW_UNITS,
    DISPLAY,
    OBSERVATION_UNITS,
    RAIN_AMOUNTS,
    SI_UNIT,
    UNITS,
    US_UNITS,
    ModelUnits,
    accepted,
    display_unit,
    factor,
    flow_units_of,
    model_units,
    si_sections,
    to_display,
    units_refusal,
)

__all__ = [
    "DEFAULT_FLOW_UNITS",
    "DISPLAY",
    "OBSERVATION_UNITS",
    "RAIN_AMOUNTS",
    "SI_UNIT",
    "UNITS",
    "accepted",
    "display_unit",
    "factor",
    "to_display",
    "US_UNITS",
    "flow_units_of",
    "model_units",
    "ModelUnits",
    "si_sections",
    "units_refusal",
    "Event",
    "InpError",
    "InpModel",
    "InpParseError",
    "Link",
    "LinkKind",
    "NodeKind",
    "Report",
    "Reader",
    "ReportError",
    "SimulationError",
    "Storage",
    "Swmm",
    "SwmmFailure",
    "advance",
    "find_events",
    "inp_events",
    "inp_text",
    "open_swmm",
    "parse_report",
    "read_inp",
    "read_report",
    "read_rows",
    "read_sections",
    "report_error",
    "toolkit",
    "write_event_copy",
]
