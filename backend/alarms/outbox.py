"""The outbox: messages are stored (``deliveries``) in the transaction that caused them and
sent afterwards by the :class:`Dispatcher`, with retries and exponential backoff.

A message is queued once per target and event (``alarm:12:raised``, ``step:345``); each attempt
is claimed by an atomic UPDATE, so two dispatchers on one database never send one attempt
twice. The dispatcher also runs the watchdog that raises "loop_not_running".

Times: the outbox's (``next_attempt_at``, ``sent_at``) are wall time; the watchdog compares the
newest control step with the service clock (``now``), which a replay clock may set.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from backend.alarms.email import send_email
from backend.alarms.settings import EmailTarget, WebhookTarget
from backend.alarms.webhook import SendError, send_webhook
from backend.config import Settings
from backend.periodic import Periodic
from storage.models import Delivery, utcnow
from storage.repository import alarms as alarm_repo

log = logging.getLogger("ccmpc.alarms")
AnyTarget = WebhookTarget | EmailTarget
Clock = Callable[[], datetime]
#: a claimed attempt may take this long past the target's timeout before it is due again
LEASE_MARGIN_S = 60.0


def enqueue(
    session: Session,
    targets: Sequence[AnyTarget],
    event: str,
    kind: str,
    payload: dict[str, Any],
    now: datetime | None = None,
) -> list[Delivery]:
    """Queue ``payload`` for every target subscribed to ``kind`` ("alarms", "settings") that
    does not have ``event`` queued yet; the new rows (the caller commits)."""
    at = now or utcnow()
    out = []
    for target in targets:
        if not target.wants(kind):
            continue
        row = alarm_repo.add_delivery(
            session, target=target.name, channel=target.kind, event=event, payload=payload, now=at
        )
        if row is not None:
            out.append(row)
    return out


def send(target: AnyTarget, delivery_id: int, payload: dict[str, Any]) -> None:
    """One attempt; :class:`SendError` when it failed."""
    if isinstance(target, WebhookTarget):
        send_webhook(target, delivery_id, payload)
    else:
        send_email(target, delivery_id, payload)


class Dispatcher:
    """Sends due deliveries and watches the operations loop, in a thread (:meth:`start`,
    :meth:`stop`), or one pass at a time (:meth:`deliver_due`, :meth:`watch`) in tests."""

    def __init__(
        self,
        sessions: sessionmaker[Session],
        settings: Settings,
        now: Clock = utcnow,
        *,
        network: str | None = None,
        wall: Clock = utcnow,
    ) -> None:
        self.sessions = sessions
        self.settings = settings
        self.now = now
        self.wall = wall
        self.network = network or settings.operations.network or settings.networks[0]
        self.targets: dict[str, AnyTarget] = {t.name: t for t in settings.targets}
        self.rules = settings.alarms.resolved(settings.operations)
        self._since: datetime | None = None  # when the watch began (service clock)
        self._thread = Periodic("ccmpc-alarms", self.tick, lambda: settings.alarms.outbox_poll_s)

    # --- delivery -----------------------------------------------------------------------

    def deliver_due(self, limit: int = 100) -> int:
        """Send every due delivery once; how many attempts this dispatcher made."""
        with self.sessions() as session:
            due = alarm_repo.due_deliveries(session, self.wall(), limit)
        made = 0
        for row in due:  # detached, as read
            target = self.targets.get(row.target)
            with self.sessions.begin() as session:
                if not alarm_repo.claim(session, row, self.wall(), self._lease(target)):
                    continue  # another dispatcher has it
            made += 1
            self._attempt(row.id, row.attempts + 1, target, row.target, row.payload)
        return made

    def _lease(self, target: AnyTarget | None) -> float:
        return (target.timeout_s if target is not None else 0.0) + LEASE_MARGIN_S

    def _attempt(
        self,
        delivery_id: int,
        attempt: int,
        target: AnyTarget | None,
        name: str,
        payload: dict[str, Any],
    ) -> None:
        error: str | None = None
        retry_at: datetime | None = None
        if target is None:
            error = f"target {name!r} is no longer configured"
        else:
            try:
                send(target, delivery_id, payload)
            except SendError as exc:
                error = str(exc)
            except Exception as exc:  # a sender's bug must not stop the outbox
                log.exception("delivery %s to %s", delivery_id, name)
                error = f"{type(exc).__name__}: {exc}"
            if error is not None and attempt < target.max_attempts:
                retry_at = self.wall() + timedelta(seconds=target.backoff(attempt))
        if error is None:
            log.info("delivery %s sent to %s", delivery_id, name)
        else:
            log.warning(
                "delivery %s to %s, attempt %s: %s%s",
                delivery_id,
                name,
                attempt,
                error,
                "" if retry_at else " (giving up)",
            )
        with self.sessions.begin() as session:
            alarm_repo.finish(
                session, delivery_id, attempt, now=self.wall(), error=error, retry_at=retry_at
            )

    # --- the watchdog -------------------------------------------------------------------

    def watch(self) -> int:
        """Raise (or clear) "loop_not_running"; how many alarm changes that made. Only when
        the operations loop is enabled."""
        if not self.settings.operations.enabled or not self.settings.alarms.enabled:
            return 0
        from backend.alarms.engine import publish, reconcile
        from backend.alarms.rules import loop_not_running

        now = self.now()
        if self._since is None:
            self._since = now
        with self.sessions.begin() as session:
            last = alarm_repo.newest_step_time(session, self.network)
            cond = loop_not_running(self.network, now, last, self._since, self.rules)
            changes = reconcile(
                session, self.network, now, [cond] if cond else [], {"loop_not_running"}, None
            )
            publish(session, list(self.targets.values()), changes, now)
        return len(changes)

    # --- the thread ---------------------------------------------------------------------

    def tick(self) -> None:
        for step in (self.watch, self.deliver_due):
            try:
                step()
            except Exception:  # the database busy, a bug: log, try again next tick
                log.exception("alarm dispatcher: %s", step.__name__)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 10.0) -> None:
        self._thread.stop(timeout)

    @property
    def running(self) -> bool:
        return self._thread.running
