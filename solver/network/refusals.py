"""What the builder refuses in a description that fails the schema elsewhere (for ``network
check`` and loading: every problem at once, not the first): each tank, inflow and limit is read
as far as its keys allow and taken through :class:`solver.network.build.Builder`."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from solver.network.build import Builder, Loc
from solver.network.description import NetworkDescription, Problem, Severity
from solver.network.description.schema import InflowSpec, LimitSpec, TankSpec, WeightsSpec
from solver.network.types import NetworkError

if TYPE_CHECKING:
    from solver.network.description.checks import Parts


def _raw_item(parts: Parts, key: str, i: int) -> dict[str, Any]:
    items = parts.raw.get(key)
    item = items[i] if isinstance(items, list) and i < len(items) else None
    return item if isinstance(item, dict) else {}


def _strings(value: Any) -> list[str] | None:
    return value if isinstance(value, list) and all(isinstance(v, str) for v in value) else None


def _lenient_tank(parts: Parts, i: int) -> TankSpec | None:
    """Tank ``i`` as far as the builder needs it, when other keys of it fail the schema: its
    name and outlet as written, ``controlled`` as written or else true (an unknown one refuses
    no limit), the rest neutral."""
    raw = _raw_item(parts, "tanks", i)
    name, orifice, controlled = raw.get("name"), raw.get("orifice"), raw.get("controlled")
    if not isinstance(name, str) or not (orifice is None or isinstance(orifice, str)):
        return None
    return TankSpec.model_construct(
        name=name,
        orifice=orifice,
        controlled=controlled if isinstance(controlled, bool) else True,
        receiving="",
        overflow_weight=0.0,
        delay=0,
        model_beta=None,
        model_error=None,
        slack_weight=None,
    )


def _lenient_inflow(parts: Parts, i: int) -> InflowSpec | None:
    raw = _raw_item(parts, "inflows", i)
    links, subs = _strings(raw.get("links", [])), _strings(raw.get("subcatchments", []))
    if links is None or subs is None or not isinstance(raw.get("name", ""), str):
        return None
    return InflowSpec.model_construct(
        name=str(raw.get("name", "")), links=links, subcatchments=subs, delay=0
    )


def _lenient_limit(parts: Parts, i: int) -> LimitSpec | None:
    link = _raw_item(parts, "limits", i).get("link")
    return LimitSpec.model_construct(link=link, max_flow=1.0) if isinstance(link, str) else None


def model_problems(
    parts: Parts, base: Path, inp_path: Path | None, lines: dict[Loc, int], found: list[Problem]
) -> list[Problem]:
    """What the builder refuses in a description whose other problems are ``found``: every
    tank, inflow and limit is built as far as its keys allow (a tank whose ``controlled`` or
    ``receiving`` is wrong is still followed from its outlet), each refusal a problem with its
    key path and line. Left out: an item whose keys the builder reads have a problem found
    already (a tank's name or outlet, an inflow's links), and everything when the model
    cannot be read."""
    errs = {p.path for p in found if p.severity is Severity.ERROR}
    if "inp" in errs or (parts.inp is None and inp_path is None):
        return []

    def blocked(key: str, i: int, fields: tuple[str, ...]) -> bool:
        root = f"{key}[{i}]"
        return any(e == root or any(e.startswith(f"{root}.{f}") for f in fields) for e in errs)

    stub = NetworkDescription.model_construct(
        name=str(parts.raw.get("name", "network")),
        inp=parts.inp or "",
        wwtp_outfall=parts.wwtp_outfall or "",
        gauges=[g for g in parts.gauges if g],
        event_series=parts.event_series,
        default_event=parts.default_event,
        dt=0.0,
        weights=WeightsSpec.model_construct(
            river_creek_flow=0.0, wwtp_flow=0.0, roughness=0.0, slack=0.0
        ),
        tanks=[],
    )
    try:
        b = Builder(stub, base, inp_path, lines)
    except (NetworkError, OSError):
        return []
    names = set(parts.names("tanks"))
    tanks = [
        (i, spec)
        for i, t in enumerate(parts.tanks)
        if not blocked("tanks", i, ("name", "orifice"))
        and (spec := t or _lenient_tank(parts, i)) is not None
    ]
    ends = parts.wwtp_outfall is not None and "wwtp_outfall" not in errs
    built = b.tanks(tanks, names, ends=ends and len(tanks) == len(parts.tanks))
    inflows = [
        (i, fspec)
        for i, f in enumerate(parts.inflows)
        if not blocked("inflows", i, ("links", "subcatchments"))
        and (fspec := f or _lenient_inflow(parts, i)) is not None
    ]
    b.inflows(inflows, names)
    limits = [
        (i, lspec)
        for i, x in enumerate(parts.limits)
        if not blocked("limits", i, ("link",))
        and (lspec := x or _lenient_limit(parts, i)) is not None
    ]
    b.limits(limits, built, complete=len(built) == len(parts.tanks))
    if parts.event_series is None:
        b.events()
    paths = {p.path for p in found}
    return [e.problem for e in b.problems if e.problem.path not in paths]
