"""The ``[alarms]`` table (rule thresholds) and ``[[targets]]`` (where alarms and settings
are delivered) of the service settings."""

from __future__ import annotations

from pydantic import BaseModel


class AlarmSettings(BaseModel):
    """Thresholds of the alarm rules (docs/operations.md)."""

    model_config = {"extra": "forbid"}
