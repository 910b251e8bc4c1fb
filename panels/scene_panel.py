"""The scene panel: robot, table, obstacles, start and goal cubes, and their gizmos.

Dragging the start or goal cube's gizmo (moves in the table plane and yaw only; the cube
snaps to its resting height) runs the grasp IK live in the job worker: the robot follows
the start cube, a translucent ghost shows the goal grasp, and an invalid placement turns
the cube red with the reason in the panel (unreachable, collision with the named links,
joint limits, not on the table, overlapping an obstacle). Drag updates are keyed jobs, so
a burst of them becomes one IK solve of the latest placement; the IK is warm-started from
the last good grasp of that cube (two or three iterations, well under a millisecond).
During a drag the IK makes one attempt; at release it may restart from other postures.

Dragging an obstacle checks the scenario at once (a cube must not overlap it) and, at
release, builds a new Scene from the new scenario in the worker and swaps it in.

`move_cube` and `move_obstacle` are what the gizmo callbacks call; tests and scripts call
them too (setting a gizmo's pose from Python does not fire its callbacks).
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
import viser

from panels.jobs import Job
from panels.robot_view import RobotView, se3_wxyz
from panels.state import GraspPreview, scene_for
from panels.widgets import failure
from workbench.grasp import GraspOptions, solve_grasp
from workbench.scenario import (
    TABLE_TOP_CENTER_Z,
    TABLE_TOP_SIZE,
    Placement,
    Scenario,
    ScenarioError,
    cube_placement_problem,
)
from workbench.scene import Scene

if TYPE_CHECKING:
    from panels.app import WorkbenchApp

CUBES = ("start", "goal")
COLORS = {
    "start": (50, 120, 230),
    "goal": (60, 190, 90),
    "invalid": (225, 35, 35),
    "table": (205, 180, 140),
    "obstacle": (150, 150, 160),
}
GOAL_OPACITY = 0.45
GHOST_TINT = (0.35, 0.85, 0.45, 0.3)
DRAG_GRASP = GraspOptions(restarts=0)
"""While dragging: one warm-started attempt, so that the preview keeps up with the mouse."""
RELEASE_GRASP = GraspOptions()
"""At release: the full solve, restarts included."""


def placement_wxyz(placement: Placement) -> np.ndarray:
    return np.array([math.cos(placement.yaw / 2), 0.0, 0.0, math.sin(placement.yaw / 2)])


def yaw_of(wxyz) -> float:
    """The yaw of a viser (w, x, y, z) quaternion (its tilt is dropped)."""
    w, x, y, z = (float(v) for v in wxyz)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class ScenePanel:
    def __init__(self, app: WorkbenchApp):
        self.app = app
        server = app.server
        snapshot = app.state.snapshot()
        with server.gui.add_folder("Scene"):
            self.cube_status = {
                "start": server.gui.add_markdown("**Start cube**: checking..."),
                "goal": server.gui.add_markdown("**Goal cube**: checking..."),
            }
            self.obstacle_status = server.gui.add_markdown("")
            self.collisions_checkbox = server.gui.add_checkbox("Collision geometry", False)
            self.frames_checkbox = server.gui.add_checkbox("Hand and hook frames", False)
            self.ghost_checkbox = server.gui.add_checkbox("Goal grasp (ghost)", True)
            self.shadows_checkbox = server.gui.add_checkbox(
                "Shadows", False, hint="Off by default: software-rendered pages run 2x faster"
            )
        self.collisions_checkbox.on_update(lambda _: self._apply_toggles())
        self.frames_checkbox.on_update(lambda _: self._apply_toggles())
        self.ghost_checkbox.on_update(lambda _: self._apply_toggles())
        self.shadows_checkbox.on_update(lambda _: self._apply_shadows())
        self._apply_shadows()
        server.scene.add_grid("/floor", width=4.0, height=4.0, cell_size=0.25, position=(0, 0, 0))
        self._robot_key = None
        """(profile, base) of the robots drawn: others need them drawn anew."""
        self.robot: RobotView | None = None
        self.ghost: RobotView | None = None
        self._environment: list[viser.SceneNodeHandle] = []
        self.cube_gizmos: dict[str, viser.TransformControlsHandle] = {}
        self.cube_boxes: dict[str, viser.BoxHandle] = {}
        self.hook_frames: list[viser.FrameHandle] = []
        self.obstacle_gizmos: list[viser.TransformControlsHandle] = []
        self.obstacle_boxes: list[viser.BoxHandle] = []
        # Last verified grasp of each cube: the warm start of its next preview. Only the job
        # worker reads and writes it.
        self._warm_q: dict[str, np.ndarray | None] = {"start": None, "goal": None}
        self.show(snapshot.scenario, snapshot.scene)

    # ------------------------------------------------------------------ drawing

    def show(self, scenario: Scenario, scene: Scene) -> None:
        """Draw a (new) scenario: environment, cubes, gizmos; robots rebuilt if the robot or
        its base changed."""
        server = self.app.server
        if self._robot_key != (scenario.robot, scenario.robot_base) or self.robot is None:
            for view in (self.robot, self.ghost):
                if view is not None:
                    view.remove()
            self.robot = RobotView(server, scene, "robot")
            self.ghost = RobotView(server, scene, "ghost", tint=GHOST_TINT, moving_only=True)
            self._robot_key = (scenario.robot, scenario.robot_base)
            self._warm_q = {"start": None, "goal": None}
        for handle in self._environment:
            handle.remove()
        self._environment = []
        self.hook_frames = []
        table_top = scenario.table.se3() * pin.SE3(np.eye(3), np.array([0, 0, TABLE_TOP_CENTER_Z]))
        self._keep(
            server.scene.add_box(
                "/env/table",
                dimensions=TABLE_TOP_SIZE,
                color=COLORS["table"],
                position=table_top.translation,
                wxyz=se3_wxyz(table_top),
            )
        )
        self.obstacle_gizmos, self.obstacle_boxes = [], []
        for index, obstacle in enumerate(scenario.obstacles):
            gizmo = self._gizmo(f"/env/obstacles/{index}", obstacle.placement, 0.15)
            box = server.scene.add_box(  # a child of the gizmo: removed with it
                f"/env/obstacles/{index}/box", dimensions=obstacle.size, color=COLORS["obstacle"]
            )
            gizmo.on_update(self._obstacle_callback(index))
            self.obstacle_gizmos.append(gizmo)
            self.obstacle_boxes.append(box)
        for which in CUBES:
            placement = scenario.cube_start if which == "start" else scenario.cube_goal
            gizmo = self._gizmo(f"/cubes/{which}", placement, 0.2)
            self.cube_boxes[which] = server.scene.add_box(  # children of the gizmo, like
                f"/cubes/{which}/box",  # the hook frames: removed with it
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
                        wxyz=se3_wxyz(offset),
                        visible=self.frames_checkbox.value,
                    )
                )
            gizmo.on_update(self._cube_callback(which))
            self.cube_gizmos[which] = gizmo
        self.obstacle_status.content = ""
        self._apply_toggles()

    def _gizmo(self, name: str, placement: Placement, scale: float):
        """A gizmo that moves in its horizontal plane and turns about the vertical only."""
        return self._keep(
            self.app.server.scene.add_transform_controls(
                name,
                scale=scale,
                active_axes=(True, True, False),
                depth_test=False,
                position=placement.xyz,
                wxyz=placement_wxyz(placement),
            )
        )

    def _keep(self, handle):
        self._environment.append(handle)
        return handle

    def _apply_shadows(self):
        self.app.server.scene.configure_default_lights(cast_shadow=self.shadows_checkbox.value)

    def _apply_toggles(self):
        collisions, frames = self.collisions_checkbox.value, self.frames_checkbox.value
        for view in (self.robot, self.ghost):
            view.show_hand_frames(frames and view is self.robot)
        self.robot.show_collisions(collisions)
        self.ghost.set_visible(self.ghost_checkbox.value)
        if self.ghost_checkbox.value:
            self.ghost.display(self.ghost.q)
        for frame in self.hook_frames:
            frame.visible = frames

    # ------------------------------------------------------------------ cubes

    def _cube_callback(self, which: str):
        async def on_update(event: viser.TransformControlsEvent) -> None:
            if event.phase == "start":
                return
            gizmo = event.target
            placement = self._snap(gizmo.position, gizmo.wxyz)
            self.move_cube(which, placement, final=event.phase == "end", move_gizmo=False)

        return on_update

    def _snap(self, position, wxyz) -> Placement:
        """The gizmo's pose as a cube resting on the table: its xy and yaw, the rest height."""
        rest_z = self.app.state.snapshot().scenario.cube_rest_z
        return Placement((float(position[0]), float(position[1]), rest_z), yaw_of(wxyz))

    def move_cube(
        self, which: str, placement: Placement, final: bool = True, move_gizmo: bool = True
    ) -> Job:
        """Move the start or goal cube and preview its grasp (in the job worker).

        A drag in progress (`final=False`) gets one fast IK attempt; a release or a call
        from code gets the full solve, and forgets the plan made for the old placement.
        Cancels the running job (a stale plan). Returns the preview job.
        """
        if which not in CUBES:
            raise ValueError(f"no cube {which!r} (expected one of {CUBES})")
        gizmo = self.cube_gizmos[which]
        if move_gizmo or abs(float(gizmo.position[2]) - placement.xyz[2]) > 1e-6:
            gizmo.position = placement.xyz
            gizmo.wxyz = placement_wxyz(placement)
        return self.submit_preview(which, placement, thorough=final, clear=final, cancel=True)

    def submit_preview(
        self, which: str, placement: Placement, thorough: bool, clear: bool, cancel: bool
    ) -> Job:
        """Queue a grasp preview; `cancel` stops the running job (a plan for the old cube)."""
        return self.app.jobs.submit(
            f"preview:{which}",
            lambda cancel: self._preview(which, placement, thorough, clear),
            on_done=lambda preview: self.show_preview(which, preview),
            on_error=lambda error: self.app.notifier.error(f"Grasp preview of the {which}", error),
            cancel_running=cancel,
        )

    def _preview(self, which: str, placement: Placement, thorough: bool, clear: bool):
        """Check the placement and solve its grasp; update the shared state (worker only)."""
        snapshot = self.app.state.snapshot()
        scenario = snapshot.scenario
        preview = self.grasp_preview(snapshot.scene, scenario, which, placement, thorough)
        changes = {which: preview}
        if preview.reason != "placement":
            name = "cube_start" if which == "start" else "cube_goal"
            if getattr(scenario, name) != placement:
                changes["scenario"] = scenario.replace(**{name: placement})
                changes["scene"] = scene_for(snapshot.scene, changes["scenario"])
        self.app.state.update(**changes)
        if clear:
            self.app.clear_results()
        return preview

    def grasp_preview(
        self, scene: Scene, scenario: Scenario, which: str, placement: Placement, thorough: bool
    ) -> GraspPreview:
        problem = cube_placement_problem(scenario, placement)
        if problem is not None:
            return GraspPreview(placement, False, "placement", problem)
        warm = self._warm_q[which]
        if warm is None and which == "goal":
            warm = self._warm_q["start"]
        result = solve_grasp(scene, placement, warm, RELEASE_GRASP if thorough else DRAG_GRASP)
        if result.ok:
            self._warm_q[which] = result.q
        return GraspPreview(
            placement, result.ok, result.reason, result.message, result.q, result.seconds
        )

    def show_preview(self, which: str, preview: GraspPreview) -> None:
        box = self.cube_boxes[which]
        box.color = COLORS[which] if preview.ok else COLORS["invalid"]
        title = "Start cube" if which == "start" else "Goal cube"
        if preview.ok:
            text = f"**{title}**: grasp ok ({preview.seconds * 1e3:.1f} ms)"
        else:
            text = failure(title, preview.reason, preview.message)
        self.cube_status[which].content = text
        if preview.q is not None and np.all(np.isfinite(preview.q)):
            view = self.robot if which == "start" else self.ghost
            view.display(preview.q)

    def refresh_previews(self) -> list[Job]:
        """Re-check both cubes against the current scene (after a scene change)."""
        scenario = self.app.state.snapshot().scenario
        return [
            self.submit_preview(which, getattr(scenario, f"cube_{which}"), True, False, False)
            for which in CUBES
        ]

    # ------------------------------------------------------------------ obstacles

    def _obstacle_callback(self, index: int):
        async def on_update(event: viser.TransformControlsEvent) -> None:
            if event.phase == "start":
                return
            gizmo = event.target
            z = self.app.state.snapshot().scenario.obstacles[index].placement.xyz[2]
            position = gizmo.position
            placement = Placement((float(position[0]), float(position[1]), z), yaw_of(gizmo.wxyz))
            self.move_obstacle(index, placement, final=event.phase == "end", move_gizmo=False)

        return on_update

    def move_obstacle(
        self, index: int, placement: Placement, final: bool = True, move_gizmo: bool = True
    ) -> Job:
        """Move obstacle `index`; at release (`final`) rebuild the Scene and swap it in."""
        if move_gizmo:
            gizmo = self.obstacle_gizmos[index]
            gizmo.position = placement.xyz
            gizmo.wxyz = placement_wxyz(placement)
        return self.app.jobs.submit(
            "obstacle",
            lambda cancel: self._rebuild(index, placement, final),
            on_error=lambda error: self.app.notifier.error("Moving the obstacle", error),
            cancel_running=True,
        )

    def _rebuild(self, index: int, placement: Placement, final: bool) -> Scenario | None:
        scenario = self.app.state.snapshot().scenario
        obstacles = list(scenario.obstacles)
        obstacle = obstacles[index]
        obstacles[index] = dataclasses.replace(obstacle, placement=placement)
        try:
            candidate = scenario.replace(obstacles=tuple(obstacles))
        except ScenarioError as error:
            self.obstacle_boxes[index].color = COLORS["invalid"]
            self.obstacle_status.content = failure(
                f"Obstacle {obstacle.name}", "placement", f"{error.problem} ({error.field})"
            )
            return None
        self.obstacle_boxes[index].color = COLORS["obstacle"]
        self.obstacle_status.content = ""
        if not final:
            return None
        scene = Scene(candidate, self.app.assets_dir)
        self.app.state.update(scenario=candidate, scene=scene)
        self.app.clear_results()
        for which in CUBES:
            preview = self.grasp_preview(
                scene, candidate, which, getattr(candidate, f"cube_{which}"), True
            )
            self.app.state.update(**{which: preview})
            self.show_preview(which, preview)
        return candidate
