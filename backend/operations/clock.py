"""The service clock: what time it is for the operations loop, the settings' expiry and the
staleness of plans.

A real deployment uses :class:`WallClock` (the machine's UTC time). A digital twin that plays a
past event in accelerated time sets a :class:`ReplayClock` (``PUT /api/v1/clock``): model time
= the time it set + speed x the wall seconds since it set it. Until it is set, a replay clock has
no time and the loop waits."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from datetime import UTC, datetime, timedelta
from typing import Annotated, Literal, Protocol

from fastapi import Depends, Request


class ClockNotSet(RuntimeError):
    """A replay clock was read before ``PUT /clock`` set it."""


class Clock(Protocol):
    mode: Literal["wall", "replay"]

    @property
    def is_set(self) -> bool: ...

    @property
    def generation(self) -> int:
        """How many times the clock was set (0 for the wall clock): a step missed while it
        changed was skipped by the clock, not by a stopped service."""
        ...

    def now(self) -> datetime:
        """The service's present time (aware, UTC). Raises :class:`ClockNotSet`."""
        ...


class WallClock:
    """The machine's clock."""

    mode: Literal["wall", "replay"] = "wall"

    @property
    def is_set(self) -> bool:
        return True

    @property
    def generation(self) -> int:
        return 0

    def now(self) -> datetime:
        return datetime.now(UTC)


class ReplayClock:
    """Model time mapped to wall time: ``time + speed * (monotonic now - monotonic at set)``."""

    mode: Literal["wall", "replay"] = "replay"

    def __init__(self, monotonic: Callable[[], float] = time.monotonic) -> None:
        self._lock = threading.Lock()
        self._anchor: tuple[datetime, float, float] | None = None  # time, speed, monotonic
        self._monotonic = monotonic
        self._generation = 0

    @property
    def is_set(self) -> bool:
        return self._anchor is not None

    @property
    def generation(self) -> int:
        return self._generation

    @property
    def speed(self) -> float | None:
        anchor = self._anchor
        return None if anchor is None else anchor[1]

    def set(self, at: datetime, speed: float = 1.0) -> None:
        if not speed > 0:
            raise ValueError(f"speed: must be > 0, got {speed}")
        at = at.replace(tzinfo=UTC) if at.tzinfo is None else at.astimezone(UTC)
        with self._lock:
            self._anchor = (at, float(speed), self._monotonic())
            self._generation += 1

    def now(self) -> datetime:
        anchor = self._anchor
        if anchor is None:
            raise ClockNotSet("the replay clock is not set yet (PUT /api/v1/clock)")
        at, speed, mono = anchor
        return at + timedelta(seconds=speed * (self._monotonic() - mono))


def make_clock(mode: Literal["wall", "replay"]) -> WallClock | ReplayClock:
    """The clock of the setting ``operations.clock``."""
    return ReplayClock() if mode == "replay" else WallClock()


async def get_clock(request: Request) -> Clock:
    """The app's clock (a route dependency); a wall clock for an app started without one."""
    clock: Clock | None = getattr(request.app.state, "clock", None)
    return clock if clock is not None else WallClock()


def now_or_none(clock: Clock) -> datetime | None:
    """The clock's time, or None while a replay clock is not set."""
    return clock.now() if clock.is_set else None


async def service_now(clock: Annotated[Clock, Depends(get_clock)]) -> datetime | None:
    """The service clock's time (a route dependency); None while a replay clock is not set."""
    return now_or_none(clock)


ClockDep = Annotated[Clock, Depends(get_clock)]
ServiceNow = Annotated[datetime | None, Depends(service_now)]
