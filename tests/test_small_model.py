"""The small two-arm test robot (tests/models/two_arm: the project's own URDF, a profile given
by a path relative to the scenario, its model in a plain folder): the grasp IK, the carry
planner, the task plan, the trajectory and the simulator on it, every stage but the
simulation in a fraction of a second, with a continuous wrist carried across a half turn
(pinocchio gives it two coordinates, cos and sin; the workbench's q, one angle).

The robot: a chest on a vertical lift and two planar arms (shoulder, elbow, continuous
wrist, all about the vertical), 7 degrees of freedom, no SRDF. The wrists' zero is turned
so that the grasps of the scenario's start and goal have each wrist on either side of pi:
any motion between them crosses it, in the IK's, the planner's, the trajectory's and
pybullet's angles alike."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path as FilePath

import numpy as np
import pinocchio as pin
import pytest

from workbench.control import simulate_task, verify_delivery
from workbench.grasp import solve_grasp, verify_grasp
from workbench.options import OptionError
from workbench.path import GraspPath
from workbench.planner import CarryOptions, plan_straight, plan_transport, verify_path
from workbench.sim import SimWorld
from workbench.task import PHASES, TaskOptions, plan_task, verify_task_plan
from workbench.task_trajectory import build_task_trajectory, verify_task_trajectory
from workbench.trajectory import CONTROL_STEP_S, TrajectoryOptions, build_trajectory, limits

MODEL = FilePath(__file__).resolve().parent / "models" / "two_arm"
ARMS = {
    "left_arm": ("left_shoulder", "left_elbow", "left_wrist"),
    "right_arm": ("right_shoulder", "right_elbow", "right_wrist"),
}
WRISTS = ["left_wrist", "right_wrist"]
CARRY = CarryOptions()
TIME_LIMIT = 600.0
"""A time limit for the carry's search and the task plan that no run comes near: the
searches are bounded by their iteration counts, so that a busy machine plans the same."""


def _carry(scene, grasps, seed: int):
    """The carry planner between the two grasps, from the scenario's start to its goal."""
    scenario = scene.scenario
    return plan_transport(
        scene,
        scenario.cube_start,
        scenario.cube_goal,
        grasps[0].q,
        grasps[1].q,
        CARRY,
        rng=np.random.default_rng(seed),
        time_limit=TIME_LIMIT,
    )


def _wrists(scene) -> list[int]:
    return [scene.joint_names.index(name) for name in WRISTS]


def _wrapped(scene, path: GraspPath) -> GraspPath:
    """The path with each configuration's continuous angles taken into (-pi, pi] (through
    pinocchio's cos and sin): the same grasps, the angles in another chart."""
    return GraspPath(path.placements, np.array([scene.from_pin_q(scene.pin_q(q)) for q in path.q]))


def _turn_jump(angles: np.ndarray) -> int:
    """The first index at which wrapped angles jump by more than half a turn."""
    return int(np.flatnonzero(np.abs(np.diff(angles)) > math.pi)[0]) + 1


def _crosses_half_turn(angles: np.ndarray) -> bool:
    """Whether the (unwrapped) angles go from below pi to above it or back."""
    return bool(angles.min() < math.pi < angles.max())


@pytest.fixture(scope="module")
def grasps(two_arm_scene):
    """The IK's grasps of the scenario's start and goal (seeded)."""
    scenario = two_arm_scene.scenario
    return tuple(
        solve_grasp(two_arm_scene, placement, rng=np.random.default_rng(0))
        for placement in (scenario.cube_start, scenario.cube_goal)
    )


@pytest.fixture(scope="module")
def task_plan(two_arm_scene):
    scenario = two_arm_scene.scenario
    return plan_task(
        two_arm_scene,
        scenario.cube_start,
        scenario.cube_goal,
        options=TaskOptions(time_limit=TIME_LIMIT),
        rng=np.random.default_rng(0),
        carry=CARRY,
    )


@pytest.fixture(scope="module")
def timed(two_arm_scene, task_plan):
    assert task_plan.ok, task_plan.message
    return build_task_trajectory(two_arm_scene, task_plan)


# ---------------------------------------------------------------------------- the model


def test_the_profile_is_a_path_and_its_model_a_plain_folder(two_arm_scenario, two_arm_scene):
    scene = two_arm_scene
    assert two_arm_scenario.robot == str(MODEL / "two_arm.toml")
    assert scene.robot.folder == MODEL
    assert scene.robot_files.urdf == MODEL / "two_arm.urdf" and scene.robot_files.srdf is None
    assert dict(scene.joint_groups) == {"torso": ("lift",), **ARMS}
    assert scene.continuous_joints == WRISTS
    assert (scene.model.nq, scene.model.nv) == (9, 7) and len(scene.q_rest) == 7
    assert np.all(np.isinf(scene.lower[_wrists(scene)]))
    assert np.all(np.isfinite(np.delete(scene.lower, _wrists(scene))))


def test_without_an_srdf_adjacent_links_alone_are_left_unchecked(two_arm_scene):
    """The elbow's two links touch where they join: not checked. The left forearm swung
    across the right upper arm (links of different arms): checked, and found."""
    scene = two_arm_scene
    far = pin.SE3(np.eye(3), np.array([5.0, 5.0, 5.0]))
    assert scene.collision_pairs(scene.q_rest, far, clearance=0.0) == []
    objects = scene.collision_model.geometryObjects
    checked = {
        frozenset(scene.model.frames[objects[i].parentFrame].name for i in (p.first, p.second))
        for p in scene.collision_model.collisionPairs
        if max(p.first, p.second) < scene.robot_geometry_count
    }
    assert frozenset(("left_upper_arm", "left_forearm")) not in checked
    assert frozenset(("chest", "left_upper_arm")) not in checked
    assert frozenset(("left_upper_arm", "left_hand")) in checked
    crossed = scene.configuration({"lift": 0.1, "left_shoulder": -1.3})
    assert ("left_forearm", "right_upper_arm") in scene.collision_pairs(crossed, far, 0.0)


# ---------------------------------------------------------------------------- the grasp


def test_an_arm_on_a_lift_still_has_a_reach_bound(two_arm_scene, two_arm_scenario):
    """The arms hang on a prismatic lift: their reach is a sphere about the lift's origin
    (before, no bound at all: a cube 3 m away cost the IK's attempts)."""
    far = dataclasses.replace(two_arm_scenario.cube_start, xyz=(3.0, 0.0, 0.93))
    assert "beyond the left arm's reach" in two_arm_scene.out_of_reach(far)
    assert solve_grasp(two_arm_scene, far).reason == "unreachable"
    assert two_arm_scene.out_of_reach(two_arm_scenario.cube_start) is None
    assert two_arm_scene.out_of_reach(two_arm_scenario.cube_goal) is None


def test_the_grasp_ik_holds_both_ends_a_wrist_past_a_half_turn(two_arm_scene, grasps):
    """Both grasps verify; the goal's left wrist is past pi: the IK's steps add to the angle
    (from the rest posture's 3.1), pinocchio's cos and sin say the same turn, and the angle
    taken into (-pi, pi] is the same grasp."""
    scene = two_arm_scene
    scenario = scene.scenario
    for grasp, placement in zip(grasps, (scenario.cube_start, scenario.cube_goal)):
        assert grasp.ok, grasp.message
        verdict = verify_grasp(scene, grasp.q, placement)
        assert verdict.ok, verdict.message
        assert verdict.hand_errors.worst_position < 1e-3
    left = _wrists(scene)[0]
    start, goal = grasps[0].q[left], grasps[1].q[left]
    assert start < math.pi < goal < math.pi + 0.5
    joint = scene.model.joints[scene.model.getJointId("left_wrist")]
    cos_sin = scene.pin_q(grasps[1].q)[joint.idx_q : joint.idx_q + 2]
    np.testing.assert_allclose(cos_sin, [math.cos(goal), math.sin(goal)], atol=1e-12)
    wrapped = scene.from_pin_q(scene.pin_q(grasps[1].q))
    assert wrapped[left] == pytest.approx(goal - 2 * math.pi, abs=1e-12)
    assert verify_grasp(scene, wrapped, scenario.cube_goal).ok
    turned = grasps[1].q.copy()
    turned[left] += 0.05  # a planted defect: the hand turned off its hook
    assert verify_grasp(scene, turned, scenario.cube_goal).reason == "off_hooks"


# ---------------------------------------------------------------------------- the carry


def test_the_carry_planner_takes_the_box_over_the_wall(two_arm_scene, grasps):
    scene = two_arm_scene
    scenario = scene.scenario
    start, goal = scenario.cube_start, scenario.cube_goal
    straight = plan_straight(scene, start, goal, grasps[0].q, CARRY)
    assert not straight.ok and straight.reason == "blocked", straight.message
    result = _carry(scene, grasps, seed=0)
    assert result.ok, result.message
    assert verify_path(scene, result.path, start, goal).ok
    wall = scenario.obstacles[0]
    wall_top = wall.placement.xyz[2] + wall.size[2] / 2
    positions = result.path.cube_positions
    above = np.abs(positions[:, 1] - wall.placement.xyz[1]) < wall.size[1] / 2
    assert above.any()
    assert np.all(positions[above, 2] - scenario.cube.size[2] / 2 > wall_top)


def test_the_carry_turns_a_wrist_across_a_half_turn_in_one_chart(two_arm_scene, grasps):
    """Along the carry the left wrist's angle crosses pi in small steps. The same grasps with
    their angles taken into (-pi, pi] (a defect that adding to pinocchio's q would plant)
    each verify, but the path jumps by a turn there: `verify_path` says where."""
    scene = two_arm_scene
    scenario = scene.scenario
    start, goal = scenario.cube_start, scenario.cube_goal
    result = _carry(scene, grasps, seed=1)
    assert result.ok, result.message
    left = _wrists(scene)[0]
    angles = result.path.q[:, left]
    assert _crosses_half_turn(angles)
    assert np.abs(np.diff(angles)).max() <= CARRY.joint_step
    wrapped = _wrapped(scene, result.path)
    assert all(verify_grasp(scene, q, p).ok for q, p in zip(wrapped.q, wrapped.placements))
    verdict = verify_path(scene, wrapped, start, goal)
    crossing = _turn_jump(wrapped.q[:, left])
    assert (verdict.reason, verdict.index) == ("gap", crossing)


def test_the_carry_planner_stops_at_its_time_limit(two_arm_scene, grasps):
    """No way over the wall (no lift): the search runs until `time_limit`, an argument of
    the standalone planner (a task plan passes each carry attempt its share)."""
    scene = two_arm_scene
    start, goal = scene.scenario.cube_start, scene.scenario.cube_goal
    boxed = CarryOptions(lift=0.0, max_iterations=10**9)
    result = plan_transport(scene, start, goal, grasps[0].q, grasps[1].q, boxed, time_limit=0.2)
    assert (result.reason, result.message) == ("timeout", "no path in 0.2 s")
    assert 0.2 <= result.stats.search_seconds < 5.0
    with pytest.raises(OptionError, match="time_limit: must be more than 0"):
        plan_transport(scene, start, goal, grasps[0].q, grasps[1].q, boxed, time_limit=0.0)


# ---------------------------------------------------------------------------- the task


def test_the_task_plan_is_verified(two_arm_scene, task_plan):
    scene = two_arm_scene
    scenario = scene.scenario
    assert task_plan.ok, task_plan.message
    assert tuple(phase.name for phase in task_plan.phases) == PHASES
    verdict = verify_task_plan(scene, task_plan, scenario.cube_start, scenario.cube_goal)
    assert verdict.ok, verdict.message
    carry = task_plan.phase("carry").path
    assert _crosses_half_turn(carry.q[:, _wrists(scene)[0]])


def test_the_task_plan_check_catches_a_wrapped_wrist_and_a_wrong_end(two_arm_scene, task_plan):
    """Planted defects: one carry waypoint's wrist a turn off (the same grasp, another
    chart), the retreat ending away from the rest posture."""
    scene = two_arm_scene
    scenario = scene.scenario
    phases = list(task_plan.phases)
    index = PHASES.index("carry")
    carry = phases[index].path
    q = carry.q.copy()
    middle = len(q) // 2
    q[middle, _wrists(scene)[0]] -= 2 * math.pi
    assert verify_grasp(scene, q[middle], carry.placements[middle]).ok
    phases[index] = dataclasses.replace(phases[index], path=GraspPath(carry.placements, q))
    verdict = verify_task_plan(scene, tuple(phases), scenario.cube_start, scenario.cube_goal)
    assert (verdict.reason, verdict.phase, verdict.index) == ("held", "carry", middle)

    phases = list(task_plan.phases)
    retreat = phases[-1].path
    q = retreat.q.copy()
    q[-1, 0] += 0.01  # the lift 1 cm off the rest posture
    phases[-1] = dataclasses.replace(phases[-1], path=GraspPath(retreat.placements, q))
    verdict = verify_task_plan(scene, tuple(phases), scenario.cube_start, scenario.cube_goal)
    assert (verdict.reason, verdict.phase) == ("wrong_end", "retreat")


# ---------------------------------------------------------------------------- trajectory


def test_the_trajectory_turns_the_wrist_across_a_half_turn_within_its_limits(
    two_arm_scene, task_plan, timed
):
    scene = two_arm_scene
    assert timed.ok, timed.message
    verdict = verify_task_trajectory(scene, timed.trajectory, task_plan)
    assert verdict.ok, verdict.message
    t = np.arange(0.0, timed.duration_s, CONTROL_STEP_S)
    reference = timed.trajectory.sample(t)
    left = _wrists(scene)[0]
    assert _crosses_half_turn(reference.q[:, left])
    velocity, _ = limits(scene, TrajectoryOptions())
    step = np.abs(np.diff(reference.q[:, left])).max()
    assert step <= 1.01 * velocity[left] * CONTROL_STEP_S


def test_a_carry_fitted_through_wrapped_angles_is_refused(two_arm_scene, task_plan):
    """A planted defect: the carry's waypoints about the wrist's half turn with their angles
    in (-pi, pi]. Each is a verified grasp, but the fit turns the wrist a whole turn back
    between two of them, off the hooks: the trajectory's check refuses it. The same
    waypoints in one chart time and verify."""
    scene = two_arm_scene
    carry = task_plan.phase("carry").path
    wrapped = _wrapped(scene, carry)
    crossing = _turn_jump(wrapped.q[:, _wrists(scene)[0]])
    window = slice(max(0, crossing - 3), crossing + 3)
    around = GraspPath(carry.placements[window], carry.q[window])
    assert build_trajectory(scene, around).ok
    built = build_trajectory(scene, GraspPath(around.placements, wrapped.q[window]))
    assert (built.ok, built.reason) == (False, "off_grasp"), built.message


# ---------------------------------------------------------------------------- simulator


def test_pybullet_reads_the_continuous_wrists_as_their_angles(two_arm_scene):
    scene = two_arm_scene
    q = scene.q_rest.copy()
    left, right = _wrists(scene)
    q[left], q[right] = 3.6, -4.0
    with SimWorld.for_scene(scene) as world:
        world.reset(q)
        measured, _ = world.state()
        np.testing.assert_allclose(measured, q, atol=1e-12)
        data = scene.model.createData()
        pin.framesForwardKinematics(scene.model, data, scene.pin_q(q))
        for frame in scene.hand_frames:
            expected = data.oMf[scene.model.getFrameId(frame)].translation
            np.testing.assert_allclose(world.link_position(frame), expected, atol=1e-6)


def test_the_simulator_delivers_the_box_the_wrist_crossing_a_half_turn(two_arm_scene, timed):
    scene = two_arm_scene
    run = simulate_task(scene, lambda: SimWorld.for_scene(scene), timed.trajectory)
    assert run.ok, run.message
    verdict = verify_delivery(scene.scenario, run, scene)
    assert verdict.ok and verdict.obstacle_contacts == 0, verdict.message
    assert run.metrics.final_position_error_m < 0.01
    left = _wrists(scene)[0]
    measured = run.steps.q[:, left]
    assert _crosses_half_turn(measured)
    assert np.abs(np.diff(measured)).max() < 0.01  # pybullet's angle, never wrapped
    assert run.metrics.tracking_max_rad < 0.05
    goal = scene.scenario.cube_goal
    moved = dataclasses.replace(goal, xyz=(goal.xyz[0] + 0.05, *goal.xyz[1:]))
    missed = verify_delivery(scene.scenario.replace(cube_goal=moved), run, scene)
    assert missed.reason == "missed_goal"  # a planted defect: the box 5 cm from this goal
