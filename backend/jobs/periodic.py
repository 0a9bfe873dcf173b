"""One daemon thread that calls a function every few seconds: the job runner, the operations
loop, the alarm dispatcher and the lease renewal each run on one.

A call that raises is logged, counted and kept as ``last_error`` (cleared by the next call that
succeeds); the thread goes on, because one bad tick (a busy database, a bug) must not stop the
service's background work. :meth:`Periodic.wake` makes the next call happen at once.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

log = logging.getLogger("ccmpc.periodic")


class Periodic:
    def __init__(
        self,
        name: str,
        call: Callable[[], object],
        interval_s: float | Callable[[], float],
        *,
        first_wait: bool = False,
        on_error: Callable[[Exception], None] | None = None,
    ) -> None:
        self.name = name
        self.call = call
        self._interval = interval_s  # a number, or read before every wait (settings may change)
        self.first_wait = first_wait  # wait one interval before the first call
        self.on_error = on_error
        self.errors = 0  # calls that raised
        self.last_error: str | None = None
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def interval_s(self) -> float:
        return float(self._interval() if callable(self._interval) else self._interval)

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 10.0) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    def wake(self) -> None:
        """Call now instead of at the end of the current wait."""
        self._wake.set()

    def _pause(self) -> bool:
        """Wait one interval (or a wake); True once stopped."""
        self._wake.wait(self.interval_s)
        self._wake.clear()
        return self._stop.is_set()

    def _run(self) -> None:
        if self.first_wait and self._pause():
            return
        while not self._stop.is_set():
            try:
                self.call()
                self.last_error = None
            except Exception as exc:
                self.errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
                log.exception("%s: the periodic call failed", self.name)
                if self.on_error is not None:
                    self.on_error(exc)
            if self._pause():
                return
