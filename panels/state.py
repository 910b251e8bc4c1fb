"""What the panels share: the scenario, its scene, the grasp previews and the stage results.

`WorkbenchState` holds one immutable `Snapshot`, replaced whole under a lock, so that a
panel reading it in a GUI callback never sees a scenario from one moment and a scene from
another. The job worker writes it; every thread may read it.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from workbench.scenario import Placement, Scenario
from workbench.scene import Scene


@dataclass(frozen=True)
class GraspPreview:
    """The grasp of one cube placement as the scene panel last checked it."""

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
class Snapshot:
    scenario: Scenario
    scene: Scene
    start: GraspPreview | None = None
    goal: GraspPreview | None = None
    plan: Any = None
    """The last PlanResult (workbench.planner), or None."""
    trajectory: Any = None
    """The last trajectory result (workbench.trajectory), or None."""
    control: Any = None
    """The last ControlResult (workbench.control), or None."""
    recording: str | None = None
    """The .rrd file the last run wrote, if any."""


def scene_for(scene: Scene, scenario: Scenario) -> Scene:
    """`scene` for `scenario` when only the cube's placements differ (the stages read the
    cube's start and goal from `scene.scenario`); a new Scene when more changed."""
    if scene.scenario == scenario:
        return scene
    cubes_moved = scene.scenario == dataclasses.replace(
        scenario, cube_start=scene.scenario.cube_start, cube_goal=scene.scenario.cube_goal
    )
    if cubes_moved and hasattr(scene, "with_cube"):
        return scene.with_cube(scenario.cube_start, scenario.cube_goal)
    return Scene(scenario, scene.package_dir)


class WorkbenchState:
    def __init__(self, scenario: Scenario, scene: Scene):
        self._changed = threading.Condition()
        self._snapshot = Snapshot(scenario=scenario, scene=scene)

    def snapshot(self) -> Snapshot:
        with self._changed:
            return self._snapshot

    def update(self, **changes) -> Snapshot:
        """Replace some fields at once; returns the new snapshot."""
        with self._changed:
            self._snapshot = dataclasses.replace(self._snapshot, **changes)
            self._changed.notify_all()
            return self._snapshot

    def wait_for(self, predicate: Callable[[Snapshot], bool], timeout: float) -> Snapshot | None:
        """The first snapshot (the current one included) for which `predicate` holds, or
        None after `timeout` seconds (scripts and tests wait on results this way)."""
        with self._changed:
            if self._changed.wait_for(lambda: predicate(self._snapshot), timeout):
                return self._snapshot
            return None

    def clear_results(self) -> Snapshot:
        """Forget the plan and what followed from it (the cubes or the scene moved)."""
        return self.update(plan=None, trajectory=None, control=None)
