"""The layout a recording opens on in rerun's viewer, and the joints' colours in its plots."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun.blueprint as rrb

from workbench.record import entities as e
from workbench.recordings import SIM_TIMELINE

JOINT_COLORS = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
    (57, 59, 121),
    (99, 121, 57),
    (140, 109, 49),
    (132, 60, 57),
    (123, 65, 115),
)
"""One color per joint (in the model's order), so a joint keeps its color in every plot."""


def joint_color(index: int) -> tuple[int, int, int]:
    """The colour of the joint whose velocity index is `index`."""
    return JOINT_COLORS[index % len(JOINT_COLORS)]


def build_blueprint(groups: Sequence[str], look_target=(0.4, 0.0, 1.0)) -> rrb.Blueprint:
    """The layout a recording opens on: the 3D scene and the report on the left; tabs of
    joint positions vs references, torques, errors, grasp and planning on the right."""

    def series(name: str, contents) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(name=name, contents=contents)

    def sim(group: str, quantity: str) -> str:
        return e.joints(e.SIM_JOINTS, group, quantity)

    target = np.asarray(look_target, dtype=float)
    scene = rrb.Spatial3DView(
        name="Scene",
        origin=e.WORLD,
        eye_controls=rrb.EyeControls3D(
            position=target + np.array([1.0, -0.9, 0.55]), look_target=target, eye_up=[0, 0, 1]
        ),
    )
    positions = rrb.Vertical(
        *[series(f"{g}: q vs q_ref (rad)", [sim(g, "q"), sim(g, "q_ref")]) for g in groups],
        name="Joint positions",
    )
    torques = rrb.Vertical(
        *[series(f"{g}: torque (N m)", sim(g, "tau")) for g in groups], name="Torques"
    )
    errors = rrb.Vertical(
        series("Tracking error q_ref - q (rad)", [sim(g, "tracking_error") for g in groups]),
        series("Hand-to-hook position error (m)", e.HAND_POSITION_ERROR),
        series("Hand-to-hook rotation error (rad)", e.HAND_ROTATION_ERROR),
        series("Cube error to goal (m)", e.CUBE_GOAL_POSITION_ERROR),
        series("Cube error to goal (rad)", e.CUBE_GOAL_ROTATION_ERROR),
        series("Cube error to planned cube (m)", e.CUBE_REF_POSITION_ERROR),
        name="Errors",
    )
    grasp = rrb.Vertical(
        series("Grasp force (N)", e.GRASP_FORCE),
        series("Contacts", e.CONTACTS),
        rrb.TextLogView(name="Phases", origin=e.SIM_PHASE),
        name="Grasp & contacts",
    )
    planning = rrb.Vertical(
        series("Path q (timeline path_waypoint)", f"{e.PATH_JOINTS}/**"),
        series("Tree nodes (timeline plan_iteration)", e.TREE_NODES),
        name="Planning",
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                scene,
                rrb.Tabs(
                    rrb.TextDocumentView(name="Report", origin=e.REPORT),
                    rrb.TextLogView(name="Events", origin=e.LOG),
                ),
                row_shares=[3, 1],
            ),
            rrb.Tabs(positions, torques, errors, grasp, planning),
            column_shares=[1, 1],
        ),
        rrb.TimePanel(timeline=SIM_TIMELINE, state="collapsed"),  # a slim scrubber: room for views
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )
