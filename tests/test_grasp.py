"""Grasp IK: verified on the lab's placements, explicit about why it fails."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from workbench.cases import load_cases
from workbench.files import PROJECT_DIR
from workbench.grasp import GraspOptions, solve_grasp, verify_grasp
from workbench.scenario import Placement


@pytest.mark.parametrize("end", ["cube_start", "cube_goal"])
def test_lab_placements_are_verified(scene, default_scenario, end):
    placement = getattr(default_scenario, end)
    result = solve_grasp(scene, placement)
    assert result.ok, result.message
    assert result.hand_errors.worst_position < 1e-3
    assert result.hand_errors.worst_rotation < 1e-2
    assert verify_grasp(scene, result.q, placement).ok


def test_lab_case_file_reachable_placements_are_verified(scene):
    """Every placement of the lab's case file that the report could grasp, we grasp too
    (or we say why, naming the collision)."""
    cases = load_cases(PROJECT_DIR / "assets" / "cases" / "lab.toml").cases
    for case in cases:
        if case.scenario.obstacles != scene.scenario.obstacles:
            continue
        for placement in (case.start, case.goal):
            result = solve_grasp(scene, placement)
            assert result.ok or result.reason in ("unreachable", "joint_limits", "collision")
            assert result.ok == verify_grasp(scene, result.q, placement).ok


def test_far_placement_is_unreachable(scene):
    result = solve_grasp(scene, Placement((1.2, 0.0, 0.93)))
    assert not result.ok
    assert result.reason == "unreachable"


def test_grasp_into_the_obstacle_is_a_collision(scene):
    # Just left of the wall: the right wrist comes down on it.
    result = solve_grasp(scene, Placement((0.43, 0.0, 0.93)))
    assert not result.ok
    assert result.reason == "collision"
    assert any("obstacle:wall" in pair for pair in result.collision_pairs)
    assert "obstacle:wall" in result.message


def test_warm_start_takes_a_few_iterations(scene, default_scenario):
    start = default_scenario.cube_start.se3()
    near = solve_grasp(scene, pin.SE3(start.rotation, start.translation + [0.01, 0, 0]))
    warm = solve_grasp(scene, start, near.q, GraspOptions(restarts=0))
    assert warm.ok
    assert warm.iterations <= 3
    assert np.max(np.abs(warm.q - near.q)) < 0.1


def test_solutions_are_reproducible(scene, default_scenario):
    a = solve_grasp(scene, default_scenario.cube_goal)
    b = solve_grasp(scene, default_scenario.cube_goal)
    assert np.array_equal(a.q, b.q)


def test_verify_rejects_each_failure(scene, default_scenario):
    cube = default_scenario.cube_start
    q = solve_grasp(scene, cube).q
    off = q.copy()
    off[4] += 0.05  # LARM_JOINT1: the left hand leaves its hook
    assert verify_grasp(scene, off, cube).reason == "off_hooks"
    assert verify_grasp(scene, np.full_like(q, np.nan), cube).reason == "off_hooks"
    assert verify_grasp(scene, q, cube).ok
    moved = Placement((cube.xyz[0], cube.xyz[1], cube.xyz[2] + 0.002), cube.yaw)
    assert verify_grasp(scene, q, moved).reason == "off_hooks"
    head = q.copy()
    head[scene.model.joints[scene.model.getJointId("HEAD_JOINT0")].idx_q] = 2.0  # hands unmoved
    verdict = verify_grasp(scene, head, cube)
    assert verdict.reason == "joint_limits" and verdict.limit_violations == ("HEAD_JOINT0",)
    beside_wall = Placement((0.43, 0.0, 0.93))
    q_wall = solve_grasp(scene, beside_wall).q
    assert verify_grasp(scene, q_wall, beside_wall).reason == "collision"
