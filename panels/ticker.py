"""The redraw loop: calls each panel's `tick(now)` at a bounded rate, in one thread.

Producers (the planner's event sink, the simulation's) only append to buffers; this loop
turns what has accumulated into a few scene updates per second, so a planner emitting
thousands of events a second costs the browser a handful of messages.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence

log = logging.getLogger(__name__)


class Ticker:
    def __init__(self, callbacks: Sequence[Callable[[float], None]], rate_hz: float = 30.0):
        self._callbacks = tuple(callbacks)
        self._period = 1.0 / rate_hz
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="redraw", daemon=True)
        self._thread.start()

    @property
    def native_id(self) -> int | None:
        """The redraw thread's OS id (for measuring its CPU time)."""
        return self._thread.native_id

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        self._thread.join(timeout)

    def _loop(self):
        while not self._stop.wait(self._period):
            now = time.monotonic()
            for callback in self._callbacks:
                try:
                    callback(now)
                except Exception:  # one panel's drawing bug must not freeze the others
                    log.exception("redraw of %r failed", callback)
