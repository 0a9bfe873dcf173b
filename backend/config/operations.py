"""The ``[operations]`` table of the service settings."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field

from backend.vocabulary import DEFAULT_RUN, PlanControllerName
from solver.plant import Gamma, Horizon


class OperationsSettings(BaseModel):
    """The operations loop: off unless ``enabled``; it plans every control step of
    ``network`` (its ``dt``) from the newest observations and forecast."""

    model_config = {"extra": "forbid"}

    enabled: bool = False
    network: str | None = None  # one of the served networks; None: the default one
    controller: PlanControllerName = "ccmpc"
    gamma: Gamma = DEFAULT_RUN.gamma
    horizon: Horizon = DEFAULT_RUN.horizon
    # "wall": the machine's UTC time; "replay": model time set by a digital twin (PUT /clock)
    clock: Literal["wall", "replay"] = "wall"
    observation_max_age_s: float = Field(900.0, gt=0)  # older: the tank's state is estimated
    forecast_max_age_s: float = Field(3600.0, gt=0)  # older: the plan is stale, an alarm
    # a step's plan waits this long past the step's start for every tank's observation
    grace_s: float = Field(60.0, ge=0)
    # the settings of a step are valid this many control steps from its start
    valid_steps: int = Field(2, ge=1, le=100)
    tick_s: float = Field(0.2, gt=0)  # wall seconds between the loop's looks at the clock
