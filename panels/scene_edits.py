"""The scene's edits: the cubes' and obstacles' moves, their grasp previews, whole
scenarios made current, Undo.

Every edit runs in the preview thread (panels.jobs) and ends in the shared state, which
the panels draw (panels.scene_panel draws the scene and turns its gizmos' drags into
these calls; panels.run_panel's Load makes a loaded scenario current here). A drag in
progress gets one warm-started IK attempt, a release the grasp stage's own solve, so that
the page and the pipeline say the same. Every committed move (a release, a call from
code) can be taken back with Undo (the last `UNDO_DEPTH`).
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Callable

import numpy as np

from panels.context import PageContext
from panels.jobs import Job
from panels.state import UNDO_DEPTH, GraspPreview
from panels.widgets import failure
from workbench.grasp import GraspOptions, solve_grasp
from workbench.scenario import Placement, Scenario, ScenarioError, cube_placement_problem
from workbench.scene import Scene
from workbench.task import resting_placement

CUBES = ("start", "goal")
DRAG_GRASP = GraspOptions(restarts=0)
"""While dragging: one warm-started attempt, so that the preview keeps up with the mouse."""
RELEASE_GRASP = GraspOptions()
"""At release: the grasp stage's own solve (from the rest posture, restarts included)."""


class SceneEdits:
    def __init__(self, context: PageContext):
        self.context = context
        self._lock = threading.Lock()
        self._edit_origins: dict[str, Scenario] = {}
        # The last verified grasp of each cube: the warm start of its next drag preview.
        # Only the preview thread reads and writes it.
        self._warm_q: dict[str, np.ndarray | None] = {which: None for which in CUBES}

    def move_cube(
        self,
        which: str,
        placement: Placement,
        final: bool = True,
        then: Callable[[GraspPreview], object] | None = None,
    ) -> Job:
        """Move the start or goal cube and preview its grasp (in the preview thread).

        A drag in progress (`final=False`) gets one fast IK attempt; a release or a call
        from code gets the grasp stage's full solve and becomes one Undo step. A move
        stops the running job (a plan for the old cube). `then(preview)` runs once the
        grasp is checked, in the preview thread (a release replans: panels.scene_panel).
        Returns the preview job.
        """
        if which not in CUBES:
            raise ValueError(f"no cube {which!r} (expected one of {CUBES})")
        origin = self._edit_origin(which, final)
        self.context.runner.cancel(discard=True)

        def preview(cancel) -> GraspPreview:
            checked = self._preview(which, placement, final, origin)
            if then is not None:
                then(checked)
            return checked

        return self.context.jobs.submit(
            f"preview:{which}",
            preview,
            on_error=lambda error: self.context.notifier.error(
                f"Grasp preview of the {which}", error
            ),
        )

    def _edit_origin(self, key: str, final: bool) -> Scenario:
        """The scenario before the edit that this move is part of (a drag is one edit)."""
        current = self.context.state.snapshot().scenario
        with self._lock:
            if final:
                return self._edit_origins.pop(key, current)
            return self._edit_origins.setdefault(key, current)

    def _preview(self, which: str, placement: Placement, final: bool, origin: Scenario):
        """Check the placement and solve its grasp; update the shared state."""
        snapshot = self.context.state.snapshot()
        preview = self.grasp_preview(snapshot.scene, snapshot.scenario, which, placement, final)
        changes = {which: preview}
        if preview.reason != "placement":
            name = f"cube_{which}"
            if getattr(snapshot.scenario, name) != placement:
                changes["scenario"] = snapshot.scenario.replace(**{name: placement})
                changes["scene"] = snapshot.scene.for_scenario(changes["scenario"])
        scenario = changes.get("scenario", snapshot.scenario)
        if final and scenario != origin:
            changes["history"] = _pushed(snapshot.history, origin)
        if "scenario" in changes:
            self.context.state.clear_results(**changes)
        else:
            self.context.state.update(**changes)
        return preview

    def grasp_preview(
        self, scene: Scene, scenario: Scenario, which: str, placement: Placement, thorough: bool
    ) -> GraspPreview:
        problem = cube_placement_problem(scenario, placement)
        if problem is not None:
            return GraspPreview(placement, False, "placement", problem)
        resting = resting_placement(scenario, placement)  # where the task grasps it
        if thorough:
            result = solve_grasp(scene, resting, options=RELEASE_GRASP)
        else:
            warm = self._warm_q[which]
            if warm is None and which == "goal":
                warm = self._warm_q["start"]
            result = solve_grasp(scene, resting, warm, DRAG_GRASP)
        if result.ok:
            self._warm_q[which] = result.q
        return GraspPreview(
            placement, result.ok, result.reason, result.message, result.q, result.seconds
        )

    def refresh_previews(self) -> list[Job]:
        """Re-check both cubes against the current scene (after a scene change)."""
        scenario = self.context.state.snapshot().scenario
        return [
            self.context.jobs.submit(
                f"preview:{which}",
                lambda cancel, which=which: self._recheck(which, cube_of(scenario, which)),
            )
            for which in CUBES
        ]

    def _recheck(self, which: str, placement: Placement) -> GraspPreview:
        snapshot = self.context.state.snapshot()
        preview = self.grasp_preview(snapshot.scene, snapshot.scenario, which, placement, True)
        self.context.state.update(**{which: preview})
        return preview

    def move_obstacle(self, index: int, placement: Placement, final: bool = True) -> Job:
        """Move obstacle `index`; at release (`final`) build the new Scene and swap it in."""
        origin = self._edit_origin(f"obstacle:{index}", final)
        return self.context.jobs.submit(
            "obstacle",
            lambda cancel: self._move_obstacle(index, placement, final, origin),
            on_error=lambda error: self.context.notifier.error("Moving the obstacle", error),
        )

    def _move_obstacle(self, index: int, placement: Placement, final: bool, origin: Scenario):
        scenario = self.context.state.snapshot().scenario
        obstacles = list(scenario.obstacles)
        obstacle = obstacles[index]
        obstacles[index] = dataclasses.replace(obstacle, placement=placement)
        try:
            candidate = scenario.replace(obstacles=tuple(obstacles))
        except ScenarioError as error:
            problem = failure(
                f"Obstacle {obstacle.name}", "placement", f"{error.problem} ({error.field})"
            )
            self._say_obstacle_problem(problem, (index, placement) if final else None)
            return None
        if not final:
            self._say_obstacle_problem("")
            return None
        self.apply_scenario(
            candidate, history=_pushed(self.context.state.snapshot().history, origin)
        )
        return candidate

    # ------------------------------------------------------------------ whole scenarios

    def _say_obstacle_problem(self, problem: str, dropped=None) -> None:
        """Only when it changes: a drag sends many events, each would redraw every panel.
        `dropped`: (index, placement) of a refused release, where the obstacle stays."""
        snapshot = self.context.state.snapshot()
        if (snapshot.obstacle_problem, snapshot.obstacle_dropped) != (problem, dropped):
            self.context.state.update(obstacle_problem=problem, obstacle_dropped=dropped)

    def apply_scenario(self, scenario: Scenario, **changes) -> None:
        """Make `scenario` current (its scene built here if the world changed), check both
        cubes, forget the results (preview thread: an obstacle move, Undo, a load)."""
        self.context.runner.cancel(discard=True)
        snapshot = self.context.state.snapshot()
        scene = snapshot.scene.for_scenario(scenario)  # built here when the world changed
        if scenario.world_key() != snapshot.scenario.world_key():  # the worker builds it too
            self.context.runner.prepare(scenario)
            if (scenario.robot, scenario.robot_base) != (
                snapshot.scenario.robot,
                snapshot.scenario.robot_base,
            ):  # another robot's grasps start nothing here
                self._warm_q = {which: None for which in CUBES}
        previews = {
            which: self.grasp_preview(scene, scenario, which, cube_of(scenario, which), True)
            for which in CUBES
        }
        self.context.state.clear_results(
            scenario=scenario,
            scene=scene,
            obstacle_problem="",
            obstacle_dropped=None,
            **previews,
            **changes,
        )

    def undo(self) -> Job:
        """Take back the last scene edit."""
        return self.context.jobs.submit(
            "undo",
            lambda cancel: self._undo(),
            on_error=lambda error: self.context.notifier.error("Undo", error),
        )

    def _undo(self) -> Scenario | None:
        history = self.context.state.snapshot().history
        if not history:
            return None
        self.context.state.update(busy="undo")
        try:
            self.apply_scenario(history[-1], history=history[:-1])
        finally:
            self.context.state.update(busy=None)
        return history[-1]


def cube_of(scenario: Scenario, which: str) -> Placement:
    """The start or the goal cube's placement."""
    return scenario.cube_start if which == "start" else scenario.cube_goal


def _pushed(history: tuple[Scenario, ...], scenario: Scenario) -> tuple[Scenario, ...]:
    return (*history, scenario)[-UNDO_DEPTH:]
