"""The background thread behind the job runner, the operations loop, the alarm dispatcher and
the leases: a call that raises is counted and kept, the thread goes on; wake calls at once."""

from __future__ import annotations

import threading

from backend.jobs.periodic import Periodic


def test_a_failing_call_is_counted_and_the_thread_goes_on() -> None:
    calls: list[int] = []
    third = threading.Event()

    def call() -> None:
        calls.append(len(calls))
        if len(calls) == 3:
            third.set()
        if len(calls) % 2:
            raise RuntimeError(f"bad tick {len(calls)}")

    seen: list[str] = []
    p = Periodic("test-periodic", call, 0.01, on_error=lambda e: seen.append(str(e)))
    p.start()
    assert third.wait(10)
    p.stop()
    assert not p.running
    assert p.errors == (len(calls) + 1) // 2 and seen[:2] == ["bad tick 1", "bad tick 3"]
    assert p.last_error == (f"RuntimeError: bad tick {len(calls)}" if len(calls) % 2 else None)


def test_wake_calls_at_once_and_first_wait_waits() -> None:
    called = threading.Event()
    p = Periodic("test-periodic", called.set, 3600.0, first_wait=True)
    p.start()
    assert not called.wait(0.2)  # an hour before the first call
    p.wake()
    assert called.wait(10)
    p.stop(timeout=10)
    assert not p.running and p.errors == 0 and p.last_error is None
