"""The dispatcher: one thread that sends the outbox's due deliveries and runs the watchdog that
raises "loop_not_running" when the operations loop stops making steps and "gateway_silent" when
a watched gateway stops calling.

Times: the outbox's (``next_attempt_at``, ``sent_at``) are wall time; the watchdog compares the
newest control step with the service clock (``now``), which a replay clock may set, and a
gateway's last contact (when its observations or applied settings arrived) with wall time.
"""

from __future__ import annotations

from datetime import datetime, timedelta
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from backend.alarms.engine import publish, reconcile
from backend.alarms.outbox import LEASE_MARGIN_S, AnyTarget, Clock, log, send
from backend.alarms.rules import gateway_silent, loop_not_running
from backend.alarms.webhook import SendError
from backend.config import Settings
from backend.jobs.periodic import Periodic
from backend.operations.clock import ClockNotSet
from storage.models import utcnow
from storage.repository import alarms as alarm_repo
from storage.repository import operations as ops_repo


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
        self._clock_waited = False  # the watchdog said once that it waits for the clock
        self._wall_since: datetime | None = None  # the same, wall time (the gateways' watch)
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
        """Raise (or clear) "loop_not_running" and "gateway_silent"; how many alarm changes
        that made. Only when the operations loop is enabled."""
        if not self.settings.operations.enabled or not self.settings.alarms.enabled:
            return 0
        now = self.now()
        if self._since is None:
            self._since = now
        wall = self.wall()
        if self._wall_since is None:
            self._wall_since = wall
        with self.sessions.begin() as session:
            last = alarm_repo.newest_step_time(session, self.network)
            cond = loop_not_running(self.network, now, last, self._since, self.rules)
            changes = reconcile(
                session,
                self.network,
                now,
                [cond] if cond else [],
                {"loop_not_running"},
                None,
                self.rules,
            )
            if self.rules.gateways:
                contacts = ops_repo.last_contacts(session, self.network, self.rules.gateways)
                silent = gateway_silent(self.network, wall, contacts, self._wall_since, self.rules)
                changes += reconcile(
                    session, self.network, now, silent, {"gateway_silent"}, None, self.rules
                )
            publish(session, list(self.targets.values()), changes, now)
        return len(changes)

    # --- the thread ---------------------------------------------------------------------

    def tick(self) -> None:
        for step in (self.watch, self.deliver_due):
            try:
                step()
            except ClockNotSet as exc:  # a replay clock not set yet: said once, not each tick
                if not self._clock_waited:
                    log.info("alarm dispatcher: the watchdog waits for the service clock: %s", exc)
                    self._clock_waited = True
            except Exception:  # the database busy, a bug: log, try again next tick
                log.exception("alarm dispatcher: %s", step.__name__)
            else:
                if step == self.watch:
                    self._clock_waited = False

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 10.0) -> None:
        self._thread.stop(timeout)

    @property
    def running(self) -> bool:
        return self._thread.running
