"""Named leases shared by service instances on one database (see :class:`storage.models.Lease`).

:func:`take` is one atomic ``UPDATE ... WHERE name = ? AND (expires_at < now OR holder = me)``
(or the first ``INSERT``), so of several instances asking at once exactly one holds the lease;
it works the same on SQLite and PostgreSQL. Times are the instances' wall clocks (UTC): keep
them in sync (NTP); a lease's length should be far above their skew.
"""

from __future__ import annotations

from collections.abc import Iterable
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import delete, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from storage.models import Lease, utcnow

INSTANCE = "instance:"  # the prefix of an instance's own lease: "instance:<id>"


def take(
    session: Session, name: str, holder: str, ttl_s: float, now: datetime | None = None
) -> bool:
    """Take or renew lease ``name`` for ``holder`` for ``ttl_s`` seconds; True if it holds it."""
    now = now or utcnow()
    until = now + timedelta(seconds=ttl_s)
    res: Any = session.execute(
        update(Lease)
        .where(Lease.name == name, (Lease.expires_at < now) | (Lease.holder == holder))
        .values(holder=holder, expires_at=until, renewed_at=now)
        .execution_options(synchronize_session=False)
    )
    if res.rowcount == 1:
        return True
    if session.get(Lease, name) is not None:
        return False  # held by another, not expired
    try:
        with session.begin_nested():
            session.add(Lease(name=name, holder=holder, expires_at=until, renewed_at=now))
    except IntegrityError:  # another instance inserted it first
        return False
    return True


def take_over(
    session: Session, name: str, old: str, holder: str, ttl_s: float, now: datetime | None = None
) -> bool:
    """Take lease ``name`` from holder ``old`` whatever its expiry (``old`` is known to be gone);
    False if somebody else holds it by now."""
    now = now or utcnow()
    res: Any = session.execute(
        update(Lease)
        .where(Lease.name == name, Lease.holder == old)
        .values(holder=holder, expires_at=now + timedelta(seconds=ttl_s), renewed_at=now)
        .execution_options(synchronize_session=False)
    )
    return bool(res.rowcount == 1)


def release(session: Session, name: str, holder: str) -> None:
    """Give lease ``name`` up (if ``holder`` holds it): another may take it at once."""
    session.execute(delete(Lease).where(Lease.name == name, Lease.holder == holder))


def holder_of(session: Session, name: str, now: datetime | None = None) -> str | None:
    """Who holds lease ``name`` now (None: nobody, or it expired)."""
    lease = session.get(Lease, name)
    if lease is None or lease.expires_at < (now or utcnow()):
        return None
    return lease.holder


def live_instances(session: Session, ids: Iterable[str], now: datetime | None = None) -> set[str]:
    """Those of instance ``ids`` whose instance lease has not expired."""
    names = [INSTANCE + i for i in set(ids)]
    if not names:
        return set()
    rows = session.scalars(
        select(Lease.name).where(Lease.name.in_(names), Lease.expires_at >= (now or utcnow()))
    )
    return {n.removeprefix(INSTANCE) for n in rows}
