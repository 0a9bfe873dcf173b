"""The ``[operations]`` table of the service settings."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from typing import Literal

from pydantic import BaseModel, Field

from backend.vocabulary import DEFAULT_RUN, PlanControllerName, UncertaintyName
from solver.formats import TimeBounds
from solver.plant import Gamma, Horizon
from solver.uncertainty import LearningSettings

#: no observation or applied setting is dated before it: the control steps' grid starts there,
#: and a clock that was never set reads it (or 1900-01-01)
EPOCH = datetime(1970, 1, 1, tzinfo=UTC)


def fmt_time(t: datetime) -> str:
    return t.astimezone(UTC).isoformat().replace("+00:00", "Z")


class OperationsSettings(BaseModel):
    """The operations loop: off unless ``enabled``; it plans every control step of
    ``network`` (its ``dt``) from the newest observations and forecast."""

    model_config = {"extra": "forbid"}

    enabled: bool = False
    network: str | None = None  # one of the served networks; None: the default one
    controller: PlanControllerName = "ccmpc"
    gamma: Gamma = DEFAULT_RUN.gamma
    horizon: Horizon = DEFAULT_RUN.horizon
    # "paper": the forecast as given; "learned": its bias and spread per lead time learned from
    # the inflows reconstructed from the levels (solver/uncertainty), and steered by
    uncertainty: UncertaintyName = "paper"
    # [operations.learning]: how "learned" learns (memory "forgetting" or "window", forgetting,
    # window, min_pairs, ...: solver.uncertainty.LearningSettings, its checks and defaults)
    learning: LearningSettings = Field(default_factory=LearningSettings)
    # "wall": the machine's UTC time; "replay": model time set by a digital twin (PUT /clock)
    clock: Literal["wall", "replay"] = "wall"
    observation_max_age_s: float = Field(900.0, gt=0)  # older: the tank's state is estimated
    forecast_max_age_s: float = Field(3600.0, gt=0)  # older: the plan is stale, an alarm
    # a step's plan waits this long past the step's start for every tank's observation
    grace_s: float = Field(60.0, ge=0)
    # the settings of a step are valid this many control steps from its start
    valid_steps: int = Field(2, ge=1, le=100)
    tick_s: float = Field(0.2, gt=0)  # wall seconds between the loop's looks at the clock
    # an event stream (GET /operations/events) ends after this many wall seconds; the client
    # connects again, and its token or session is checked again
    events_max_s: float = Field(300.0, gt=0, le=86400)
    # an observation or applied setting dated more than this ahead of the service clock is
    # refused (the batch whole); more than this before it, if set (None: only the epoch bound)
    max_future_s: float = Field(300.0, ge=0)
    max_past_s: float | None = Field(None, gt=0)

    def time_bounds(self, now: datetime) -> TimeBounds:
        """The times an observation or an applied setting may have at ``now`` (the service
        clock's time): at most ``max_future_s`` after it, not before the UNIX epoch and, with
        ``max_past_s``, at most that long before it."""
        late = (
            f"more than [operations] max_future_s = {self.max_future_s:g} s ahead of the "
            f"service clock ({fmt_time(now)})"
        )
        earliest, early = EPOCH, f"before {fmt_time(EPOCH)} (the UNIX epoch)"
        if self.max_past_s is not None and now - timedelta(seconds=self.max_past_s) > EPOCH:
            earliest = now - timedelta(seconds=self.max_past_s)
            early = (
                f"more than [operations] max_past_s = {self.max_past_s:g} s before the service "
                f"clock ({fmt_time(now)})"
            )
        return TimeBounds(earliest, now + timedelta(seconds=self.max_future_s), early, late)
