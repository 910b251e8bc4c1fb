"""What the page shows, in one place: the scenario, its scene, the grasp previews, the
stage results, what is running, the status line and the undo history.

`WorkbenchState` holds one immutable `Snapshot`, replaced whole under a lock, so that a
reader never sees a scenario from one moment and a scene from another. Whoever changes
something (a GUI callback, the preview thread, the worker's listener) calls `update`;
nobody draws. The renderer (panels.renderer) redraws every panel from the latest
snapshot, from one thread, so that everything on the page derives from the state.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from workbench.pipeline import PipelineOptions
from workbench.scenario import Placement, Scenario
from workbench.scene import Scene

UNDO_DEPTH = 20
"""Scene edits that Undo can take back."""


@dataclass(frozen=True)
class GraspPreview:
    """The grasp of one cube placement as the scene panel (or the grasp stage) found it."""

    placement: Placement
    ok: bool
    reason: str
    """"ok", a grasp reason (unreachable, collision, joint_limits, not_converged) or
    "placement" (not resting on the table, overlapping an obstacle)."""
    message: str
    q: np.ndarray | None = field(default=None, repr=False)
    """The grasp when ok; else the IK's last attempt (drawn to show what went wrong), or
    None when the placement itself is invalid."""
    seconds: float = 0.0


@dataclass(frozen=True)
class StageInputs:
    """What the results on the page were computed from. Build trajectory and Simulate
    run with these, so that the steps add up to the run Run all would have made."""

    scenario: Scenario
    options: PipelineOptions
    seed: int


@dataclass(frozen=True)
class Failure:
    """Where and why the last job stopped."""

    stage: str
    reason: str
    message: str


@dataclass(frozen=True)
class Notice:
    """The status line at the top of the panel."""

    title: str
    body: str = ""
    error: bool = False
    notify: bool = False
    """Also pop up a notification in every open page."""
    about_results: bool = False
    """It describes the results: it goes when they do."""


@dataclass(frozen=True)
class Snapshot:
    scenario: Scenario
    scene: Scene
    start: GraspPreview | None = None
    goal: GraspPreview | None = None
    plan: Any = None
    """The plan stage's result (workbench.planner.PlanResult), or None."""
    trajectory: Any = None
    """The trajectory stage's result, or None."""
    control: Any = None
    """The control stage's result (workbench.control.ControlResult), or None."""
    inputs: StageInputs | None = None
    failure: Failure | None = None
    run: Any = None
    """How the last Run all ended (panels.stage_worker.JobEnded), while its results stand."""
    busy: str | None = None
    """The long job running: "plan", "trajectory", "simulate", "run" (in the worker),
    "load" or "undo" (here); None when idle."""
    stage: str | None = None
    """The stage the worker runs now."""
    stage_times: tuple[tuple[str, float], ...] = ()
    """(stage, seconds) of each stage of the job on the page, as it finished (wall time
    from its start to its result, as the server saw them arrive)."""
    play_delivered: bool = False
    """The job on the page was started by a click on Run all or Simulate, or by a dropped
    cube ("Replan on drop"): once its simulation is delivered the robot plays it, without
    another click."""
    seed: int = 0
    recording: str | None = None
    """The .rrd file the last recorded run wrote."""
    pruned: str = ""
    """What the last recorded run removed of the oldest recordings (the budget), in words."""
    notice: Notice | None = None
    obstacle_problem: str = ""
    """Why the last obstacle move was refused ("" when it was not)."""
    obstacle_dropped: tuple[int, Placement] | None = None
    """(index, placement) of an obstacle dropped where it was refused: it stays there, red
    (the scenario keeps its last valid placement), until it is moved, undone or loaded."""
    history: tuple[Scenario, ...] = ()
    """Scenarios before the last scene edits, latest last (Undo)."""
    version: int = 0

    @property
    def refused(self) -> str:
        """Why the scene as dropped cannot be used ("" when it can): a cube dropped where it
        may not rest (it stays there, red; the scenario keeps its last valid placement, which
        nothing may use behind the user's back), or an obstacle being dragged into a refused
        place. Plan, Run all, the later stages and Save are off meanwhile."""
        for which, title in (("start", "the start cube"), ("goal", "the goal cube")):
            preview = getattr(self, which)
            if preview is not None and preview.reason == "placement":
                return f"{title} is dropped where it may not rest: {preview.message}"
        if self.obstacle_problem:
            return "an obstacle is dropped where it may not be (see the Scene panel)"
        return ""


RESULTS_CLEARED = {
    "plan": None,
    "trajectory": None,
    "control": None,
    "inputs": None,
    "failure": None,
    "run": None,
    "stage_times": (),
    "play_delivered": False,
}
"""What `clear_results` forgets."""


class WorkbenchState:
    def __init__(self, scenario: Scenario, scene: Scene):
        self._changed = threading.Condition()
        self._snapshot = Snapshot(scenario=scenario, scene=scene, seed=int(scenario.seed))

    def snapshot(self) -> Snapshot:
        with self._changed:
            return self._snapshot

    def update(self, **changes) -> Snapshot:
        """Replace some fields at once; returns the new snapshot."""
        with self._changed:
            return self._replace(changes)

    def change(self, compute: Callable[[Snapshot], dict]) -> Snapshot:
        """Replace the fields `compute(current)` returns, atomically (read-modify-write)."""
        with self._changed:
            return self._replace(compute(self._snapshot))

    def clear_results(self, **changes) -> Snapshot:
        """Forget the stage results and what they said (the cubes or the scene moved)."""

        def cleared(snapshot: Snapshot) -> dict:
            notice = snapshot.notice
            if notice is not None and notice.about_results:
                notice = None
            return {**RESULTS_CLEARED, "notice": notice, **changes}

        return self.change(cleared)

    def wait_for(self, predicate: Callable[[Snapshot], bool], timeout: float) -> Snapshot | None:
        """The first snapshot (the current one included) for which `predicate` holds, or
        None after `timeout` seconds (scripts and tests wait on results this way)."""
        with self._changed:
            if self._changed.wait_for(lambda: predicate(self._snapshot), timeout):
                return self._snapshot
            return None

    def _replace(self, changes: dict) -> Snapshot:
        if changes:
            self._snapshot = dataclasses.replace(
                self._snapshot, **changes, version=self._snapshot.version + 1
            )
            self._changed.notify_all()
        return self._snapshot
