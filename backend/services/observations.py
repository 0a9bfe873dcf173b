"""Observations: a batch parsed, checked against its network and stored idempotently; lists;
the newest value per sensor; the observed tank volumes the operations loop plans from."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from backend.services.errors import Invalid, NotFound
from solver import formats as uploads
from solver.formats import (
    MAX_SOURCE,
    Sensors,
    parse_observations,
    parse_pixml_observations,
    sensors_of,
)
from solver.network import Network
from storage.models import Observation, Quantity
from storage.repository import observations as obs_repo

TANK_QUANTITIES = (Quantity.DEPTH.value, Quantity.VOLUME.value)
ALL_QUANTITIES = tuple(q.value for q in Quantity)


@dataclass(frozen=True)
class BatchResult:
    counts: obs_repo.Counts
    source: str  # the label the rows were stored with (the batch's own, else the sender)
    sent_by: str  # who sent them (the token's or the ingest source's name)
    layout: str  # "csv" | "json"

    def as_dict(self) -> dict[str, int]:
        return self.counts.as_dict()


@dataclass(frozen=True)
class ObservedVolume:
    """A tank's volume from its newest usable observation."""

    volume: float  # m3, in [0, max_volume] (a reading within the tolerance above full: full)
    time: datetime  # when it was measured
    age_s: float  # seconds before the time asked for
    quantity: str  # "depth" (converted with the tank's storage curve) or "volume"
    value: float  # the observed value itself (m or m3)


@dataclass(frozen=True)
class Latest:
    """The newest observation of one (sensor, quantity), and its age at ``now``."""

    row: Observation
    age_s: float


def sensors(network: Network) -> Sensors:
    """What a batch for ``network`` may name: its tanks (depth, volume); its links (flow): every
    tank's outlet, the inflow points' links and the flow limits' links; its rain gauges."""
    links = [t.orifice.name for t in network.tanks]
    links += [link for w in network.inflows for link in w.links]
    links += [lim.link for lim in network.limits]
    tanks = [(t.name, t.max_depth, t.max_volume) for t in network.tanks]
    return sensors_of(tanks, links, network.gauges)


def _now() -> datetime:
    return datetime.now(UTC)


def store_batch(
    session: Session,
    network: Network,
    *,
    data: bytes,
    media_type: str = "",
    filename: str = "",
    source: str,
    arrived_at: datetime | None = None,
    mapping: uploads.NameMap = uploads.NO_MAP,
    bounds: uploads.TimeBounds = uploads.NO_BOUNDS,
) -> BatchResult:
    """Parse, check and store one batch of ``network``'s observations, and commit.

    ``source`` (who sends it: a token's name) is stored as ``sent_by``, and as the label unless
    the JSON document names its own ``source``; ``arrived_at`` defaults to the wall clock now;
    a measuring time outside ``bounds`` is a problem of its row (the ``[operations]`` bounds:
    ``OperationsSettings.time_bounds``). Raises :class:`Invalid` (``loc`` ``file``) with every
    problem; nothing is stored then. A batch racing another one with the same keys is retried
    once (the second attempt finds the other's rows)."""
    try:
        fmt = uploads.detect_format(data, media_type, filename)
        if fmt not in ("csv", "json", "pi-xml"):  # e.g. NetCDF: a forecast's format only
            why = f"an observation batch is CSV, JSON or PI-XML; this file reads as {fmt}"
            raise Invalid.of([{"msg": why}], "file", why)
        if fmt == "pi-xml":  # the sender's ids through the mapping
            batch, _ = parse_pixml_observations(
                data, sensors=sensors(network), mapping=mapping, bounds=bounds
            )
        else:
            batch = parse_observations(data, sensors=sensors(network), fmt=fmt, bounds=bounds)
    except uploads.UploadError as exc:
        raise Invalid.of([p.to_dict() for p in exc.problems], "file", str(exc)) from exc
    name = (batch.source or source)[:MAX_SOURCE]  # a label: the sender's words
    sent_by = source[:MAX_SOURCE]  # who sent it: never from the batch
    when = arrived_at or _now()
    for attempt in (1, 2):
        try:
            counts = obs_repo.add_observations(
                session, network.name, batch.rows, name, when, sent_by=sent_by
            )
            session.commit()
        except IntegrityError:
            session.rollback()
            if attempt == 2:
                raise
            continue
        except Exception:
            session.rollback()
            raise
        return BatchResult(counts, name, sent_by, batch.layout)
    raise AssertionError("unreachable")


def get_observation(session: Session, observation_id: int) -> Observation:
    obs = obs_repo.get_observation(session, observation_id)
    if obs is None:
        raise NotFound(f"observation {observation_id} does not exist")
    return obs


def latest(
    session: Session,
    network: Network,
    now: datetime,
    quantities: tuple[str, ...] = ALL_QUANTITIES,
) -> list[Latest]:
    """The newest observation of each (sensor, quantity) measured at or before ``now``, sorted
    by sensor and quantity, with its age at ``now``."""
    rows = obs_repo.newest_per_sensor(session, network.name, quantities, until=now)
    out = [Latest(r, (now - r.time).total_seconds()) for r in rows.values()]
    return sorted(out, key=lambda x: (x.row.sensor, x.row.quantity))


def tank_volumes(
    session: Session, network: Network, at: datetime, max_age_s: float
) -> dict[str, ObservedVolume]:
    """Per tank of ``network``: the volume from its newest depth or volume observation
    measured at or before ``at`` and at most ``max_age_s`` before it; tanks without one are
    left out. A depth is converted with the tank's storage curve (``Tank.volume``). When a tank
    has both, the newer measurement is used (at the same time: the volume, which needs no
    conversion). Volumes are clipped to [0, max_volume]."""
    since = at - timedelta(seconds=max_age_s)
    newest = obs_repo.newest_per_sensor(session, network.name, TANK_QUANTITIES, at, since)
    out: dict[str, ObservedVolume] = {}
    for tank in network.tanks:
        depth = newest.get((tank.name, Quantity.DEPTH.value))
        volume = newest.get((tank.name, Quantity.VOLUME.value))
        pick = depth
        if volume is not None and (depth is None or volume.time >= depth.time):
            pick = volume
        if pick is None:
            continue
        v = tank.volume(pick.value) if pick.quantity == Quantity.DEPTH else pick.value
        out[tank.name] = ObservedVolume(
            volume=min(max(v, 0.0), tank.max_volume),
            time=pick.time,
            age_s=(at - pick.time).total_seconds(),
            quantity=pick.quantity,
            value=pick.value,
        )
    return out
