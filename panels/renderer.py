"""The renderer: the one thread that writes to the page.

Every `1 / rate_hz` it takes the latest snapshot of the shared state and, when it changed
(or a view option did: `invalidate`), has each panel redraw from it (`render`); then each
panel draws what its live buffers gained (`tick`: planner trees, the running simulation,
playback). Producers only change the state or append to buffers, so a planner emitting
thousands of events a second costs the browser a handful of messages, and nothing shown
can disagree with the state.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Sequence
from typing import Protocol

from panels.state import Snapshot, WorkbenchState

log = logging.getLogger(__name__)


class Panel(Protocol):
    def render(self, snapshot: Snapshot) -> None:
        """Draw everything that derives from `snapshot` (called when it changed)."""

    def tick(self, now: float, snapshot: Snapshot) -> None:
        """Draw what the live buffers gained (called every period)."""


class Renderer:
    """Built before the panels (they call `invalidate`), drawing once `start` gives it them."""

    def __init__(self, state: WorkbenchState, rate_hz: float = 30.0):
        self.state = state
        self._panels: tuple[Panel, ...] = ()
        self._period = 1.0 / rate_hz
        self._changed = threading.Condition()
        self._rendered = -1
        self._invalid = True
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="renderer", daemon=True)

    def start(self, panels: Sequence[Panel]) -> None:
        """Draw `panels`, in this order, from now on (once)."""
        self._panels = tuple(panels)
        self._thread.start()

    def invalidate(self) -> None:
        """Redraw everything at the next period even if the state did not change (a view
        option, the time slider)."""
        with self._changed:
            self._invalid = True

    def wait_rendered(self, timeout: float | None = None) -> bool:
        """Block until the page shows the current state (tests, scripts)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._changed:
            while self._rendered < self.state.snapshot().version:
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return False
                self._changed.wait(remaining)
            return True

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def _loop(self) -> None:
        while not self._stop.wait(self._period):
            self._render_once()

    def _render_once(self) -> None:
        snapshot = self.state.snapshot()
        with self._changed:
            redraw = self._invalid or snapshot.version != self._rendered
            self._invalid = False
        if redraw:
            for panel in self._panels:
                self._guarded(panel.render, snapshot)
        now = time.monotonic()
        for panel in self._panels:
            self._guarded(panel.tick, now, snapshot)
        with self._changed:
            self._rendered = snapshot.version
            self._changed.notify_all()

    @staticmethod
    def _guarded(method, *args) -> None:
        try:
            method(*args)
        except Exception:  # one panel's drawing bug must not freeze the others
            log.exception("drawing %r failed", method)
