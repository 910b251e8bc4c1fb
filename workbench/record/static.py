"""What a recording holds from its start, before any stage runs: the robot's meshes, the
table, obstacles and cubes, each plot's series names and colours, and the joints' limits."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import rerun as rr

from workbench.palette import CARRIED, GOAL, START
from workbench.palette import TREES as TREE_COLORS
from workbench.record import entities as e
from workbench.record.blueprint import joint_color
from workbench.record.columns import boxes, indexes, send_cubes, send_robot, transform
from workbench.robot_visuals import LinkVisual, RobotTransforms, load_robot_visuals
from workbench.scene import Scene, scene_box


@dataclass(frozen=True)
class JointGroup:
    """A joint group (`Scene.joint_groups`) and where its joints are in q and v."""

    name: str
    joints: tuple[str, ...]
    iq: np.ndarray
    iv: np.ndarray


def joint_groups(scene: Scene) -> tuple[JointGroup, ...]:
    """Torso, left arm, right arm (`Scene.joint_groups`) with their q and v indices."""
    model = scene.model
    groups = []
    for group, names in scene.joint_groups:
        joints = [model.joints[model.getJointId(n)] for n in names]
        groups.append(
            JointGroup(
                group,
                tuple(names),
                np.array([j.idx_v for j in joints]),  # q has one coordinate per dof
                np.array([j.idx_v for j in joints]),
            )
        )
    return tuple(groups)


def log_scene(
    rec: rr.RecordingStream,
    scene: Scene,
    robot: RobotTransforms,
    groups: Sequence[JointGroup],
    visuals: Sequence[LinkVisual] | None,
) -> None:
    """The static scene, the plots' styles and limits, and index 0 of every timeline: the
    rest posture, the cube at its start (so no timeline shows an empty scene)."""
    scenario = scene.scenario
    rec.log(e.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    if visuals is None:
        visuals = load_robot_visuals(scene)
    for visual in visuals:
        entity = robot.visual_entity(visual)
        rec.log(entity, transform(visual.placement), static=True)
        rec.log(
            entity,
            rr.Mesh3D(
                vertex_positions=visual.vertices,
                triangle_indices=visual.triangles,
                vertex_normals=visual.normals,
                albedo_factor=visual.color,
            ),
            static=True,
        )
    for geometry in scene.visual_model.geometryObjects:
        name = geometry.name
        if scene_box(name) in (None, "cube") or not hasattr(geometry.geometry, "halfSide"):
            continue
        entity = e.TABLE if name == "table" else e.obstacle(scene_box(name))
        rec.log(
            entity,
            boxes(geometry.placement, geometry.geometry.halfSide, geometry.meshColor),
            static=True,
        )
    half = np.array(scenario.cube.size) / 2
    for entity, placement, color in (  # the page's colours (workbench.palette)
        (e.CUBE_START, scenario.cube_start.se3(), (*START, 255)),
        (e.CUBE_GOAL, scenario.cube_goal.se3(), (*GOAL, 255)),
    ):
        rec.log(entity, boxes(placement, half, color, solid=False), static=True)
    rec.log(e.CUBE, boxes(pin.SE3.Identity(), half, (*CARRIED, 255)), static=True)
    rec.log(e.CUBE_REF, boxes(pin.SE3.Identity(), half, (*CARRIED, 90), solid=False), static=True)
    log_series_styles(rec, groups)
    log_joint_limits(rec, scene, groups)
    zero = indexes(plan=[0], path=[0], sim=[0.0])
    send_robot(rec, robot, zero, scene.q_rest[None])
    send_cubes(rec, e.CUBE, zero, [pin.SE3ToXYZQUAT(scenario.cube_start.se3())])


def log_joint_limits(rec: rr.RecordingStream, scene: Scene, groups: Sequence[JointGroup]):
    """Each group's limits, for plots read back from the file (workbench/readback.py)."""
    model = scene.model
    for group in groups:
        rec.log(
            e.limits(group.name),
            rr.AnyValues(
                joint=list(group.joints),
                lower=scene.lower[group.iq],
                upper=scene.upper[group.iq],
                velocity=model.velocityLimit[group.iv],
                effort=model.effortLimit[group.iv],
            ),
            static=True,
        )


def log_series_styles(rec: rr.RecordingStream, groups: Sequence[JointGroup]) -> None:
    """Each plot's series names and colours: a joint keeps its colour in every plot, and
    its reference is drawn lighter."""
    for group in groups:
        colors = [joint_color(i) for i in group.iv]
        light = [tuple(int(c + (255 - c) * 0.55) for c in color) for color in colors]
        styles = {
            "q": (colors, "", 1.5),
            "q_ref": (light, " ref", 1.0),
            "dq": (colors, "", 1.5),
            "dq_ref": (light, " ref", 1.0),
            "tau": (colors, "", 1.5),
            "tracking_error": (colors, "", 1.5),
        }
        for quantity, (palette, suffix, width) in styles.items():
            names = [f"{joint}{suffix}" for joint in group.joints]
            style = rr.SeriesLines(colors=palette, names=names, widths=width)
            rec.log(e.joints(e.SIM_JOINTS, group.name, quantity), style, static=True)
        for quantity in e.TRAJECTORY_QUANTITIES:
            style = rr.SeriesLines(colors=colors, names=list(group.joints))
            rec.log(e.joints(e.TRAJECTORY_JOINTS, group.name, quantity), style, static=True)
        style = rr.SeriesLines(colors=colors, names=list(group.joints))
        rec.log(e.joints(e.PATH_JOINTS, group.name, "q"), style, static=True)
    rec.log(
        e.TREE_NODES,
        rr.SeriesLines(
            names=["tree 0 (from the start)", "tree 1 (from the goal)"],
            colors=list(TREE_COLORS[:2]),
        ),
        static=True,
    )
    left_right = rr.SeriesLines(names=["left", "right"], colors=[joint_color(0), joint_color(3)])
    rec.log(e.HAND_POSITION_ERROR, left_right, static=True)
    rec.log(e.HAND_ROTATION_ERROR, left_right, static=True)
    for entity, name in (
        (e.CUBE_GOAL_POSITION_ERROR, "to goal"),
        (e.CUBE_GOAL_ROTATION_ERROR, "to goal"),
        (e.CUBE_REF_POSITION_ERROR, "to planned cube"),
        (e.GRASP_FORCE, "force"),
    ):
        rec.log(entity, rr.SeriesLines(names=[name]), static=True)
    rec.log(
        e.CONTACTS,
        rr.SeriesLines(
            names=["robot-obstacle", "robot-table", "cube-hands"],
            colors=[joint_color(3), joint_color(1), joint_color(2)],
            interpolation_mode=rr.components.InterpolationMode.StepAfter,
        ),
        static=True,
    )
