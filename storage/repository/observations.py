"""Observations: measured tank levels, flows and rain intensities, one row per sensor, quantity
and time (see :class:`storage.models.Observation`), and every value each was sent with (its
revisions, :class:`storage.models.ObservationRevision`)."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any, Protocol

from sqlalchemy import Select, func, select
from sqlalchemy.orm import Session

from storage.models import Observation, ObservationRevision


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
        select(Observation)
        .join(
            sub,
            (Observation.sensor == sub.c.sensor)
            & (Observation.quantity == sub.c.quantity)
            & (Observation.time == sub.c.time),
        )
        .where(Observation.network == network)
    )
    return {(r.sensor, r.quantity): r for r in rows}


# --- storing a batch, listing ---------------------------------------------------------------------


class NewObservation(Protocol):
    """What :func:`add_observations` stores of one observation (value in SI units)."""

    @property
    def sensor(self) -> str: ...
    @property
    def quantity(self) -> str: ...
    @property
    def time(self) -> datetime: ...
    @property
    def value(self) -> float: ...
    @property
    def unit(self) -> str: ...  # the SI unit of ``value``
    @property
    def sent_value(self) -> float: ...
    @property
    def sent_unit(self) -> str: ...


@dataclass(frozen=True)
class Counts:
    """What a batch did: new rows, rows already stored with the same value, rows revised."""

    stored: int = 0
    unchanged: int = 0
    revised: int = 0

    def as_dict(self) -> dict[str, int]:
        return {"stored": self.stored, "unchanged": self.unchanged, "revised": self.revised}


def _utc(t: datetime) -> datetime:
    return t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)


def add_observations(
    session: Session,
    network: str,
    rows: Iterable[NewObservation],
    source: str,
    arrived_at: datetime,
    sent_by: str = "",
) -> Counts:
    """Store a batch, idempotent by (network, sensor, quantity, time): a key already stored
    with the same (SI) value is left as it is (``unchanged``); with another value that value is
    a new revision (an :class:`ObservationRevision` row: value, units, value as sent, source,
    sender, arrival time) and the observation's value in force, and ``revised`` is counted up.
    Every new observation gets its revision 0. One select of the keys already stored, then
    inserts and updates (flushed; the caller commits). Rows must have one (sensor, quantity,
    time) each (the parser drops repeats)."""
    batch = list(rows)
    if not batch:
        return Counts()
    existing = _existing(session, network, batch)
    stored = unchanged = revised = 0
    changed: list[Observation] = []  # new rows and revised ones: each gets a revision
    for obs in batch:
        key = (obs.sensor, obs.quantity, _utc(obs.time))
        row = existing.get(key)
        if row is None:
            row = Observation(
                network=network,
                sensor=obs.sensor,
                quantity=obs.quantity,
                time=key[2],
                value=float(obs.value),
                unit=obs.unit,
                sent_value=float(obs.sent_value),
                sent_unit=obs.sent_unit,
                arrived_at=arrived_at,
                source=source,
                sent_by=sent_by,
                revised=0,
            )
            session.add(row)
            changed.append(row)
            stored += 1
        elif row.value == float(obs.value):
            unchanged += 1
        else:
            row.value, row.unit = float(obs.value), obs.unit
            row.sent_value, row.sent_unit = float(obs.sent_value), obs.sent_unit
            row.arrived_at, row.source, row.sent_by = arrived_at, source, sent_by
            row.revised += 1
            changed.append(row)
            revised += 1
    session.flush()  # the new rows' ids
    session.add_all(
        ObservationRevision(
            observation_id=row.id,
            revision=row.revised,
            value=row.value,
            unit=row.unit,
            sent_value=row.sent_value,
            sent_unit=row.sent_unit,
            arrived_at=row.arrived_at,
            source=row.source,
            sent_by=row.sent_by,
        )
        for row in changed
    )
    session.flush()
    return Counts(stored, unchanged, revised)


def in_force(
    session: Session, observations: Iterable[Observation]
) -> dict[int, ObservationRevision]:
    """The revision in force (the newest) of each observation, by observation id; an
    observation stored without a revision row (inserted around the repository) is left out."""
    ids = sorted({o.id for o in observations})
    if not ids:
        return {}
    newest = (
        select(func.max(ObservationRevision.id))
        .where(ObservationRevision.observation_id.in_(ids))
        .group_by(ObservationRevision.observation_id)
    )
    rows = session.scalars(select(ObservationRevision).where(ObservationRevision.id.in_(newest)))
    return {r.observation_id: r for r in rows}


def revisions(session: Session, observation_id: int) -> list[ObservationRevision]:
    """Every revision of one observation, the first first (the last is the one in force)."""
    stmt = (
        select(ObservationRevision)
        .where(ObservationRevision.observation_id == observation_id)
        .order_by(ObservationRevision.revision)
    )
    return list(session.scalars(stmt))


def revisions_by_id(
    session: Session, ids: Iterable[int]
) -> dict[int, tuple[ObservationRevision, Observation]]:
    """Revisions by their id, each with its observation (sensor, quantity, time)."""
    wanted = sorted(set(ids))
    if not wanted:
        return {}
    stmt = (
        select(ObservationRevision, Observation)
        .join(Observation, Observation.id == ObservationRevision.observation_id)
        .where(ObservationRevision.id.in_(wanted))
    )
    return {rev.id: (rev, obs) for rev, obs in session.execute(stmt)}


def get_observation(session: Session, observation_id: int) -> Observation | None:
    return session.get(Observation, observation_id)


def _existing(
    session: Session, network: str, batch: list[NewObservation]
) -> dict[tuple[str, str, datetime], Observation]:
    """The stored rows of the batch's keys (one query over its sensors and time span)."""
    keys = {(o.sensor, o.quantity, _utc(o.time)) for o in batch}
    times = [k[2] for k in keys]
    stmt = select(Observation).where(
        Observation.network == network,
        Observation.sensor.in_({k[0] for k in keys}),
        Observation.quantity.in_({k[1] for k in keys}),
        Observation.time >= min(times),
        Observation.time <= max(times),
    )
    out: dict[tuple[str, str, datetime], Observation] = {}
    for row in session.scalars(stmt):
        key = (row.sensor, row.quantity, _utc(row.time))
        if key in keys:
            out[key] = row
    return out


def observations_query(
    *,
    network: str | None = None,
    sensor: str | None = None,
    quantity: str | None = None,
    since: datetime | None = None,
    until: datetime | None = None,
) -> Select[Any]:
    """Observations, newest measurement first (then the newest row), for
    :func:`storage.repository.common.page`; ``since`` and ``until`` bound the measuring time
    (both inclusive)."""
    stmt = select(Observation)
    if network is not None:
        stmt = stmt.where(Observation.network == network)
    if sensor is not None:
        stmt = stmt.where(Observation.sensor == sensor)
    if quantity is not None:
        stmt = stmt.where(Observation.quantity == quantity)
    if since is not None:
        stmt = stmt.where(Observation.time >= since)
    if until is not None:
        stmt = stmt.where(Observation.time <= until)
    return stmt.order_by(Observation.time.desc(), Observation.id.desc())
