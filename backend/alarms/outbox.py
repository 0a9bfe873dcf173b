"""The outbox: messages are stored (``deliveries``) in the transaction that caused them and
sent afterwards by :class:`backend.alarms.dispatcher.Dispatcher`, with retries and exponential
backoff.

A message is queued once per target and event (``alarm:12:raised``, ``step:345``); each attempt
is claimed by an atomic UPDATE, so two dispatchers on one database never send one attempt
twice. The outbox's times (``next_attempt_at``, ``sent_at``) are wall time.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from datetime import datetime
from typing import Any

from sqlalchemy.orm import Session

from backend.alarms.email import send_email
from backend.alarms.webhook import send_webhook
from backend.config.alarms import EmailTarget, WebhookTarget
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
