"""PI-XML time series written as a Delft-FEWS import reads them (``pi_timeseries.xsd``: the
header elements in the schema's order, events with date, time, value, flag). The documents say
``version="1.5"``, the first PI version with everything they may use (event ``comment`` 1.3,
``ensembleMemberIndex`` 1.4, ``forecastDate`` 1.5); no ``moduleInstanceId`` (a later, optional
header element: a FEWS import sets its own), so they are valid for 1.5 and every later version.

Forecast rows are period means stamped at the end of their period (type ``mean``), so the
reader (:mod:`.pixml_forecast`) gives back the same rows from the same reference time, which is
written as ``forecastDate``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from xml.etree.ElementTree import Element, SubElement, indent, tostring

import numpy as np

from solver.formats.pixml import PI_NS

MISSING = -999.0
PI_VERSION = "1.5"
_SCHEMA = "http://fews.wldelft.nl/schemas/version1.0/pi-schemas/pi_timeseries.xsd"


@dataclass
class OutSeries:
    location: str
    parameter: str
    units: str
    times: Sequence[datetime]
    values: Sequence[float]  # NaN: written as the missing value
    type: str = "instantaneous"
    step_s: float | None = None  # None: nonequidistant
    member: int | None = None
    forecast: datetime | None = None
    flags: Sequence[str] = field(default_factory=list)
    comments: Sequence[str] = field(default_factory=list)  # per event (PI ``comment``)


def _date(parent: Element, tag: str, t: datetime, tz: float) -> None:
    local = t.astimezone(UTC) + timedelta(hours=tz)
    SubElement(parent, tag, date=local.strftime("%Y-%m-%d"), time=local.strftime("%H:%M:%S"))


def _step(header: Element, step_s: float | None) -> None:
    if step_s is None:
        SubElement(header, "timeStep", unit="nonequidistant")
    else:
        SubElement(header, "timeStep", unit="second", multiplier=f"{step_s:g}")


def series_xml(series: Sequence[OutSeries], time_zone: float = 0.0) -> bytes:
    """A ``<TimeSeries>`` document of ``series`` (times written in ``time_zone`` hours)."""
    root = Element(
        "TimeSeries",
        {
            "xmlns": PI_NS,
            "xmlns:xsi": "http://www.w3.org/2001/XMLSchema-instance",
            "xsi:schemaLocation": f"{PI_NS} {_SCHEMA}",
            "version": PI_VERSION,
        },
    )
    SubElement(root, "timeZone").text = f"{time_zone:.1f}"
    for s in series:
        el = SubElement(root, "series")
        h = SubElement(el, "header")
        SubElement(h, "type").text = s.type
        SubElement(h, "locationId").text = s.location
        SubElement(h, "parameterId").text = s.parameter
        if s.member is not None:
            SubElement(h, "ensembleId").text = "ccmpc"
            SubElement(h, "ensembleMemberIndex").text = str(s.member)
        _step(h, s.step_s)
        times = list(s.times)
        first = times[0] if times else (s.forecast or datetime.now(UTC))
        _date(h, "startDate", first, time_zone)
        _date(h, "endDate", times[-1] if times else first, time_zone)
        if s.forecast is not None:
            _date(h, "forecastDate", s.forecast, time_zone)
        SubElement(h, "missVal").text = f"{MISSING:g}"
        SubElement(h, "units").text = s.units
        flags = list(s.flags) or ["0"] * len(times)
        comments = list(s.comments) or [""] * len(times)
        for t, v, f, c in zip(times, s.values, flags, comments, strict=True):
            local = t.astimezone(UTC) + timedelta(hours=time_zone)
            value = MISSING if math.isnan(float(v)) else float(v)
            attrs = {
                "date": local.strftime("%Y-%m-%d"),
                "time": local.strftime("%H:%M:%S"),
                "value": repr(value),
                "flag": f,
            }
            if c:
                attrs["comment"] = c
            SubElement(el, "event", attrs)
    indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + tostring(root, encoding="utf-8") + b"\n"


def _period_ends(t0: datetime, dt: float, steps: int) -> list[datetime]:
    return [t0 + timedelta(seconds=(k + 1) * dt) for k in range(steps)]


def inflow_pixml(
    reference_time: datetime,
    dt: float,
    names: Sequence[str],
    mean: np.ndarray,
    std: np.ndarray | None = None,
    *,
    time_zone: float = 0.0,
    parameter: str = "inflow",
) -> bytes:
    """An inflow forecast: a ``mean`` series per inflow point (m3/s), and its std series
    (parameter ``<parameter>_std``) when given."""
    ends = _period_ends(reference_time, dt, mean.shape[0])
    out = []
    for i, n in enumerate(names):
        out.append(
            OutSeries(
                n, parameter, "m3/s", ends, mean[:, i].tolist(), "mean", dt, forecast=reference_time
            )
        )
        if std is not None:
            out.append(
                OutSeries(
                    n,
                    f"{parameter}_std",
                    "m3/s",
                    ends,
                    std[:, i].tolist(),
                    "mean",
                    dt,
                    forecast=reference_time,
                )
            )
    return series_xml(out, time_zone)


def rain_pixml(
    reference_time: datetime,
    dt: float,
    gauges: Sequence[str],
    intensity: np.ndarray,
    *,
    time_zone: float = 0.0,
    parameter: str = "rain",
) -> bytes:
    """A rain forecast ``(members, steps, gauges)`` in mm/h; more than one member: an ensemble
    (``ensembleMemberIndex`` 0, 1, ...)."""
    members = intensity.shape[0]
    ends = _period_ends(reference_time, dt, intensity.shape[1])
    out = [
        OutSeries(
            g,
            parameter,
            "mm/h",
            ends,
            intensity[m, :, i].tolist(),
            "mean",
            dt,
            member=m if members > 1 else None,
            forecast=reference_time,
        )
        for m in range(members)
        for i, g in enumerate(gauges)
    ]
    return series_xml(out, time_zone)
