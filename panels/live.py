"""What the worker's events leave for the page to draw: the growing trees and the running
simulation's progress.

The worker's listener thread (panels.runner) feeds every event to `LivePlan.on_event` and
`LiveRun.on_event`; the renderer's thread reads them at its own rate (panels.planner_panel,
panels.motion_panel). They live in the page's context (panels.context), not in a panel,
so that the runner is built before the panels that draw them.
"""

from __future__ import annotations

import threading
import time

from panels.tree_view import TreeBuffer
from workbench.events import Event, PhaseStarted, Progress, StageStarted, TreeExtended


class LivePlan:
    """The planner's trees as they grow, when the plan started and which carry attempt
    runs (1, 2...; 0 before the carry)."""

    def __init__(self):
        self.trees = TreeBuffer()
        self._lock = threading.Lock()
        self._started: float | None = None
        self._attempt = 0

    def on_event(self, event: Event) -> None:
        if isinstance(event, TreeExtended):
            self.trees.add(
                event.tree,
                event.parent_index,
                event.node_index,
                event.placement.translation,
                event.iteration,
            )
        elif isinstance(event, StageStarted) and event.name == "plan":
            self.trees.reset()
            with self._lock:
                self._started, self._attempt = time.monotonic(), 0
        elif isinstance(event, PhaseStarted) and event.name == "carry":
            with self._lock:
                self._attempt += 1

    def progress(self) -> tuple[float | None, int]:
        """(when the running plan started, monotonic clock; the carry attempt)."""
        with self._lock:
            return self._started, self._attempt


class LiveRun:
    """The running simulation's progress (0-1). Its states are not kept: the page does not
    draw the robot while it simulates (panels.motion_panel.PROGRESS_HZ)."""

    def __init__(self):
        self._lock = threading.Lock()
        self._fraction = 0.0

    def on_event(self, event: Event) -> None:
        if isinstance(event, Progress) and event.stage == "control":
            with self._lock:
                self._fraction = event.fraction or 0.0
        elif isinstance(event, StageStarted) and event.name == "control":
            with self._lock:
                self._fraction = 0.0

    def fraction(self) -> float:
        with self._lock:
            return self._fraction
