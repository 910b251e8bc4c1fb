"""The robot drawn in viser with its real meshes, through pinocchio's ViserVisualizer.

The scene's visual and collision models also hold the table, the obstacles and the cube
(boxes the Scene adds for its collision checks); the scene panel draws those itself, with
gizmos, so a RobotView keeps only the robot's own geometry. A translucent `tint` draws a
ghost: pinocchio's visualizer draws Collada meshes with their own materials and ignores a
colour, so the tinted variant loads each mesh as one trimesh and draws it in the tint.

`display(q)` may be called from any thread (the job worker previews grasps, the playback
loop scrubs): a lock keeps the visualizer's pinocchio Data to one caller at a time.
"""

from __future__ import annotations

import threading

import numpy as np
import pinocchio as pin
import trimesh
import viser
from pinocchio.visualize import ViserVisualizer

from panels.rotations import wxyz
from workbench.scene import Scene, scene_box


class _TintedVisualizer(ViserVisualizer):
    """Draws every mesh in the colour given to loadViewerModel, opacity included."""

    def _add_mesh_from_path(self, name, mesh_path, color, scale):
        mesh = trimesh.load(mesh_path, force="mesh")
        mesh.apply_scale(scale)
        return self.viewer.scene.add_mesh_simple(
            name,
            mesh.vertices,
            mesh.faces,
            color=tuple(float(c) for c in color[:3]),
            opacity=float(color[3]),
            cast_shadow=False,
            receive_shadow=False,
        )


def robot_only(
    scene: Scene, geometry_model: pin.GeometryModel, moving_only: bool = False
) -> pin.GeometryModel:
    """A copy of `geometry_model` without the table, obstacle and cube boxes of the scene
    (and, with `moving_only`, without the robot's fixed base and waist either)."""
    robot = pin.GeometryModel()
    for geometry in geometry_model.geometryObjects:
        if scene_box(geometry.name) is not None or (moving_only and geometry.parentJoint == 0):
            continue
        robot.addGeometryObject(geometry)
    return robot


class RobotView:
    """One drawn robot under `/<name>` in the server's (shared) scene."""

    def __init__(
        self,
        server: viser.ViserServer,
        scene: Scene,
        name: str = "robot",
        tint: tuple[float, float, float, float] | None = None,
        moving_only: bool = False,
    ):
        self.name = name
        self.model = scene.model
        self._pin_q = scene.pin_q  # q has one coordinate per degree of freedom
        self._lock = threading.Lock()
        visual = robot_only(scene, scene.visual_model, moving_only)
        collision = robot_only(scene, scene.collision_model, moving_only)
        visualizer_class = _TintedVisualizer if tint is not None else ViserVisualizer
        self._visualizer = visualizer_class(scene.model, collision, visual)
        self._visualizer.initViewer(viewer=server)
        self._visualizer.loadViewerModel(
            rootNodeName=name,
            visual_color=list(tint) if tint is not None else None,
            collision_color=[0.95, 0.6, 0.1, 0.6],
        )
        self._hand_ids = (scene.left_hand_id, scene.right_hand_id)
        self._hand_frames = [
            server.scene.add_frame(
                f"/{name}_hands/{frame}", axes_length=0.06, axes_radius=0.003, visible=False
            )
            for frame in scene.hand_frames
        ]
        self._root = self._visualizer.visualRootFrame
        self.q = scene.q_rest.copy()
        self.display(self.q)

    def display(self, q: np.ndarray) -> None:
        """Place every link at configuration q."""
        with self._lock:
            self.q = np.array(q, dtype=float)
            self._visualizer.display(self._pin_q(self.q))
            if self._hand_frames[0].visible:
                self._place_hands()

    def show_collisions(self, visible: bool) -> None:
        with self._lock:
            if self._visualizer.collision_model is not None:
                self._visualizer.displayCollisions(visible)

    def show_hand_frames(self, visible: bool) -> None:
        with self._lock:
            for frame in self._hand_frames:
                frame.visible = visible
            if visible:
                self._place_hands()

    @property
    def visible(self) -> bool:
        return bool(self._root.visible)

    def set_visible(self, visible: bool) -> None:
        with self._lock:
            self._visualizer.displayVisuals(visible)
            for frame in self._hand_frames:
                frame.visible = frame.visible and visible

    def remove(self) -> None:
        """Take the robot out of the scene (when a new scenario moves its base)."""
        with self._lock:
            for handle in (  # viser removes each node's children with it
                self._visualizer.visualRootFrame,
                self._visualizer.collisionRootFrame,
                self._visualizer.framesRootFrame,
                *self._hand_frames,
            ):
                handle.remove()

    def _place_hands(self):
        data = self._visualizer.data
        for frame, frame_id in zip(self._hand_frames, self._hand_ids):
            placement = pin.updateFramePlacement(self.model, data, frame_id)
            frame.position = placement.translation
            frame.wxyz = wxyz(placement.rotation)
