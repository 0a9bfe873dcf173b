"""The event streams' hub (backend/operations/events.py): a step published from another thread
reaches every open stream of its network, as one server-sent event; a slow stream loses its
oldest events instead of blocking the loop; a stream ends when the service stops."""

from __future__ import annotations

import asyncio
import json
import threading
from typing import Any

from backend.operations.events import QUEUE_SIZE, StepEvents, frame, stream


def _event(step_id: int, network: str = "astlingen") -> dict[str, Any]:
    return {"network": network, "step_id": step_id, "time": f"2005-10-19T06:{step_id:02d}:00"}


def _parse(chunk: bytes) -> dict[str, str]:
    out = {}
    for line in chunk.decode().strip().split("\n"):
        field, _, value = line.partition(": ")
        out[field] = value
    return out


def test_a_frame_is_one_server_sent_event() -> None:
    got = _parse(frame(_event(7)))
    assert got["id"] == "7" and got["event"] == "step"
    assert json.loads(got["data"]) == _event(7)
    assert frame(_event(7)).endswith(b"\n\n") and b"\n\n" not in frame(_event(7))[:-2]


def test_steps_from_another_thread_reach_the_streams_of_their_network() -> None:
    async def main() -> list[bytes]:
        hub = StepEvents()
        hub.bind(asyncio.get_running_loop())
        stop = False
        chunks: list[bytes] = []

        async def follow() -> None:
            async for chunk in stream(hub, "astlingen", lambda: _event(1), stopping=lambda: stop):
                chunks.append(chunk)

        task = asyncio.create_task(follow())
        while hub.streams == 0 or len(chunks) < 2:
            await asyncio.sleep(0.01)
        publisher = threading.Thread(
            target=lambda: [hub.publish(_event(2, "theta")), hub.publish(_event(3))]
        )
        publisher.start()
        publisher.join()
        while len(chunks) < 3:
            await asyncio.sleep(0.01)
        stop = True
        await asyncio.wait_for(task, 5)
        assert hub.streams == 0  # the stream's queue is gone with it
        return chunks

    chunks = asyncio.run(main())
    assert chunks[0] == b"retry: 3000\n\n"
    ids = [_parse(c)["id"] for c in chunks[1:]]
    assert ids == ["1", "3"]  # the newest step first; theta's step is not astlingen's


def test_a_slow_stream_loses_its_oldest_events() -> None:
    async def main() -> list[int]:
        hub = StepEvents()
        hub.bind(asyncio.get_running_loop())
        with hub.subscribe() as q:
            for k in range(QUEUE_SIZE + 5):
                hub.publish(_event(k))
            await asyncio.sleep(0.05)  # the loop runs the hand-overs
            return [q.get_nowait()["step_id"] for _ in range(q.qsize())]

    kept = asyncio.run(main())
    assert kept == list(range(5, QUEUE_SIZE + 5))
