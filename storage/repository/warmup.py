"""The rain before a forecast's issue time, for the warm-up of its run-off."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime

from sqlalchemy import select
from sqlalchemy.orm import Session

from storage.models import Forecast, ForecastKind, Observation


def rain_observations(
    session: Session, network: str, gauges: Sequence[str], since: datetime, before: datetime
) -> list[Observation]:
    """The rain observations of ``gauges`` measured in [since, before), oldest first."""
    stmt = (
        select(Observation)
        .where(Observation.network == network, Observation.quantity == "rain")
        .where(Observation.sensor.in_(list(gauges)))
        .where(Observation.time >= since, Observation.time < before)
        .order_by(Observation.time, Observation.id)
    )
    return list(session.scalars(stmt))


def rain_forecasts_issued(
    session: Session, network: str, since: datetime, before: datetime
) -> list[tuple[int, datetime | None, int, float]]:
    """(id, reference time, steps, dt) of the rain forecasts issued in [since, before), oldest
    issue first (then the one stored first)."""
    stmt = (
        select(Forecast.id, Forecast.reference_time, Forecast.steps, Forecast.dt)
        .where(Forecast.network == network, Forecast.kind == ForecastKind.RAIN)
        .where(Forecast.reference_time >= since, Forecast.reference_time < before)
        .order_by(Forecast.reference_time, Forecast.id)
    )
    return [(int(i), t, int(n), float(d)) for i, t, n, d in session.execute(stmt)]
