"""The scene panel: robot, table, obstacles, start and goal cubes, their gizmos, Undo.

Dragging the start or goal cube's gizmo (moves in the table plane and yaw only; the cube
snaps to its resting height) runs the grasp IK live in the preview thread: the robot
follows the start cube, a translucent ghost shows the goal grasp, and an invalid
placement turns the cube red with the reason in the panel, in the grasp's own words
(unreachable, collision with the named links, joint_limits, not_converged) or
"placement" (not on the table, in an obstacle). Drag updates are keyed jobs, so a burst
of them becomes one IK solve of the latest placement, warm-started from the last good
grasp of that cube (one attempt, well under a millisecond); at release the grasp is
solved as the pipeline's grasp stage solves it, so both say the same.

Obstacles are edited only with "Edit obstacles" on, which also locks the cubes: the
cube's gizmo and the wall's can overlap, and only one of them may take the drag. At
release an obstacle move builds a new Scene in the preview thread and swaps it in.

Every committed move (a release, a call from code) can be taken back with Undo (the
last `UNDO_DEPTH`). `move_cube` and `move_obstacle` are what the gizmo callbacks call;
tests and scripts call them too. What is drawn comes from the state, in `render`: a
gizmo is set from it whenever it is not being dragged, so a load, an Undo or a move from
code puts every gizmo where the scenario says.
"""

from __future__ import annotations

import dataclasses
import threading
from typing import TYPE_CHECKING

import numpy as np
import viser

from panels.camera import View, framing
from panels.jobs import Job
from panels.robot_view import RobotView
from panels.rotations import wxyz, yaw_of, yaw_wxyz
from panels.state import UNDO_DEPTH, GraspPreview, Snapshot
from panels.widgets import failure, set_disabled
from workbench import palette
from workbench.grasp import GraspOptions, solve_grasp
from workbench.scenario import (
    TABLE_TOP_SIZE,
    Placement,
    Scenario,
    ScenarioError,
    cube_placement_problem,
)
from workbench.scene import Scene
from workbench.task import resting_placement

if TYPE_CHECKING:
    from panels.app import WorkbenchApp

CUBES = ("start", "goal")
COLORS = {
    "start": palette.START,
    "goal": palette.GOAL,
    "invalid": palette.INVALID,
    "table": palette.TABLE,
    "obstacle": palette.OBSTACLE,
}
GOAL_OPACITY = 0.45
GHOST_TINT = (*(c / 255 for c in palette.GOAL), 0.3)
DRAG_GRASP = GraspOptions(restarts=0)
"""While dragging: one warm-started attempt, so that the preview keeps up with the mouse."""
RELEASE_GRASP = GraspOptions()
"""At release: the grasp stage's own solve (from the rest posture, restarts included)."""
POSE_TOLERANCE = 1e-6


class ScenePanel:
    def __init__(self, app: WorkbenchApp):
        self.app = app
        server = app.server
        with server.gui.add_folder("Scene"):
            self.cube_status = {
                "start": server.gui.add_markdown("**Start cube**: checking..."),
                "goal": server.gui.add_markdown("**Goal cube**: checking..."),
            }
            self.obstacle_status = server.gui.add_markdown("")
            self.undo_button = server.gui.add_button(
                "Undo", disabled=True, hint=f"Take back the last scene edit (up to {UNDO_DEPTH})"
            )
            self.reset_view_button = server.gui.add_button(
                "Reset view", hint="Frame the robot, the start and the goal (as at a Load)"
            )
            self.edit_obstacles = server.gui.add_checkbox(
                "Edit obstacles", False, hint="Drag the obstacles (the cubes are locked meanwhile)"
            )
            self.collisions_checkbox = server.gui.add_checkbox("Collision geometry", False)
            self.frames_checkbox = server.gui.add_checkbox("Hand and hook frames", False)
            self.ghost_checkbox = server.gui.add_checkbox("Goal grasp (ghost)", True)
            self.shadows_checkbox = server.gui.add_checkbox(
                "Shadows", False, hint="Off by default: software-rendered pages run 2x faster"
            )
        self.undo_button.on_click(lambda _: self.undo())
        self.reset_view_button.on_click(lambda _: self.reset_view())
        for toggle in (
            self.edit_obstacles,
            self.collisions_checkbox,
            self.frames_checkbox,
            self.ghost_checkbox,
            self.shadows_checkbox,
        ):
            toggle.on_update(lambda _: app.renderer.invalidate())
        self._lock = threading.Lock()
        self._dragging: set[str] = set()
        self._edit_origins: dict[str, Scenario] = {}
        # The last verified grasp of each cube: the warm start of its next drag preview.
        # Only the preview thread reads and writes it.
        self._warm_q: dict[str, np.ndarray | None] = {"start": None, "goal": None}
        self._drawn_world: tuple | None = None
        self._toggles: tuple | None = None
        self._robot_drawn: tuple | None = None
        """(profile, base) of the robot views drawn."""
        self._generation = 0
        self.robot: RobotView | None = None
        self.ghost: RobotView | None = None
        self._environment: list = []
        self.obstacle_gizmos: list[viser.TransformControlsHandle] = []
        self.obstacle_boxes: list[viser.BoxHandle] = []
        self.cube_gizmos: dict[str, viser.TransformControlsHandle] = {}
        self.cube_boxes: dict[str, viser.BoxHandle] = {}
        self.hook_frames: list[viser.FrameHandle] = []

    def draw_scene(self) -> None:
        """The floor, the robots, the table, the obstacles and the cubes, once, after every
        panel's GUI: a new tab gets its messages in the order they were made, and a batch of
        GUI alone is applied at once, while one with meshes waits for the scene's first
        frame (with software WebGL, seconds of shader compiling), so the panel comes first."""
        server = self.app.server
        server.scene.add_grid("/floor", width=4.0, height=4.0, cell_size=0.25, position=(0, 0, 0))
        snapshot = self.app.state.snapshot()
        self._draw_world(snapshot.scenario, snapshot.scene)
        self._add_cubes(snapshot.scenario, snapshot.scene)

    # ------------------------------------------------------------------ drawing

    def render(self, snapshot: Snapshot) -> None:
        scenario = snapshot.scenario
        if scenario.world_key() != self._drawn_world:
            self._draw_world(scenario, snapshot.scene)
        editing = bool(self.edit_obstacles.value)
        dropped = dict([snapshot.obstacle_dropped] if snapshot.obstacle_dropped else [])
        for index, (gizmo, obstacle) in enumerate(zip(self.obstacle_gizmos, scenario.obstacles)):
            _lock_gizmo(gizmo, not editing)
            if f"obstacle:{index}" not in self._dragged():  # where the user left it
                self._place(gizmo, dropped.get(index, obstacle.placement))
            refused = snapshot.obstacle_problem.startswith(f"**Obstacle {obstacle.name}**")
            self.obstacle_boxes[index].color = COLORS["invalid" if refused else "obstacle"]
        self.obstacle_status.content = snapshot.obstacle_problem
        for which in CUBES:
            preview = getattr(snapshot, which)
            gizmo = self.cube_gizmos[which]
            _lock_gizmo(gizmo, editing)
            if which not in self._dragged():  # where the user left it, refused or not
                self._place(gizmo, _cube(scenario, which) if preview is None else preview.placement)
            ok = preview is None or preview.ok
            self.cube_boxes[which].color = COLORS[which if ok else "invalid"]
            self.cube_status[which].content = _cube_status(which, preview)
        goal = snapshot.goal
        if goal is not None and goal.q is not None and np.all(np.isfinite(goal.q)):
            self.ghost.display(goal.q)
        set_disabled(self.undo_button, not snapshot.history or snapshot.busy is not None)
        self._apply_toggles()

    def tick(self, now: float, snapshot: Snapshot) -> None:
        """Nothing live: the scene changes with the state only."""

    def _dragged(self) -> set[str]:
        with self._lock:
            return set(self._dragging)

    def _place(self, gizmo, placement: Placement) -> None:
        """Set a gizmo to `placement` when it is not there already."""
        position, wxyz = np.asarray(gizmo.position), np.asarray(gizmo.wxyz)
        target = yaw_wxyz(placement.yaw)
        turned = min(np.abs(wxyz - target).max(), np.abs(wxyz + target).max())
        if np.abs(position - placement.xyz).max() > POSE_TOLERANCE or turned > POSE_TOLERANCE:
            gizmo.position = placement.xyz
            gizmo.wxyz = target

    def _draw_world(self, scenario: Scenario, scene: Scene) -> None:
        """The table and the obstacles (new names each time: a page keeps the state of a
        gizmo it knew under the same name), the robots if the robot or its base changed,
        and the cubes' size and hooks."""
        server = self.app.server
        if self._robot_drawn != (scenario.robot, scenario.robot_base) or self.robot is None:
            for view in (self.robot, self.ghost):
                if view is not None:
                    view.remove()
            self.robot = RobotView(server, scene, "robot")
            self.ghost = RobotView(server, scene, "ghost", tint=GHOST_TINT, moving_only=True)
            self._robot_drawn = (scenario.robot, scenario.robot_base)
            self._warm_q = {"start": None, "goal": None}
        for handle in self._environment:
            handle.remove()
        self._generation += 1
        table_top = scenario.table_top
        self._environment = [
            server.scene.add_box(
                "/env/table",
                dimensions=TABLE_TOP_SIZE,
                color=COLORS["table"],
                position=table_top.translation,
                wxyz=wxyz(table_top.rotation),
            )
        ]
        self.obstacle_gizmos, self.obstacle_boxes = [], []
        for index, obstacle in enumerate(scenario.obstacles):
            name = f"/env/obstacles/{self._generation}-{index}"
            gizmo = self._gizmo(name, obstacle.placement, 0.15, locked=True)
            box = server.scene.add_box(  # a child of the gizmo: removed with it
                f"{name}/box", dimensions=obstacle.size, color=COLORS["obstacle"]
            )
            gizmo.on_update(self._obstacle_callback(index))
            self._environment.append(gizmo)
            self.obstacle_gizmos.append(gizmo)
            self.obstacle_boxes.append(box)
        for box in self.cube_boxes.values():  # none yet on the first call: _add_cubes
            box.dimensions = scenario.cube.size
        for frame, offset in zip(self.hook_frames, scene.hook_offsets * len(CUBES)):
            frame.position, frame.wxyz = offset.translation, wxyz(offset.rotation)
        self._drawn_world = scenario.world_key()

    def _add_cubes(self, scenario: Scenario, scene: Scene) -> None:
        """The start and goal cubes: made once, moved by `render` (never re-added)."""
        server = self.app.server
        for which in CUBES:
            placement = getattr(scenario, f"cube_{which}")
            gizmo = self._gizmo(f"/cubes/{which}", placement, 0.2, locked=False)
            self.cube_boxes[which] = server.scene.add_box(  # children of the gizmo
                f"/cubes/{which}/box",
                dimensions=scenario.cube.size,
                color=COLORS[which],
                opacity=GOAL_OPACITY if which == "goal" else None,
            )
            for side, offset in zip(("left", "right"), scene.hook_offsets):
                self.hook_frames.append(
                    server.scene.add_frame(
                        f"/cubes/{which}/hook_{side}",
                        axes_length=0.05,
                        axes_radius=0.003,
                        position=offset.translation,
                        wxyz=wxyz(offset.rotation),
                        visible=False,
                    )
                )
            gizmo.on_update(self._cube_callback(which))
            self.cube_gizmos[which] = gizmo

    def _gizmo(self, name: str, placement: Placement, scale: float, locked: bool):
        """A gizmo that moves in its horizontal plane and turns about the vertical only."""
        gizmo = self.app.server.scene.add_transform_controls(
            name,
            scale=scale,
            active_axes=(True, True, False),
            depth_test=False,
            position=placement.xyz,
            wxyz=yaw_wxyz(placement.yaw),
        )
        _lock_gizmo(gizmo, locked)
        return gizmo

    def _apply_toggles(self) -> None:
        """The view options, when they (or the robots, rebuilt for a new base) changed."""
        toggles = (
            bool(self.frames_checkbox.value),
            bool(self.collisions_checkbox.value),
            bool(self.ghost_checkbox.value),
            bool(self.shadows_checkbox.value),
            self.robot,
        )
        if toggles == self._toggles:
            return
        self._toggles = toggles
        frames, collisions, ghost, shadows, _ = toggles
        self.robot.show_hand_frames(frames)
        self.robot.show_collisions(collisions)
        self.ghost.set_visible(ghost)
        self.ghost.display(self.ghost.q)
        for frame in self.hook_frames:
            frame.visible = frames
        self.app.server.scene.configure_default_lights(cast_shadow=shadows)

    def reset_view(self) -> View:
        """Frame the robot, the start and the goal in every open page and in pages opened
        later (panels.camera)."""
        snapshot = self.app.state.snapshot()
        view = framing(snapshot.scene, snapshot.scenario)
        server = self.app.server
        for camera in (server.initial_camera, *(c.camera for c in server.get_clients().values())):
            camera.position = view.position  # viser moves look_at with it: then set it
            camera.look_at = view.look_at
        return view

    # ------------------------------------------------------------------ cubes

    def _cube_callback(self, which: str):
        async def on_update(event: viser.TransformControlsEvent) -> None:
            self._track_drag(which, event.phase)
            if event.phase == "start":
                return
            gizmo = event.target
            placement = self._snap(gizmo.position, gizmo.wxyz)
            final = event.phase == "end"
            self.move_cube(which, placement, final=final, dropped=final)

        return on_update

    def _track_drag(self, key: str, phase: str) -> None:
        with self._lock:
            if phase == "end":
                self._dragging.discard(key)
            else:
                self._dragging.add(key)
        if phase == "end":
            self.app.renderer.invalidate()

    def _snap(self, position, wxyz) -> Placement:
        """The gizmo's placement as a cube resting on the table: its xy and yaw, the rest height."""
        rest_z = self.app.state.snapshot().scenario.cube_rest_z
        return Placement((float(position[0]), float(position[1]), rest_z), yaw_of(wxyz))

    def move_cube(
        self, which: str, placement: Placement, final: bool = True, dropped: bool = False
    ) -> Job:
        """Move the start or goal cube and preview its grasp (in the preview thread).

        A drag in progress (`final=False`) gets one fast IK attempt; a release or a call
        from code gets the grasp stage's full solve and becomes one Undo step. A move
        stops the running job (a plan for the old cube). `dropped` (a gizmo's release):
        once the grasp is checked, the run panel replans if "Replan on drop" is on
        (`RunPanel.dropped`). Returns the preview job.
        """
        if which not in CUBES:
            raise ValueError(f"no cube {which!r} (expected one of {CUBES})")
        origin = self._edit_origin(which, final)
        self.app.runner.cancel(discard=True)
        return self.app.jobs.submit(
            f"preview:{which}",
            lambda cancel: self._dropped(self._preview(which, placement, final, origin), dropped),
            on_error=lambda error: self.app.notifier.error(f"Grasp preview of the {which}", error),
        )

    def _dropped(self, preview: GraspPreview, dropped: bool) -> GraspPreview:
        """After a release's preview (preview thread): the run panel may replan."""
        if dropped:
            self.app.run_panel.dropped()
        return preview

    def _edit_origin(self, key: str, final: bool) -> Scenario:
        """The scenario before the edit that this move is part of (a drag is one edit)."""
        current = self.app.state.snapshot().scenario
        with self._lock:
            if final:
                return self._edit_origins.pop(key, current)
            return self._edit_origins.setdefault(key, current)

    def _preview(self, which: str, placement: Placement, final: bool, origin: Scenario):
        """Check the placement and solve its grasp; update the shared state."""
        snapshot = self.app.state.snapshot()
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
            self.app.state.clear_results(**changes)
        else:
            self.app.state.update(**changes)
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
        scenario = self.app.state.snapshot().scenario
        return [
            self.app.jobs.submit(
                f"preview:{which}",
                lambda cancel, which=which: self._recheck(which, _cube(scenario, which)),
            )
            for which in CUBES
        ]

    def _recheck(self, which: str, placement: Placement) -> GraspPreview:
        snapshot = self.app.state.snapshot()
        preview = self.grasp_preview(snapshot.scene, snapshot.scenario, which, placement, True)
        self.app.state.update(**{which: preview})
        return preview

    # ------------------------------------------------------------------ obstacles

    def _obstacle_callback(self, index: int):
        async def on_update(event: viser.TransformControlsEvent) -> None:
            self._track_drag(f"obstacle:{index}", event.phase)
            if event.phase == "start":
                return
            gizmo = event.target
            z = self.app.state.snapshot().scenario.obstacles[index].placement.xyz[2]
            position = gizmo.position
            placement = Placement((float(position[0]), float(position[1]), z), yaw_of(gizmo.wxyz))
            self.move_obstacle(index, placement, final=event.phase == "end")

        return on_update

    def move_obstacle(self, index: int, placement: Placement, final: bool = True) -> Job:
        """Move obstacle `index`; at release (`final`) build the new Scene and swap it in."""
        origin = self._edit_origin(f"obstacle:{index}", final)
        return self.app.jobs.submit(
            "obstacle",
            lambda cancel: self._move_obstacle(index, placement, final, origin),
            on_error=lambda error: self.app.notifier.error("Moving the obstacle", error),
        )

    def _move_obstacle(self, index: int, placement: Placement, final: bool, origin: Scenario):
        scenario = self.app.state.snapshot().scenario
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
        self.apply_scenario(candidate, history=_pushed(self.app.state.snapshot().history, origin))
        return candidate

    # ------------------------------------------------------------------ whole scenarios

    def _say_obstacle_problem(self, problem: str, dropped=None) -> None:
        """Only when it changes: a drag sends many events, each would redraw every panel.
        `dropped`: (index, placement) of a refused release, where the obstacle stays."""
        snapshot = self.app.state.snapshot()
        if (snapshot.obstacle_problem, snapshot.obstacle_dropped) != (problem, dropped):
            self.app.state.update(obstacle_problem=problem, obstacle_dropped=dropped)

    def apply_scenario(self, scenario: Scenario, **changes) -> None:
        """Make `scenario` current (its scene built here if the world changed), check both
        cubes, forget the results (preview thread: an obstacle move, Undo, a load)."""
        self.app.runner.cancel(discard=True)
        snapshot = self.app.state.snapshot()
        if scenario.world_key() == snapshot.scenario.world_key():
            scene = snapshot.scene.for_scenario(scenario)
        else:  # another world: built here, and the worker told to build it too
            scene = Scene(scenario, self.app.assets_dir)
            self.app.runner.prepare(scenario)
        previews = {
            which: self.grasp_preview(scene, scenario, which, _cube(scenario, which), True)
            for which in CUBES
        }
        self.app.state.clear_results(
            scenario=scenario,
            scene=scene,
            obstacle_problem="",
            obstacle_dropped=None,
            **previews,
            **changes,
        )

    def undo(self) -> Job:
        """Take back the last scene edit."""
        return self.app.jobs.submit(
            "undo",
            lambda cancel: self._undo(),
            on_error=lambda error: self.app.notifier.error("Undo", error),
        )

    def _undo(self) -> Scenario | None:
        history = self.app.state.snapshot().history
        if not history:
            return None
        self.app.state.update(busy="undo")
        try:
            self.apply_scenario(history[-1], history=history[:-1])
        finally:
            self.app.state.update(busy=None)
        return history[-1]


def _cube(scenario: Scenario, which: str) -> Placement:
    return scenario.cube_start if which == "start" else scenario.cube_goal


def _lock_gizmo(gizmo, locked: bool) -> None:
    """Hide a gizmo's handles (`locked`) or show them; the node and its children stay."""
    for prop in ("disable_axes", "disable_sliders", "disable_rotations"):
        if getattr(gizmo, prop) != locked:
            setattr(gizmo, prop, locked)


def _pushed(history: tuple[Scenario, ...], scenario: Scenario) -> tuple[Scenario, ...]:
    return (*history, scenario)[-UNDO_DEPTH:]


def _cube_status(which: str, preview: GraspPreview | None) -> str:
    title = "Start cube" if which == "start" else "Goal cube"
    if preview is None:
        return f"**{title}**: checking..."
    if preview.ok:
        return f"**{title}**: grasp ok ({preview.seconds * 1e3:.1f} ms)"
    return failure(title, preview.reason, preview.message)
