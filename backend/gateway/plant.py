"""What the gateway needs of a plant, whatever its protocol: levels pushed as they change and
read on demand, a setpoint written, a feedback read. :mod:`backend.gateway.opcua` and
:mod:`backend.gateway.mqtt` implement it."""

from __future__ import annotations

from collections.abc import Callable
from datetime import datetime
from typing import Protocol

#: called with (tank, raw value, the plant's time stamp or None) for every level change
OnLevel = Callable[[str, float, datetime | None], None]
Log = Callable[[str], None]


class PlantError(Exception):
    """The plant cannot be reached or refused a request (the message says which)."""


class Plant(Protocol):
    async def start(self, on_level: OnLevel) -> None:
        """Connect and subscribe to the levels (connection failures: :class:`PlantError`;
        the adapter connects again on its own later)."""

    async def read_levels(self) -> dict[str, tuple[float, datetime | None]]:
        """Every tank's raw level that could be read now (tank -> (value, plant time))."""

    async def write(self, outlet: str, value: float) -> str | None:
        """Write the raw setpoint of ``outlet``; None when done, else why not."""

    async def read_feedback(self, outlet: str) -> float | None:
        """The raw position ``outlet``'s actuator reports (None: unknown now)."""

    async def close(self) -> None: ...
