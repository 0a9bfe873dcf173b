"""The service clock: the wall clock, or a replay clock a digital twin sets (model time)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Request

from backend.api.deps import Reader, Writer
from backend.api.schemas import ErrorOut
from backend.operations.clock import Clock, ReplayClock, get_clock, now_or_none
from backend.operations.schemas import ClockSet
from backend.services.errors import Conflict

router = APIRouter(prefix="/clock", tags=["operations"])
ClockDep = Annotated[Clock, Depends(get_clock)]


def _out(clock: Clock) -> dict[str, Any]:
    now = now_or_none(clock)
    return {
        "mode": clock.mode,
        "time": None if now is None else now.isoformat(),
        "speed": clock.speed if isinstance(clock, ReplayClock) else 1.0,
        "set": clock.is_set,
    }


@router.get("")
def read_clock(clock: ClockDep, _: Reader) -> dict[str, Any]:
    """`{"mode": "wall"|"replay", "time", "speed", "set"}`; `time` is null while a replay
    clock is not set."""
    return _out(clock)


@router.put(
    "",
    responses={409: {"model": ErrorOut, "description": "the service runs on the wall clock"}},
)
def set_clock(body: ClockSet, clock: ClockDep, request: Request, _: Writer) -> dict[str, Any]:
    """Set the replay clock: model time = `time` + `speed` x (wall seconds since this call).
    Only with the setting `operations.clock = "replay"`."""
    if not isinstance(clock, ReplayClock):
        raise Conflict('the service runs on the wall clock (operations.clock = "wall")')
    clock.set(body.time, body.speed)
    loop = getattr(request.app.state, "operations", None)
    if loop is not None:
        loop.wake()  # the step now due is made now, not at the loop's next look
    return _out(clock)
