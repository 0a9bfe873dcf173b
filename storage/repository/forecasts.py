"""Forecasts: stored once per content, with the inflow forecast derived from a rain one."""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Mapping
from datetime import datetime
from typing import Any

import numpy as np
from sqlalchemy import Select, select
from sqlalchemy.orm import Session

from storage.arrays import from_bytes, to_bytes
from storage.models import Forecast, ForecastKind


class OtherNetwork(ValueError):
    """The file is already stored as a forecast of another network."""


def content_hash(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def add_forecast(
    session: Session,
    *,
    raw: bytes,
    source: str,
    kind: str,
    inflows: Iterable[str],
    mean: np.ndarray,
    std: np.ndarray,
    dt: float,
    name: str = "",
    media_type: str = "",
    reference_time: datetime | None = None,
    meta: Mapping[str, Any] | None = None,
    members: np.ndarray | None = None,
    parent_id: int | None = None,
    network: str = "astlingen",
) -> tuple[Forecast, bool]:
    """Store a parsed forecast beside its raw file; an identical file is not stored twice.

    Returns ``(forecast, created)``; ``created`` is False when a forecast with the same content
    hash already exists (that one is returned). The same file stored for another network is
    refused (:class:`OtherNetwork` naming that network): a forecast belongs to one network.
    """
    digest = content_hash(raw)
    existing = session.scalar(select(Forecast).where(Forecast.content_hash == digest))
    if existing is not None:
        if existing.network != network:
            raise OtherNetwork(
                f"this file is already stored as forecast {existing.id} of network "
                f"{existing.network!r}, not {network!r}"
            )
        return existing, False
    mean = np.asarray(mean, dtype=float)
    std = np.asarray(std, dtype=float)
    names = list(inflows)
    if mean.shape != std.shape or mean.ndim != 2 or mean.shape[1] != len(names):
        raise ValueError(
            f"mean {mean.shape} and std {std.shape} must both be (steps, {len(names)})"
        )
    fc = Forecast(
        source=source,
        kind=kind,
        name=name,
        content_hash=digest,
        raw=raw,
        media_type=media_type,
        reference_time=reference_time,
        dt=float(dt),
        steps=int(mean.shape[0]),
        inflows=names,
        mean=to_bytes(mean),
        std=to_bytes(std),
        meta=dict(meta or {}),
        members=to_bytes(np.asarray(members, dtype=float)) if members is not None else None,
        parent_id=parent_id,
        network=network,
    )
    session.add(fc)
    session.flush()
    return fc, True


def forecast_arrays(fc: Forecast) -> tuple[np.ndarray, np.ndarray]:
    return from_bytes(fc.mean), from_bytes(fc.std)


def forecast_members(fc: Forecast) -> np.ndarray | None:
    """A rain ensemble's members, (members, steps, gauges); None for a single forecast."""
    return from_bytes(fc.members) if fc.members is not None else None


def get_forecast(session: Session, forecast_id: int) -> Forecast | None:
    return session.get(Forecast, forecast_id)


def newest_forecast(
    session: Session, kind: str = ForecastKind.INFLOW, network: str | None = None
) -> Forecast | None:
    """The forecast of ``kind`` stored last (of ``network``; None: of any network)."""
    stmt = select(Forecast).where(Forecast.kind == kind)
    if network is not None:
        stmt = stmt.where(Forecast.network == network)
    return session.scalar(stmt.order_by(Forecast.id.desc()).limit(1))


def newest_issued(
    session: Session, kind: str = ForecastKind.INFLOW, network: str | None = None
) -> Forecast | None:
    """The newest forecast by issue (reference) time; of two issued at the same time, the one
    stored last (a re-issue). A forecast that arrives late with an older time is not newer.
    ``network``: only that network's forecasts (None: any network's)."""
    stmt = select(Forecast).where(Forecast.kind == kind, Forecast.reference_time.is_not(None))
    if network is not None:
        stmt = stmt.where(Forecast.network == network)
    return session.scalar(
        stmt.order_by(Forecast.reference_time.desc(), Forecast.id.desc()).limit(1)
    )


def issue_times(session: Session, forecast_ids: list[int]) -> dict[int, datetime | None]:
    """Each forecast's issue (reference) time, by id (one query for a page of plans)."""
    if not forecast_ids:
        return {}
    stmt = select(Forecast.id, Forecast.reference_time).where(Forecast.id.in_(set(forecast_ids)))
    return {int(i): t for i, t in session.execute(stmt)}


def derived_forecast(session: Session, parent_id: int) -> Forecast | None:
    """The (first) inflow forecast computed from rain forecast ``parent_id``."""
    return session.scalar(
        select(Forecast).where(Forecast.parent_id == parent_id).order_by(Forecast.id).limit(1)
    )


def forecasts_query(
    *,
    kind: str | None = None,
    source: str | None = None,
    created_after: datetime | None = None,
    created_before: datetime | None = None,
    network: str | None = None,
) -> Select[Any]:
    """Forecasts, newest first, for :func:`storage.repository.page`."""
    stmt = select(Forecast)
    if network is not None:
        stmt = stmt.where(Forecast.network == network)
    if kind is not None:
        stmt = stmt.where(Forecast.kind == kind)
    if source is not None:
        stmt = stmt.where(Forecast.source == source)
    if created_after is not None:
        stmt = stmt.where(Forecast.created_at >= created_after)  # UTCDateTime converts
    if created_before is not None:
        stmt = stmt.where(Forecast.created_at < created_before)
    return stmt.order_by(Forecast.id.desc())
