"""The scene panel: robot, table, obstacles, start and goal cubes, their gizmos, Undo.

Dragging the start or goal cube's gizmo (moves in the table plane and yaw only; the cube
snaps to its resting height) runs the grasp IK live in the preview thread
(panels.scene_edits): the robot follows the start cube, a translucent ghost shows the
goal grasp, and an invalid placement turns the cube red with the reason in the panel, in
the grasp's own words (unreachable, collision with the named links, joint_limits,
not_converged) or "placement" (not on the table, in an obstacle). Drag updates are keyed
jobs, so a burst of them becomes one IK solve of the latest placement, warm-started from
the last good grasp of that cube; at release the grasp is solved as the pipeline's grasp
stage solves it, so both say the same, and then `on_drop` runs (the run panel replans).

Obstacles are edited only with "Edit obstacles" on, which also locks the cubes: the
cube's gizmo and the wall's can overlap, and only one of them may take the drag. At
release an obstacle move builds a new Scene in the preview thread and swaps it in.

Every committed move can be taken back with Undo (the last `UNDO_DEPTH`). What is drawn
comes from the state, in `render`: a gizmo is set from it whenever it is not being
dragged, so a load, an Undo or a move from code puts every gizmo where the scenario says.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np
import viser

from panels.camera import View, frame_all
from panels.context import ORDER, PageContext
from panels.jobs import Job
from panels.robot_view import RobotView
from panels.rotations import wxyz, yaw_of, yaw_wxyz
from panels.scene_edits import CUBES, SceneEdits, cube_of
from panels.state import UNDO_DEPTH, GraspPreview, Snapshot
from panels.widgets import failure, set_disabled
from workbench import palette
from workbench.scenario import TABLE_TOP_SIZE, Placement, Scenario
from workbench.scene import Scene

COLORS = {
    "start": palette.START,
    "goal": palette.GOAL,
    "invalid": palette.INVALID,
    "table": palette.TABLE,
    "obstacle": palette.OBSTACLE,
}
GOAL_OPACITY = 0.45
GHOST_TINT = (*(c / 255 for c in palette.GOAL), 0.3)
POSE_TOLERANCE = 1e-6


class ScenePanel:
    def __init__(self, context: PageContext, edits: SceneEdits, on_drop: Callable[[], object]):
        self.context = context
        self.edits = edits
        self.on_drop = on_drop
        """What a cube's release does once its grasp is checked (preview thread)."""
        server = context.server
        with server.gui.add_folder("Scene", order=ORDER["Scene"]):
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
        self.undo_button.on_click(lambda _: self.edits.undo())
        self.reset_view_button.on_click(lambda _: self.reset_view())
        for toggle in (
            self.edit_obstacles,
            self.collisions_checkbox,
            self.frames_checkbox,
            self.ghost_checkbox,
            self.shadows_checkbox,
        ):
            toggle.on_update(lambda _: context.renderer.invalidate())
        self._lock = threading.Lock()
        self._dragging: set[str] = set()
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
        server = self.context.server
        server.scene.add_grid("/floor", width=4.0, height=4.0, cell_size=0.25, position=(0, 0, 0))
        snapshot = self.context.state.snapshot()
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
                self._place(
                    gizmo, cube_of(scenario, which) if preview is None else preview.placement
                )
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
        server = self.context.server
        if self._robot_drawn != (scenario.robot, scenario.robot_base) or self.robot is None:
            for view in (self.robot, self.ghost):
                if view is not None:
                    view.remove()
            self.robot = RobotView(server, scene, "robot")
            self.ghost = RobotView(server, scene, "ghost", tint=GHOST_TINT, moving_only=True)
            self._robot_drawn = (scenario.robot, scenario.robot_base)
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
        server = self.context.server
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
        gizmo = self.context.server.scene.add_transform_controls(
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
        self.context.server.scene.configure_default_lights(cast_shadow=shadows)

    def reset_view(self) -> View:
        """Frame the robot, the start and the goal (`panels.camera.frame_all`)."""
        return frame_all(self.context.server, self.context.state.snapshot())

    def robot_view(self) -> RobotView | None:
        """The robot as drawn (another one after a load of another robot)."""
        return self.robot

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
            self.context.renderer.invalidate()

    def _snap(self, position, wxyz) -> Placement:
        """The gizmo's placement as a cube resting on the table: its xy and yaw, the rest height."""
        rest_z = self.context.state.snapshot().scenario.cube_rest_z
        return Placement((float(position[0]), float(position[1]), rest_z), yaw_of(wxyz))

    def move_cube(
        self, which: str, placement: Placement, final: bool = True, dropped: bool = False
    ) -> Job:
        """What a drag of a cube's gizmo does (`SceneEdits.move_cube`); `dropped` (a
        release): once the grasp is checked, `on_drop` (the run panel replans if
        "Replan on drop" is on)."""
        then = (lambda preview: self.on_drop()) if dropped else None
        return self.edits.move_cube(which, placement, final, then=then)

    # ------------------------------------------------------------------ obstacles

    def _obstacle_callback(self, index: int):
        async def on_update(event: viser.TransformControlsEvent) -> None:
            self._track_drag(f"obstacle:{index}", event.phase)
            if event.phase == "start":
                return
            gizmo = event.target
            z = self.context.state.snapshot().scenario.obstacles[index].placement.xyz[2]
            position = gizmo.position
            placement = Placement((float(position[0]), float(position[1]), z), yaw_of(gizmo.wxyz))
            self.edits.move_obstacle(index, placement, final=event.phase == "end")

        return on_update


def _lock_gizmo(gizmo, locked: bool) -> None:
    """Hide a gizmo's handles (`locked`) or show them; the node and its children stay."""
    for prop in ("disable_axes", "disable_sliders", "disable_rotations"):
        if getattr(gizmo, prop) != locked:
            setattr(gizmo, prop, locked)


def _cube_status(which: str, preview: GraspPreview | None) -> str:
    title = "Start cube" if which == "start" else "Goal cube"
    if preview is None:
        return f"**{title}**: checking..."
    if preview.ok:
        return f"**{title}**: grasp ok ({preview.seconds * 1e3:.1f} ms)"
    return failure(title, preview.reason, preview.message)
