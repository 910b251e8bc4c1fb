"""The carry between ends whose grasps are in different families of arm postures: an end is
planned again from the other's grasp before the first carry, and the carry found
(anywhere-085, seed 1)."""

from __future__ import annotations

import numpy as np

from workbench.grasp import GraspOptions, solve_grasp
from workbench.placement import Placement
from workbench.planner import CarryOptions
from workbench.task import EndPlanner, TaskOptions, plan_task, resting_placement
from workbench.task.ends import FAMILY_GAP

START = Placement((0.4119, 0.2837, 0.93), 0.5615)
GOAL = Placement((0.4494, 0.3171, 0.93), -0.3194)
"""anywhere-085 of assets/cases/anywhere.toml."""


def test_a_carry_between_two_families_is_planned_from_a_matched_grasp(scene):
    """A start grasp with the left wrist turned half a turn (-3.14 rad) from the goal's (0),
    as the grasp stage once gave here (seed 1): no carry of 60 iterations joins them. The
    wrists more than half a turn apart, an end is planned again from the other's grasp
    before any carry, and carries within them. Main once stopped at `max_iterations`."""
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
    assert "end matched to the other's grasp first" in plan.phase("carry").message
    carry = plan.phase("carry").path.q
    assert abs(carry[-1][left_wrist] - carry[0][left_wrist]) < 1.0  # one family now


def test_an_end_matched_to_a_grasp_is_planned_from_that_grasps_family_only(scene):
    """anywhere-086, seed 0: from the goal's grasp, the start's ends come first in its family
    (a left wrist within half a turn), then in another (3.5 rad away), which the carry's
    search seldom joins to the goal's; matched to that grasp, the start's ends are only the
    first."""
    scenario = scene.scenario
    start = resting_placement(scenario, Placement((0.2916, -0.3959, 0.93), -0.2735))
    goal = resting_placement(scenario, Placement((0.2933, 0.3146, 0.93), 0.5456))
    reference = solve_grasp(scene, goal, rng=np.random.default_rng(0)).q

    def gaps(family) -> list[float]:
        ends = EndPlanner(
            scene,
            TaskOptions(grasp_restarts=30),
            CarryOptions(),
            np.random.default_rng(0),
            None,
            None,
        )
        planned = ends.ends("start", start, scene.q_rest, reference, family=family)
        return [float(ends.gaps(end.lift.path.q[0], [reference])[0]) for end in planned]

    matched, free = gaps(reference), gaps(None)
    assert matched and max(matched) <= FAMILY_GAP, matched
    assert max(free) > FAMILY_GAP, free  # the other family is there to be left out
    assert matched == free[: len(matched)]
