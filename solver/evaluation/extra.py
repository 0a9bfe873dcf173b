"""The tables a report carries beside the paper's CSO and WWTP tables.

- ``balance``: the volume balance of each run (:func:`solver.evaluation.accounting.mass_balance`):
  the CSO of the structures, the other flooded nodes (Astlingen: J15, J1), the total spill, the
  water stored at the end, the WWTP, other outflow and losses against the inflow, the residual
  and SWMM's own continuity error; only when a scenario's KPIs carry SWMM's continuity.
- ``spills``: spill events per structure under the 12/24 rule and hours spilled
  (:mod:`solver.evaluation.accounting`); only when a scenario's KPIs carry them.
- ``floor``: with a floor (m3 of total CSO, :mod:`solver.studies.limit`), each column's distance to
  it, in m3 and in percent of the floor.

A report of KPIs without these (made by hand, or stored before they were kept) has only the
paper's two tables, rendered as before.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from solver.evaluation.accounting import SPILL_THRESHOLD, MassBalance
from solver.evaluation.kpi import KPIs
from solver.evaluation.tables import Row, RowKind, Scenario, Table

TO_FLOOR, TO_FLOOR_PCT, FLOOR = "To floor", "To floor %", "Floor"


def _values(
    items: Sequence[Scenario], get: Callable[[KPIs], float | None]
) -> tuple[float | None, ...]:
    return tuple(None if s.kpis is None else get(s.kpis) for s in items)


_BALANCE: tuple[tuple[str, RowKind, Callable[[MassBalance], float]], ...] = (
    ("CSO (structures)", "volume", lambda m: m.cso),
    ("Other flooding", "volume", lambda m: m.other_flooding),
    ("Total spill", "volume", lambda m: m.total_spill),
    ("Stored at end", "volume", lambda m: m.stored_end),
    ("WWTP", "volume", lambda m: m.wwtp),
    ("Other outflow", "volume", lambda m: m.other_outflow),
    ("Losses", "volume", lambda m: m.losses),
    ("Inflow", "volume", lambda m: m.inflow),
    ("Residual", "volume", lambda m: m.residual),
    ("Residual %", "pct", lambda m: m.residual_pct),
    ("SWMM continuity error %", "pct", lambda m: m.continuity_error_pct),
)


def balance_table(items: Sequence[Scenario]) -> Table | None:
    balances = [None if s.kpis is None else s.kpis.mass_balance() for s in items]
    if all(b is None for b in balances):
        return None
    rows = tuple(
        Row(label, kind, tuple(None if b is None else float(get(b)) for b in balances))
        for label, kind, get in _BALANCE
    )
    columns = tuple(s.label for s in items)
    return Table("balance", "Volume balance (m3)", "", columns, rows)


def _entry(mapping: str, key: str) -> Callable[[KPIs], float | None]:
    def get(k: KPIs) -> float | None:
        d: dict[str, float] = getattr(k, mapping)
        return d.get(key)

    return get


def spills_table(items: Sequence[Scenario]) -> Table | None:
    if not any(s.kpis is not None and s.kpis.spill_events for s in items):
        return None
    labels: dict[str, None] = {}
    for s in items:
        if s.kpis is not None:
            labels.update(dict.fromkeys(s.kpis.spill_events))
    rows: list[Row] = []
    for lb in labels:
        rows.append(Row(lb, "count", _values(items, _entry("spill_events", lb))))
    rows.append(Row("Events", "count", _values(items, lambda k: sum(k.spill_events.values()))))
    for lb in labels:
        rows.append(Row(f"{lb} h", "hours", _values(items, _entry("spill_hours", lb))))
    rows.append(Row("Hours", "hours", _values(items, lambda k: sum(k.spill_hours.values()))))
    title = f"Spill events (12/24 rule) and hours spilled (spilling: > {SPILL_THRESHOLD:g} m3/s)"
    columns = tuple(s.label for s in items)
    return Table("spills", title, "Structure", columns, tuple(rows))


def floor_table(items: Sequence[Scenario], floor: float) -> Table:
    """Each column's total CSO against the floor: ``total - floor`` and its percent of it."""
    rows = (
        Row(FLOOR, "volume", tuple(float(floor) for _ in items)),
        Row(TO_FLOOR, "volume", _values(items, lambda k: k.total - floor)),
        Row(
            TO_FLOOR_PCT,
            "pct",
            _values(items, lambda k: 100.0 * (k.total - floor) / floor if floor else None),
        ),
    )
    columns = tuple(s.label for s in items)
    return Table("floor", "Total CSO against the floor (m3)", "", columns, rows)


def extra_tables(items: Sequence[Scenario], floor: float | None = None) -> tuple[Table, ...]:
    out = [t for t in (balance_table(items), spills_table(items)) if t is not None]
    if floor is not None:
        out.append(floor_table(items, floor))
    return tuple(out)
