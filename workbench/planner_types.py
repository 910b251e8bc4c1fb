"""The carry planner's options, its trees and statistics, and its results (`workbench.planner`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from workbench.grasp import GraspTolerances
from workbench.options import AT_LEAST_ONE, FRACTION, NON_NEGATIVE, POSITIVE, check_ranges
from workbench.path import GraspPath
from workbench.tree_edges import tree_segments

REASONS = (
    "ok",
    "not_upright",
    "blocked",
    "unreachable",  # this and the three below: the start's or the goal's grasp, as
    "joint_limits",  # solve_grasp and verify_grasp say (the message names which end)
    "collision",
    "not_converged",
    "off_hooks",
    "timeout",
    "max_iterations",
    "cancelled",
    "not_verified",
)

BETWEEN = (0.5,)
"""Where the motion between two consecutive waypoints is checked for collisions (the
planner's steps and `verify_path`). Halfway only: checking a quarter and three quarters
of the way too costs the carry 30% of its time (lab task, 20 seeds: 0.135 s median against
0.106 s) for the few paths that graze something elsewhere between two waypoints, which
the task plan finds anyway by checking its held phases every 3 mrad, and plans again."""

STEP_SPACING = 0.95
"""Straight walks (`plan_straight`) and densified paths put their waypoints this share of a
step apart: whole steps of exactly the limit would round to a hair above it, and
`verify_path` would refuse them."""


@dataclass(frozen=True)
class CarryOptions:
    """How the carry planner searches (`--set carry.FIELD=...`). Distances mix metres and
    radians through `translation_step / rotation_step`, so that one step of either counts
    the same. Its time is not an option: `plan_transport` takes a `time_limit`, and a task
    plan gives each carry attempt its share of `TaskOptions.time_limit`."""

    max_iterations: int = 5000
    """Iterations of the search (each extends the trees toward one random sample)."""
    translation_step: float = 0.01
    """Largest cube translation (m) between consecutive waypoints."""
    rotation_step: float = math.radians(2.0)
    """Largest cube rotation (rad) between consecutive waypoints."""
    joint_step: float = 0.05
    """Largest joint motion (rad) between consecutive waypoints."""
    extend_distance: float = 0.15
    """How far (m, or the rotation equivalent) one extension walks toward a sample."""
    goal_bias: float = 0.2
    """Probability of extending toward the other tree's root rather than a random sample."""
    bidirectional: bool = True
    """RRT-Connect (two trees); False grows a single tree from the start, as the report did."""
    lift: float = 0.25
    """Sampling bounds: heights from the resting height of the cube up to this much above.
    0.1 m cannot clear the lab's wall; 0.5 m plans the lab's task faster (0.30 s median
    against 0.34 s) but its higher carries fold the arms so far that the fitted trajectory
    grazes a forearm against its own upper arm (6 of 30 obstacle runs, against 0)."""
    margin_xy: float = 0.15
    """Sampling bounds: the box spanned by start and goal, grown by this much (m) in x, y."""
    margin_yaw: float = 0.6
    """Sampling bounds: the yaw range of start and goal, grown by this much (rad)."""
    bounds: tuple[tuple[float, float, float, float], tuple[float, float, float, float]] | None = (
        None
    )
    """Explicit (low, high) sampling bounds on (x, y, z, yaw), replacing the three above."""
    shortcut_attempts: int = 40
    """Direct edges tried between waypoints of the first path (the first joins its ends).
    A count, not a time budget, so that a seed gives the same path on any machine."""

    def __post_init__(self) -> None:
        check_ranges(
            self,
            max_iterations=AT_LEAST_ONE,
            translation_step=POSITIVE,
            rotation_step=POSITIVE,
            joint_step=POSITIVE,
            extend_distance=POSITIVE,
            goal_bias=FRACTION,
            lift=NON_NEGATIVE,
            margin_xy=NON_NEGATIVE,
            margin_yaw=NON_NEGATIVE,
            shortcut_attempts=NON_NEGATIVE,
        )


@dataclass(frozen=True)
class PathTolerances:
    """What `verify_path` accepts (the defaults are the issue's figures)."""

    grasp: GraspTolerances = GraspTolerances()
    translation_step: float = 0.01
    """Largest cube translation (m) between consecutive waypoints."""
    rotation_step: float = 0.035
    """Largest cube rotation (rad) between consecutive waypoints."""
    joint_step: float = 0.05
    """Largest joint motion (rad) between consecutive waypoints."""
    endpoint: float = 1e-6
    """How close (m, rad) the first and last waypoints must be to the start and goal."""


@dataclass(frozen=True)
class Tree:
    """A planner tree, for display: node i holds the cube at `positions[i]`, `yaws[i]`
    with the robot at `q[i]`, and grew from node `parents[i]` (-1 for the root)."""

    positions: np.ndarray
    yaws: np.ndarray
    parents: np.ndarray
    q: np.ndarray = field(repr=False)

    def __len__(self) -> int:
        return len(self.parents)

    def segments(self) -> np.ndarray:
        """(n - 1, 2, 3) cube-position segments from each node's parent to it."""
        return tree_segments(self.positions, self.parents)


@dataclass(frozen=True)
class PlanStats:
    iterations: int = 0
    nodes: int = 0
    ik_calls: int = 0
    collision_checks: int = 0
    search_seconds: float = 0.0
    shortcut_seconds: float = 0.0
    densify_seconds: float = 0.0
    verify_seconds: float = 0.0
    first_path_seconds: float | None = None
    first_path_waypoints: int = 0

    @property
    def seconds(self) -> float:
        return (
            self.search_seconds + self.shortcut_seconds + self.densify_seconds + self.verify_seconds
        )


@dataclass(frozen=True)
class PathVerdict:
    ok: bool
    reason: str
    """"ok", "empty", "wrong_start", "wrong_goal", "bad_waypoint", "gap" or
    "collision_between" (the motion between two waypoints collides: see `BETWEEN`)."""
    message: str
    index: int | None = None
    """The offending waypoint (for a gap, the second of the two)."""


@dataclass(frozen=True)
class PlanResult:
    ok: bool
    reason: str
    """One of REASONS."""
    message: str
    path: GraspPath | None
    trees: tuple[Tree, ...]
    stats: PlanStats

    def figures(self) -> dict:
        """The search's counts and times (`PlanStats`), and the path's waypoints and length."""
        stats = self.stats
        return {
            "seconds": stats.seconds,
            "first_path_seconds": stats.first_path_seconds,
            "search_seconds": stats.search_seconds,
            "shortcut_seconds": stats.shortcut_seconds,
            "densify_seconds": stats.densify_seconds,
            "iterations": stats.iterations,
            "nodes": stats.nodes,
            "ik_calls": stats.ik_calls,
            "collision_checks": stats.collision_checks,
            "waypoints": len(self.path) if self.path is not None else 0,
            "path_length_m": float(self.path.length_m) if self.path is not None else None,
        }
