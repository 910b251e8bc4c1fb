"""The carry between ends whose grasps are in different families of arm postures: the end is
planned again from the other's grasp, and the carry found (anywhere-085, seed 1)."""

from __future__ import annotations

import numpy as np

from workbench.grasp import GraspOptions, solve_grasp
from workbench.placement import Placement
from workbench.planner import CarryOptions
from workbench.task import TaskOptions, plan_task

START = Placement((0.4119, 0.2837, 0.93), 0.5615)
GOAL = Placement((0.4494, 0.3171, 0.93), -0.3194)
"""anywhere-085 of assets/cases/anywhere.toml."""


def test_a_carry_between_two_families_is_planned_from_a_matched_grasp(scene):
    """A start grasp with the left wrist turned half a turn (-3.14 rad) from the goal's (0),
    as the grasp stage once gave here (seed 1): no carry of 60 iterations joins them, and
    the goal's end planned again from the start's grasp carries within them. Main stopped
    at `max_iterations`."""
    rng = np.random.default_rng(1)
    start, goal = solve_grasp(scene, START, rng=rng).q, solve_grasp(scene, GOAL, rng=rng).q
    left_wrist = scene.joint_names.index("LARM_JOINT3")
    flipped = start.copy()  # the wrist's other solution: its yaw and roll half a turn on
    flipped[left_wrist] -= np.pi
    flipped[left_wrist + 1] *= -1.0
    flipped[left_wrist + 2] -= np.pi * np.sign(flipped[left_wrist + 2])
    turned = solve_grasp(scene, START, flipped, GraspOptions(restarts=0))
    assert turned.ok, turned.message
    hints = (turned.q, goal)
    assert abs(hints[0][left_wrist] - hints[1][left_wrist]) > 3.0  # the two families
    plan = plan_task(
        scene,
        START,
        GOAL,
        options=TaskOptions(time_limit=600),
        rng=np.random.default_rng(1),
        carry=CarryOptions(max_iterations=60),
        grasp_hints=hints,
    )
    assert plan.ok, plan.message
    assert "the goal's end matched to the other's grasp" in plan.phase("carry").message
    carry = plan.phase("carry").path.q
    assert abs(carry[-1][left_wrist] - carry[0][left_wrist]) < 1.0  # one family now
