"""Each new control step pushed to whoever follows ``GET /api/v1/operations/events``
(server-sent events, ``text/event-stream``), as soon as the loop has committed it.

The loop's thread calls :meth:`StepEvents.subscriber` (one of the loop's subscribers); it hands
the step to the server's event loop (``call_soon_threadsafe``), which puts it in the queue of
every open stream. A stream that does not keep up loses its oldest events, never blocks the
loop: each event names the step, and a client that missed one reads ``/operations/current``.

The stream (:func:`stream`): ``retry`` first, then the newest step of the network as a ``step``
event, then each new step of it, a comment every ``keepalive_s`` seconds so that a dead
connection is noticed, and it ends after ``max_s`` seconds (the client connects again, and its
token or session is checked again) or when the service stops.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import threading
import time
from collections.abc import AsyncIterator, Callable, Iterator
from datetime import UTC, datetime
from typing import Any

from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from backend.operations.facts import StepFacts
from storage.models import OperationStep

#: how long a client waits before it connects again after the stream ended (ms)
RETRY_MS = 3000
#: the largest number of events a slow stream holds before it drops its oldest
QUEUE_SIZE = 32


def step_event(facts: StepFacts) -> dict[str, Any]:
    """What a ``step`` event carries: which step, when, what it set and why."""
    return facts.settings_message()


def row_event(step: OperationStep) -> dict[str, Any]:
    """The ``step`` event of a stored step (the same keys as :func:`step_event`)."""
    return {
        "network": step.network,
        "step_id": step.id,
        "time": _utc(step.time).isoformat(),
        "valid_until": _utc(step.valid_until).isoformat(),
        "source": str(step.source),
        "settings": {k: float(v) for k, v in (step.settings or {}).items()},
        "plan_id": step.plan_id,
        "fallback_reason": (step.inputs or {}).get("fallback_reason"),
    }


def _utc(t: datetime) -> datetime:
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)


def frame(event: dict[str, Any], kind: str = "step") -> bytes:
    """One server-sent event: its id (the step's), its kind and its JSON on one data line."""
    head = f"id: {event['step_id']}\n" if event.get("step_id") is not None else ""
    return f"{head}event: {kind}\ndata: {json.dumps(event, separators=(',', ':'))}\n\n".encode()


class StepEvents:
    """The open event streams and the steps published to them."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._queues: set[asyncio.Queue[dict[str, Any]]] = set()
        self.published = 0  # steps handed over since the start

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        """The server's event loop (the app's lifespan runs on it)."""
        with self._lock:
            self._loop = loop

    @property
    def streams(self) -> int:
        return len(self._queues)

    def subscriber(self, session: Session, facts: StepFacts) -> None:
        """The operations loop's subscriber (its thread): publish the committed step."""
        self.publish(step_event(facts))

    def publish(self, event: dict[str, Any]) -> None:
        """Hand ``event`` to every open stream (from any thread; never blocks)."""
        with self._lock:
            loop = self._loop
            self.published += 1
        if loop is None or loop.is_closed() or not self._queues:
            return
        with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
            loop.call_soon_threadsafe(self._fan_out, event)

    def _fan_out(self, event: dict[str, Any]) -> None:
        for q in list(self._queues):
            if q.full():
                with contextlib.suppress(asyncio.QueueEmpty):
                    q.get_nowait()  # a stream that does not keep up loses its oldest
            q.put_nowait(event)

    @contextlib.contextmanager
    def subscribe(self) -> Iterator[asyncio.Queue[dict[str, Any]]]:
        """A queue of the steps published while the block runs (on the event loop)."""
        q: asyncio.Queue[dict[str, Any]] = asyncio.Queue(QUEUE_SIZE)
        self._queues.add(q)
        try:
            yield q
        finally:
            self._queues.discard(q)


async def stream(
    events: StepEvents,
    network: str,
    newest: Callable[[], dict[str, Any] | None],
    *,
    stopping: Callable[[], bool],
    keepalive_s: float = 15.0,
    max_s: float = 300.0,
) -> AsyncIterator[bytes]:
    """The bytes of one event stream of ``network``'s steps (see the module's docstring);
    ``newest()``: the network's newest step as an event (None: no step yet), read in a worker
    thread once the stream listens, so that no step falls between the two."""
    with events.subscribe() as q:
        yield f"retry: {RETRY_MS}\n\n".encode()
        first = await run_in_threadpool(newest)
        if first is not None:
            yield frame(first)
        end = time.monotonic() + max_s
        quiet = time.monotonic()
        while not stopping() and time.monotonic() < end:
            try:
                wait = min(1.0, max(0.0, end - time.monotonic()))
                event = await asyncio.wait_for(q.get(), timeout=wait)
            except TimeoutError:
                if time.monotonic() - quiet >= keepalive_s:
                    quiet = time.monotonic()
                    yield b": keep-alive\n\n"
                continue
            if event.get("network") == network:
                quiet = time.monotonic()
                yield frame(event)
