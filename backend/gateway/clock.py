"""The gateway's clocks: the machine's (``[control] clock = "wall"``) and the service's
(``"service"``, read by GET /clock and extrapolated at its speed), and the control step a time
is in."""

from __future__ import annotations

import math
import time
from datetime import UTC, datetime, timedelta

from backend.gateway.rules import parse_time
from backend.gateway.service import ServiceClient


def wall_clock() -> datetime:
    return datetime.now(UTC)


class ServiceClock:
    """``[control] clock = "service"``: the service's clock (GET /clock), read by
    :meth:`refresh` and extrapolated at its speed in between; unknown (:attr:`known` False)
    until the service has told a time (a replay clock not set yet tells none). While the
    service does not answer it runs on from the last time it told."""

    def __init__(self, service: ServiceClient) -> None:
        self.service = service
        self.t: datetime | None = None
        self.speed = 1.0
        self.mono = 0.0

    @property
    def known(self) -> bool:
        return self.t is not None

    async def refresh(self) -> bool:
        """Read the service's clock; whether its time is known."""
        answer = await self.service.clock()
        body = answer.body if answer.ok and isinstance(answer.body, dict) else None
        if body is not None:
            t, speed = parse_time(body.get("time")), body.get("speed")
            if t is not None:
                self.t, self.mono = t, time.monotonic()
                if isinstance(speed, int | float) and math.isfinite(speed) and speed >= 0:
                    self.speed = float(speed)
                else:
                    self.speed = 1.0
        return self.known

    def __call__(self) -> datetime:
        if self.t is None:
            return wall_clock()
        return self.t + timedelta(seconds=self.speed * (time.monotonic() - self.mono))


def boundary(now: datetime, dt: float) -> datetime:
    k = math.floor(now.timestamp() / dt + 1e-9)
    return datetime.fromtimestamp(k * dt, UTC)
