"""What the operations loop calls after it stored a control step: ``subscriber(session,
facts)``, in the step's transaction (the caller commits).

- :func:`alarm_subscriber`: the rules, the alarms' changes and their messages to the targets;
- :func:`settings_subscriber`: the step's settings to every target subscribed to "settings"
  (event ``step:{id}``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from sqlalchemy.orm import Session

from backend.alarms.engine import Change, publish, reconcile
from backend.alarms.outbox import enqueue
from backend.alarms.rules import evaluate, evaluated
from backend.config import Settings
from backend.operations.facts import StepFacts
from storage.repository import alarms as alarm_repo

Subscriber = Callable[[Session, StepFacts], None]


def alarm_subscriber(settings: Settings) -> Subscriber:
    """Evaluate the rules on each step (the open alarms' severities for the hysteresis),
    reconcile the alarms, queue their changes. A step is itself proof that the loop runs: it
    clears "loop_not_running"."""
    rules = settings.alarms.resolved(settings.operations)
    targets = list(settings.targets)

    def on_step(session: Session, facts: StepFacts) -> None:
        if not settings.alarms.enabled:
            return
        network = facts.network.name
        open_ = {k: a.severity for k, a in alarm_repo.open_alarms(session, network).items()}
        changes: list[Change] = reconcile(
            session,
            network,
            facts.time,
            evaluate(facts, rules, open_),
            evaluated(facts),
            facts.step_id,
            rules,
        )
        publish(session, targets, changes, facts.time)

    return on_step


def settings_payload(facts: StepFacts) -> dict[str, Any]:
    """The message that tells a target the settings in force."""
    return {"type": "settings", **facts.settings_message(), "forecast_id": facts.forecast_id}


def settings_subscriber(settings: Settings) -> Subscriber:
    """Queue each step's settings for the targets subscribed to "settings"."""
    targets = list(settings.targets)

    def on_step(session: Session, facts: StepFacts) -> None:
        enqueue(session, targets, f"step:{facts.step_id}", "settings", settings_payload(facts))

    return on_step
