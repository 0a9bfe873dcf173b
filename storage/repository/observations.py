"""Observations: measured tank levels, flows and rain intensities, one row per sensor, quantity
and time (see :class:`storage.models.Observation`)."""

from __future__ import annotations

from collections.abc import Iterable
from datetime import datetime

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from storage.models import Observation


def newest_per_sensor(
    session: Session,
    network: str,
    quantities: Iterable[str],
    until: datetime,
    since: datetime | None = None,
) -> dict[tuple[str, str], Observation]:
    """The newest observation of each (sensor, quantity) of ``network`` measured at or before
    ``until`` (and at or after ``since``, if given), by (sensor, quantity)."""
    qs = list(quantities)
    newest = (
        select(
            Observation.sensor,
            Observation.quantity,
            func.max(Observation.time).label("time"),
        )
        .where(
            Observation.network == network,
            Observation.quantity.in_(qs),
            Observation.time <= until,
        )
        .group_by(Observation.sensor, Observation.quantity)
    )
    if since is not None:
        newest = newest.where(Observation.time >= since)
    sub = newest.subquery()
    rows = session.scalars(
        select(Observation).join(
            sub,
            (Observation.sensor == sub.c.sensor)
            & (Observation.quantity == sub.c.quantity)
            & (Observation.time == sub.c.time),
        ).where(Observation.network == network)
    )
    return {(r.sensor, r.quantity): r for r in rows}
