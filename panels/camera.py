"""Where the camera looks from: the robot, the start and the goal framed, the goal in sight.

A fixed camera suits one robot: Baxter, taller and wider than the Nextage, filled the
Nextage's view, and a tall obstacle hid the goal. `framing` fits the view to the scene
instead, at every Load and at "Reset view": it takes the robot's links at rest (and room
above the highest, for the head), the start and goal cubes and the obstacles; it looks at
their middle from the first of a few directions (front right, front left, higher, all
turned with the robot's base) from which no obstacle hides the start or the goal; and it
stands far enough back that their bounding sphere fits the view, shifted so that they sit
left of the control panel, which covers the right of the page.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from workbench.scenario import Scenario
from workbench.scene import Scene

FOV = math.radians(75.0)
"""viser's (three.js's) vertical field of view."""
ASPECT = 1.6
"""The page's usual width / height (a 1280 x 800 window)."""
PANEL_FRACTION = 0.3
"""Of the page's width, what the control panel covers on the right."""
HEAD_ROOM = 0.2
"""Above the robot's highest joint (m): its head and shoulders."""
MARGIN = 1.3
"""Room around the bounding sphere (the links reach past their joints)."""
DIRECTIONS = (
    (0.7, -0.8, 0.55),
    (0.7, 0.8, 0.55),
    (0.6, -0.5, 1.0),
    (0.6, 0.5, 1.0),
    (0.2, 0.0, 1.0),
)
"""From the look-at point toward the camera, in the robot base's frame (+x: its front),
in order of preference."""


@dataclass(frozen=True)
class View:
    position: tuple[float, float, float]
    look_at: tuple[float, float, float]


def framed_points(scene: Scene, scenario: Scenario) -> np.ndarray:
    """The points the view must show: the robot's joints at rest (and above them), the
    cubes, the obstacles' corners."""
    data = scene.model.createData()
    pin.forwardKinematics(scene.model, data, scene.pin_q(scene.q_rest))
    joints = np.array([placement.translation for placement in data.oMi[1:]])
    top = joints[np.argmax(joints[:, 2])] + np.array([0.0, 0.0, HEAD_ROOM])
    cubes = np.array([scenario.cube_start.xyz, scenario.cube_goal.xyz])
    corners = [corner for obstacle in scenario.obstacles for corner in _corners(obstacle)]
    return np.vstack([joints, top, cubes, *([np.array(corners)] if corners else [])])


def framing(scene: Scene, scenario: Scenario) -> View:
    points = framed_points(scene, scenario)
    low, high = points.min(axis=0), points.max(axis=0)
    centre = (low + high) / 2
    radius = float(np.linalg.norm(points - centre, axis=1).max())
    distance = MARGIN * radius / math.sin(FOV / 2)
    turn = pin.rpy.rpyToMatrix(0.0, 0.0, scenario.robot_base.yaw)
    targets = [np.array(scenario.cube_start.xyz), np.array(scenario.cube_goal.xyz)]
    chosen = None
    for direction in DIRECTIONS:
        unit = turn @ np.array(direction) / np.linalg.norm(direction)
        eye = centre + distance * unit
        if chosen is None:
            chosen = eye
        if not any(_hides(obstacle, eye, t) for obstacle in scenario.obstacles for t in targets):
            chosen = eye
            break
    # Shift eye and target together so that the middle lands left of the panel.
    forward = (centre - chosen) / np.linalg.norm(centre - chosen)
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    half_width = math.tan(FOV / 2) * ASPECT * distance
    shift = PANEL_FRACTION * half_width * right
    return View(tuple(float(v) for v in chosen + shift), tuple(float(v) for v in centre + shift))


def frame_all(server, snapshot) -> View:
    """Frame `snapshot`'s scene (`framing`) in every open page (a `viser.ViserServer`'s
    clients) and in pages opened later; the view."""
    view = framing(snapshot.scene, snapshot.scenario)
    for camera in (server.initial_camera, *(c.camera for c in server.get_clients().values())):
        camera.position = view.position  # viser moves look_at with it: then set it
        camera.look_at = view.look_at
    return view


def _corners(obstacle) -> list[np.ndarray]:
    placement = obstacle.placement.se3()
    half = np.array(obstacle.size) / 2
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
    return [placement.act(sign * half) for sign in signs]


def _hides(obstacle, eye: np.ndarray, target: np.ndarray) -> bool:
    """Whether the obstacle's box crosses the line of sight from `eye` to `target`."""
    placement = obstacle.placement.se3()
    a, b = placement.actInv(eye), placement.actInv(target)
    half = np.array(obstacle.size) / 2
    enter, leave = 0.0, 1.0
    for axis in range(3):
        step = b[axis] - a[axis]
        if abs(step) < 1e-12:
            if abs(a[axis]) > half[axis]:
                return False
            continue
        t0, t1 = sorted(((-half[axis] - a[axis]) / step, (half[axis] - a[axis]) / step))
        enter, leave = max(enter, t0), min(leave, t1)
        if enter > leave:
            return False
    return True
