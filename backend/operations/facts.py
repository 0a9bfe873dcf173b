"""What one control step of the operations loop publishes to its subscribers (the alarm rules,
the settings delivery): the facts, not the rows, so a subscriber needs no query to judge them."""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import datetime
from typing import Any, Literal

from solver.network import Network


@dataclass(frozen=True)
class TankState:
    """The state of one tank a plan started from."""

    volume: float  # m3
    source: Literal["observed", "estimated"]
    time: datetime | None  # when the observation it comes from was measured (None: never)
    age_s: float | None  # the step's time minus ``time``


@dataclass(frozen=True)
class StepFacts:
    """One control step: the settings in force from ``time`` to ``valid_until``, where they came
    from and what they were planned from."""

    network: Network
    step_id: int  # the operation_steps row
    time: datetime  # the step's start, service clock
    source: str  # storage.models.StepSource
    settings: dict[str, float]  # outlet -> setting in force
    valid_until: datetime
    # the plan (solver.controllers.plan.OperationalPlan.to_dict() and its "time"); None: no plan
    # was made
    plan: dict[str, Any] | None
    state: dict[str, TankState]  # per tank
    forecast_id: int | None
    forecast_age_s: float | None  # the step's time minus the forecast's issue time
    fallback_reason: str | None = None  # why the safe rule is in force (None: it is not)
    plan_id: int | None = None
    warnings: list[str] = field(default_factory=list)
    # [operations] uncertainty = "learned": what the error model held when the step was planned
    # (backend.operations.learning.summary); None: the paper's uncertainty
    learning: dict[str, Any] | None = None

    def settings_message(self) -> dict[str, Any]:
        """The settings in force as the step's messages carry them (the event stream's ``step``
        event, the alarm targets' ``settings`` message): which step, when, what, why."""
        return {
            "network": self.network.name,
            "step_id": self.step_id,
            "time": self.time.isoformat(),
            "valid_until": self.valid_until.isoformat(),
            "source": self.source,
            "settings": dict(self.settings),
            "plan_id": self.plan_id,
            "fallback_reason": self.fallback_reason,
        }

    @property
    def estimated(self) -> list[str]:
        """The tanks whose state is an estimate (their sensor is silent or too old)."""
        return [name for name, st in self.state.items() if st.source == "estimated"]
