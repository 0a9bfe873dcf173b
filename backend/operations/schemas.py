"""The request bodies of the clock and operations routes (the answers are documented dicts,
see docs/operations.md)."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

from backend.operations.service import MAX_OVERRIDE_S

#: service-clock times are kept within these years (a later one would overflow date arithmetic)
YEARS = (1900, 2200)


def _utc(t: datetime) -> datetime:
    t = t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)
    if not YEARS[0] <= t.year <= YEARS[1]:
        raise ValueError(f"a time between the years {YEARS[0]} and {YEARS[1]}")
    return t


#: an ISO 8601 time; without an offset it is UTC
Time = Annotated[datetime, AfterValidator(_utc)]
Setting = Annotated[float, Field(ge=0.0, le=1.0)]


class ClockSet(BaseModel):
    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={"examples": [{"time": "2005-10-19T00:00:00Z", "speed": 60.0}]},
    )

    time: Time
    speed: float = Field(1.0, gt=0, le=1e6, description="model seconds per wall second")


class OverrideRequest(BaseModel):
    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {"outlet": "V3", "setting": 0.0, "duration_s": 3600, "reason": "works at T3"}
            ]
        },
    )

    outlet: str = Field(min_length=1, max_length=255)
    setting: Setting
    duration_s: float = Field(gt=0, le=MAX_OVERRIDE_S)
    reason: str = Field(min_length=1, max_length=2000)


#: what a gateway reports about an actuator (``AppliedRequest.problems``)
PROBLEM_KINDS = ("write_failed", "feedback_off", "no_feedback")


class ActuatorProblem(BaseModel):
    """One actuator that did not do what it was told at the record's time: its setpoint could
    not be written (``write_failed``), its feedback stayed further than ``tolerance`` from
    the setpoint (``feedback_off``; the service stores the difference, feedback - setpoint),
    or it reported no feedback (``no_feedback``)."""

    model_config = ConfigDict(extra="forbid")

    outlet: str = Field(min_length=1, max_length=255)
    kind: Literal["write_failed", "feedback_off", "no_feedback"]
    setpoint: Setting | None = None  # the setting that was to be written
    feedback: float | None = Field(None, allow_inf_nan=False)  # as a setting (0..1 open)
    tolerance: float | None = Field(None, ge=0.0, le=1.0)
    detail: str = Field("", max_length=500)  # the plant's words (an OPC UA status)


class AppliedRequest(BaseModel):
    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {"time": "2005-10-19T00:05:00Z", "settings": {"V2": 1.0, "V3": 0.4}, "note": ""},
                {
                    "time": "2005-10-19T00:10:00Z",
                    "settings": {"V2": 1.0, "V3": 0.05},
                    "note": "gateway plc-1: step 12 (plan)",
                    "problems": [
                        {
                            "outlet": "V3",
                            "kind": "feedback_off",
                            "setpoint": 0.4,
                            "feedback": 0.05,
                            "tolerance": 0.02,
                        },
                        {
                            "outlet": "V6",
                            "kind": "write_failed",
                            "setpoint": 0.43,
                            "detail": "BadNotWritable",
                        },
                    ],
                },
            ]
        },
    )

    time: Time
    settings: dict[Annotated[str, Field(max_length=255)], Setting] = Field(max_length=100)
    note: str = Field("", max_length=2000)
    # what went wrong at the actuators (a gateway's own judgement): each raises actuator_fault
    problems: list[ActuatorProblem] = Field(default_factory=list, max_length=100)
