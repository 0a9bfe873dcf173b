"""What a run achieved: the KPIs (CSO per structure and receiving water, WWTP volume), the
spill events and volume balance, and the paper-style report tables with their renderers
(Markdown, CSV, JSON, HTML).
"""

from solver.evaluation.accounting import (
    count_events,
    count_spills,
    spill_intervals,
    volume_over_limits,
)
from solver.evaluation.kpi import (
    KPIs,
    compute_kpis,
    cso_percent_change,
    overflow_priority,
    percent_change,
    weighted_cost,
    wwtp_percent_change,
)
from solver.evaluation.report import (
    CSO_CORNER,
    Report,
    Scenario,
    build_report,
    controller_label,
    format_percent,
    format_volume,
    parse_csv,
    to_csv,
    to_html,
    to_markdown,
    write_atomic,
    write_family_results,
)
from solver.evaluation.traces import FAMILIES, GROUPS, PREDICTING, TraceNames

__all__ = [
    "FAMILIES",
    "GROUPS",
    "PREDICTING",
    "TraceNames",
    "CSO_CORNER",
    "KPIs",
    "Report",
    "Scenario",
    "build_report",
    "compute_kpis",
    "controller_label",
    "count_events",
    "count_spills",
    "cso_percent_change",
    "format_percent",
    "format_volume",
    "overflow_priority",
    "parse_csv",
    "percent_change",
    "spill_intervals",
    "volume_over_limits",
    "to_csv",
    "to_html",
    "to_markdown",
    "weighted_cost",
    "write_atomic",
    "write_family_results",
    "wwtp_percent_change",
]
