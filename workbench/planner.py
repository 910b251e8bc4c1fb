"""Grasp-constrained planning: carry the cube from its start to its goal placement.

The search runs over the cube's upright poses (x, y, z, yaw: the word's one meaning, see
workbench/scenario.py) with RRT-Connect: two trees, one
from the start and one from the goal, take turns to extend toward a random placement
(or, with `goal_bias`, toward the other tree's root), and the other tree then tries to
connect to the new node. Every edge is walked in small steps (`translation_step`,
`rotation_step`), and at each step the grasp is projected by warm-started IK from the
previous step's configuration and checked (hands on hooks, limits, robot and cube free of
collision, and the motion from the previous step free halfway). Each verified step
becomes a tree node, so the trees, and any path through them, are dense sequences of
verified grasps. Steps whose IK jumps (a joint moving
more than `joint_step`) are halved a few times before the edge gives up.

Once the trees meet, the path is shortcut (random pairs of waypoints joined by a direct
walked edge when that verifies and is shorter), resampled evenly, and checked by
`verify_path`, which is independent of the planner: the planner reports `ok` only when it
passes.

Nearest neighbours are found by one vectorised numpy distance computation over the
tree's node array (no Python loop over nodes): ~20 us for 10,000 nodes.

Yaw is an angle: the start's yaw is taken in (-pi, pi] and the goal's as the turn nearest
to it, so a goal at yaw + 2 pi k plans exactly as the goal at yaw does. `plan_straight`
walks the cube on one straight line (the task's lift and set-down). The free motions of a
task (no cube held) are planned in joint space by `workbench.joint_path`.

Modules: the options, trees and results (`planner_types`), the independent check
(`planner_verify`), the search itself (`planner_search`); this one is the entry points and
re-exports them all.
"""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
import pinocchio as pin

from workbench.events import EventSink
from workbench.options import POSITIVE
from workbench.placement import Placement
from workbench.planner_search import LINE_GRASP, STEP_GRASP, CarrySearch
from workbench.planner_types import (
    BETWEEN,
    REASONS,
    STEP_SPACING,
    CarryOptions,
    PathTolerances,
    PathVerdict,
    PlanResult,
    PlanStats,
    Tree,
)
from workbench.planner_verify import verify_path
from workbench.scene import Scene

__all__ = [
    "BETWEEN",
    "REASONS",
    "STEP_SPACING",
    "PathTolerances",
    "CarryOptions",
    "PathVerdict",
    "PlanResult",
    "PlanStats",
    "Tree",
    "plan_straight",
    "plan_transport",
    "verify_path",
]


def plan_transport(
    scene: Scene,
    start: pin.SE3 | Placement,
    goal: pin.SE3 | Placement,
    q_start: np.ndarray | None = None,
    q_goal: np.ndarray | None = None,
    options: CarryOptions = CarryOptions(),
    rng: np.random.Generator | None = None,
    on_event: EventSink | None = None,
    cancel: threading.Event | None = None,
    time_limit: float = 10.0,
) -> PlanResult:
    """Plan a grasp-constrained transport of the cube from `start` to `goal`.

    `q_start` and `q_goal` are grasps of the start and goal placements (solved here when
    None). `time_limit` bounds the search (s; shortcutting and densifying come on top,
    bounded by counts): a task plan passes each carry attempt its share of what is left of
    `TaskOptions.time_limit`. Returns the verified dense path, or the reason there is none
    (`timeout` when the time ran out); the trees grown so far are kept in the result
    either way.
    """
    POSITIVE.check("time_limit", time_limit)
    return CarrySearch(scene, options, rng or np.random.default_rng(0), on_event, cancel).run(
        start, goal, q_start, q_goal, time_limit
    )


def plan_straight(
    scene: Scene,
    start: pin.SE3 | Placement,
    goal: pin.SE3 | Placement,
    q_start: np.ndarray,
    options: CarryOptions = CarryOptions(),
    cancel: threading.Event | None = None,
) -> PlanResult:
    """The cube carried on the straight line from `start` to `goal` (position and yaw
    interpolated), walked in verified grasp steps from the grasp `q_start`, as the
    planner's edges are: the task's lift and set-down. `ok` only when `verify_path`
    accepts the path; `blocked` when a step fails (the message says where; the result's
    path is then the part walked, not verified)."""
    within = dataclasses.replace(
        options,
        translation_step=STEP_SPACING * options.translation_step,
        rotation_step=STEP_SPACING * options.rotation_step,
    )
    planner = CarrySearch(
        scene, within, np.random.default_rng(0), None, cancel, (LINE_GRASP, STEP_GRASP), True
    )
    return planner.straight(start, goal, q_start)
