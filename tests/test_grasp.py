"""Grasp IK: verified on the lab's placements, explicit about why it fails."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pinocchio as pin
import pytest

from workbench.cases import load_cases
from workbench.files import PROJECT_DIR
from workbench.grasp import (
    GraspOptions,
    GraspTolerances,
    converged_is_on_hooks,
    self_motion_grasps,
    solve_grasp,
    solve_grasp_step,
    verify_grasp,
)
from workbench.planner import plan_straight
from workbench.scenario import Placement
from workbench.task import raised, resting_placement


@pytest.mark.parametrize("end", ["cube_start", "cube_goal"])
def test_lab_placements_are_verified(scene, default_scenario, end):
    placement = getattr(default_scenario, end)
    result = solve_grasp(scene, placement)
    assert result.ok, result.message
    assert result.hand_errors.worst_position < 1e-3
    assert result.hand_errors.worst_rotation < 1e-2
    assert verify_grasp(scene, result.q, placement).ok


def documented_grasps(case_file) -> dict[str, tuple[str, str]]:
    """Each case's "Here:" comment in a case file: the start's and the goal's grasp reason."""
    documented = {}
    for block in case_file.read_text(encoding="utf-8").split("[[case]]")[1:]:
        name = re.search(r'^name = "([^"]+)"', block, re.MULTILINE).group(1)
        comment = " ".join(line.lstrip("# ") for line in block.splitlines() if line[:1] == "#")
        if "Here: both grasps ok." in comment:
            documented[name] = ("ok", "ok")
        else:
            ends = [re.search(rf"{end} grasp (\w+)", comment) for end in ("start", "goal")]
            documented[name] = tuple(end.group(1) for end in ends)
    return documented


def test_lab_case_file_grasps_are_what_the_file_says(scene):
    """Every placement of the lab's case file gets the verdict its comment documents (ok,
    or the reason why not), and the verdict is the verifier's; the placements the report
    found no grasp for (`expect`) get none."""
    case_file = PROJECT_DIR / "assets" / "cases" / "lab.toml"
    documented = documented_grasps(case_file)
    cases = load_cases(case_file).cases
    assert sorted(documented) == sorted(case.name for case in cases)
    assert all(case.scenario.obstacles == scene.scenario.obstacles for case in cases)
    for case in cases:
        results = [solve_grasp(scene, placement) for placement in (case.start, case.goal)]
        assert tuple(r.reason for r in results) == documented[case.name], case.name
        for result, placement in zip(results, (case.start, case.goal)):
            assert result.ok == verify_grasp(scene, result.q, placement).ok
        if case.expect is not None:
            assert not all(result.ok for result in results), case.name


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


def test_self_motion_finds_the_grasps_beyond_a_collision(scene, default_scenario):
    """obstacles.toml's wall-to-chest goal, close to the chest: the IK's grasp (chest turned
    0.43 rad) cannot lift the cube, its right upper arm meets the chest. Turning the chest
    on, the hands on their hooks, the arms pass through the chest and come out at a grasp
    (chest near 0.9 rad) that lifts it."""
    resting = resting_placement(default_scenario, Placement((0.2, 0.3, 0.93), -0.5))
    lifted = raised(resting, 0.03)
    first = solve_grasp(scene, resting)
    assert first.ok
    lift = plan_straight(scene, resting, lifted, first.q)
    assert not lift.ok and "CHEST_JOINT0_Link-RARM_JOINT3_Link" in lift.message
    others = list(self_motion_grasps(scene, resting, first.q))
    assert others
    for q in others:
        assert verify_grasp(scene, q, resting).ok
        assert abs(q[0] - first.q[0]) > 0.2  # another stretch, not the grasp's own
    assert any(plan_straight(scene, resting, lifted, q).ok for q in others)


def test_a_self_motion_lists_the_configurations_it_passes(scene, default_scenario):
    """What `solve_grasp` keeps so as not to follow one self-motion twice: every step, the
    hands on their hooks, the chest turning both ways from the grasp (down to a joint
    limit, up through the chest and out)."""
    resting = resting_placement(default_scenario, Placement((0.2, 0.3, 0.93), -0.5))
    first = solve_grasp(scene, resting)
    visited = []
    list(self_motion_grasps(scene, resting, first.q, visited=visited))
    assert len(visited) > 20
    for q in visited:
        assert verify_grasp(scene, q, resting, check_collisions=False).ok
    chest = np.array([q[0] for q in visited])
    assert chest.min() < first.q[0] < chest.max() and chest.max() - chest.min() > 0.8


def test_self_motion_with_a_spacing_gives_grasps_along_every_free_stretch(scene, default_scenario):
    """With a spacing, the grasps come every so far along each free stretch too (here the
    grasp's own is too short for one): verified, apart, the stretches' first among them."""
    resting = resting_placement(default_scenario, Placement((0.2, 0.3, 0.93), -0.5))
    first = solve_grasp(scene, resting)
    starts = list(self_motion_grasps(scene, resting, first.q))
    spaced = list(self_motion_grasps(scene, resting, first.q, spacing=0.12))
    assert len(spaced) > len(starts)
    for q in spaced:
        assert verify_grasp(scene, q, resting).ok
    chest = sorted(q[0] for q in spaced)
    assert min(np.diff(chest)) > 0.02  # apart, not one grasp returned twice
    for q in starts:
        assert any(np.abs(q - other).max() < 1e-12 for other in spaced)


def test_a_start_that_does_not_converge_is_followed_by_the_restarts(scene, default_scenario):
    """An attempt that runs out of iterations says nothing about the others: the restarts
    go on after it (they used to stop there)."""
    cube = default_scenario.cube_start
    far = np.clip(
        scene.q_rest + np.random.default_rng(0).normal(0.0, 2.0, scene.model.nq),
        scene.lower,
        scene.upper,
    )
    options = GraspOptions(max_iterations=8)
    alone = solve_grasp(scene, cube, far, dataclasses.replace(options, restarts=0))
    assert alone.reason == "not_converged"
    result = solve_grasp(scene, cube, far, options)
    assert result.ok and verify_grasp(scene, result.q, cube).ok


def test_a_grasp_that_only_the_self_motion_clears(scene):
    """Beside the wall every restart puts an arm on it; following the self-motion of a
    colliding attempt (the hands on their hooks) comes out of the collision."""
    cube = Placement((0.4427, 0.2295, 0.93), 0.0698)
    options = GraspOptions(arm_restarts=0, self_motions=0)
    assert solve_grasp(scene, cube, options=options).reason == "collision"
    result = solve_grasp(scene, cube, options=dataclasses.replace(options, self_motions=1))
    assert result.ok and verify_grasp(scene, result.q, cube).ok


def test_a_grasp_far_from_the_rest_posture_is_found_by_whole_draws(scene, default_scenario):
    """random.toml's random-079 goal, far out on the left: only grasps with the chest
    turned past 1.1 rad (the left wrist on its limit) are clear. The restarts around the
    rest posture all collide or stall (and before the whole draws, the arm-by-arm ones
    did too); drawing every joint within its limits, and following the self-motions of
    those that collide, reaches them."""
    cube = resting_placement(default_scenario, Placement((0.2663, 0.3072, 0.93), -0.7638))
    around_the_rest = GraspOptions(arm_restarts=0, self_motions=0)
    assert not solve_grasp(scene, cube, options=around_the_rest).ok
    result = solve_grasp(scene, cube)
    assert result.ok and verify_grasp(scene, result.q, cube).ok
    assert result.q[scene.joint_names.index("CHEST_JOINT0")] > 1.1


def test_a_grasp_past_attempts_stalled_at_the_limits_is_found(scene, default_scenario):
    """random.toml's random-097 goal, as the grasp stage of seed 1 meets it (the start
    solved first): no attempt collides, all stall at a joint limit, and the draws that
    follow them (as many as after a collision) find a grasp; a quarter as many did not."""
    start, goal = (
        resting_placement(default_scenario, Placement(xyz, yaw))
        for xyz, yaw in (((0.5407, 0.1502, 0.93), -0.3613), ((0.3715, 0.3372, 0.93), -0.7767))
    )
    rng = np.random.default_rng(1)
    assert solve_grasp(scene, start, rng=rng).ok
    result = solve_grasp(scene, goal, rng=rng)
    assert result.ok and verify_grasp(scene, result.q, goal).ok, result.message


def test_a_grasp_beside_the_chest_needs_the_300_arm_restarts(scene, default_scenario):
    """anywhere.toml's anywhere-039 start, 2 cm from the chest, as seed 1's grasp stage
    meets it: 1000 plain restarts hold it, and so do the default 300 arm restarts; 200
    called it a collision of both forearms with the chest."""
    cube = resting_placement(default_scenario, Placement((0.2402, 0.0171, 0.93), -0.2282))
    fewer = GraspOptions(arm_restarts=200)
    refused = solve_grasp(scene, cube, options=fewer, rng=np.random.default_rng(1))
    assert refused.reason == "collision" and "CHEST_JOINT0_Link" in refused.message
    result = solve_grasp(scene, cube, rng=np.random.default_rng(1))
    assert result.ok and verify_grasp(scene, result.q, cube).ok, result.message


def test_arm_restarts_clear_an_elbow_on_the_wall(scene):
    """The lab's table3-06 goal: the restarts around the rest posture all put the right
    elbow on the wall; drawing the right arm again, within its limits, finds a free grasp.
    A placement no grasp clears names the pairs and the postures tried."""
    cube = Placement((0.4, 0.20739531, 0.93), 0.68168369)
    plain = GraspOptions(arm_restarts=0, self_motions=0)
    refused = solve_grasp(scene, cube, options=plain)
    assert refused.reason == "collision"
    assert "obstacle:wall" in refused.message and "21 postures" in refused.message
    result = solve_grasp(scene, cube)
    assert result.ok and verify_grasp(scene, result.q, cube).ok


def test_an_unreachable_placement_is_refused_without_a_search(scene):
    result = solve_grasp(scene, Placement((1.2, 0.0, 0.93)))
    assert result.reason == "unreachable" and result.iterations == 0


def test_a_warm_start_asks_the_reach_bound_once_its_attempt_fails(scene, default_scenario):
    """The carry's warm starts skip the bound while they converge; one toward a hook out of
    reach is refused as unreachable all the same, after its one attempt, from where it
    started (with and without restarts)."""
    start = default_scenario.cube_start
    near = solve_grasp(scene, start)
    assert near.ok
    for options in (GraspOptions(restarts=0), GraspOptions()):
        result = solve_grasp(scene, Placement((1.2, 0.0, 0.93)), near.q, options)
        assert result.reason == "unreachable" and "beyond" in result.message
        assert 0 < result.iterations <= options.max_iterations
        assert np.array_equal(result.q, near.q)
    x, y, z = start.xyz
    nearby = Placement((x + 0.01, y, z), start.yaw)
    step = solve_grasp(scene, nearby, near.q, GraspOptions(restarts=0))
    assert step.ok and step.iterations <= 3


def test_the_restarts_leave_the_joints_that_move_no_hand_where_they_were(scene, default_scenario):
    """The drop test's goal (0.4, 0.19): its grasp needs random restarts, which drew the
    head too (the IK never moves it back: it moves no hand), and the carry could not join
    that goal's grasp, head turned 1 rad, to the start's (seed 3: no path in 10 s)."""
    goal = resting_placement(default_scenario, Placement((0.4, 0.19, 0.93), 0.0))
    rng = np.random.default_rng(3)
    solve_grasp(scene, resting_placement(default_scenario, default_scenario.cube_start), rng=rng)
    grasp = solve_grasp(scene, goal, rng=rng)  # the grasp stage's draws, in its order
    assert grasp.ok
    head = scene.still_indices
    assert len(head) == 2
    np.testing.assert_array_equal(grasp.q[head], scene.q_rest[head])


def test_a_planner_step_gives_what_solve_grasp_gives_without_restarts(scene, default_scenario):
    """`solve_grasp_step` (the planner's steps) against `solve_grasp` with no restarts, from
    warm starts that converge at once, that take a few iterations, that land in the wall
    and that cannot converge (a cube out of reach): "ok" and "collision" where solve_grasp
    says so, with the same q."""
    rng = np.random.default_rng(0)
    start = default_scenario.cube_start
    q = solve_grasp(scene, start).q
    wall = default_scenario.obstacles[0].placement
    options = GraspOptions(restarts=0, explain=False)
    reasons = set()
    for offset in [(0.0, 0.0), (0.01, 0.0), (0.0, 0.05), (0.1, 0.0), (0.9, 0.0)]:
        for _ in range(5):
            cube = Placement((start.xyz[0] + offset[0], start.xyz[1] + offset[1], start.xyz[2]))
            guess = q + rng.normal(0.0, 0.02, scene.model.nv)
            expected = solve_grasp(scene, cube, guess, options)
            got, reason = solve_grasp_step(scene, cube.se3(), guess, options)
            if expected.reason in ("ok", "collision"):  # (else solve_grasp says where it began)
                np.testing.assert_array_equal(got, expected.q)
            assert (reason == "ok", reason == "collision") == (
                expected.reason == "ok",
                expected.reason == "collision",
            ), (offset, reason, expected.reason)
            reasons.add(reason)
    in_wall = Placement((wall.xyz[0], wall.xyz[1], start.xyz[2]))
    expected = solve_grasp(scene, in_wall, q, options)
    got, reason = solve_grasp_step(scene, in_wall.se3(), q, options)
    np.testing.assert_array_equal(got, expected.q)
    assert reason == expected.reason == "collision"
    assert "ok" in reasons and len(reasons - {"ok"}) >= 1, reasons


def test_only_a_convergence_within_the_tolerances_is_taken_for_the_hands_on_their_hooks():
    tolerances = GraspTolerances()
    assert converged_is_on_hooks(GraspOptions(), tolerances)
    assert not converged_is_on_hooks(GraspOptions(convergence=2e-3), tolerances)
    assert converged_is_on_hooks(
        GraspOptions(convergence=2e-3), GraspTolerances(position=3e-3, rotation=3e-3)
    )
