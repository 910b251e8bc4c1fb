"""The task plan: every phase planned and verified, planted defects caught, yaw as an angle,
pre-grasp failures explained, a scenario without obstacles lifted, a goal by the chest
planned from the grasp that can leave it."""

from __future__ import annotations

import dataclasses
import math
import re
import threading

import numpy as np
import pinocchio as pin
import pytest

from workbench.control import DeliveryTolerances, simulate_task
from workbench.events import PathFound, PhaseStarted, TreeExtended
from workbench.grasp import solve_grasp, solve_hands, verify_grasp
from workbench.joint_path import segment_is_free
from workbench.path import GraspPath
from workbench.planner import CarryOptions, plan_straight, verify_path
from workbench.planner_types import BETWEEN
from workbench.scenario import Obstacle, Placement
from workbench.scene import Scene
from workbench.sim import SimWorld
from workbench.task import (
    HELD_PHASES,
    LIFT_MARGIN,
    PHASES,
    Candidate,
    EndPlanner,
    Failed,
    TaskOptions,
    TaskPlanner,
    TaskTolerances,
    path_interpolation_is_free,
    plan_task,
    raised,
    resting_placement,
    verify_task_plan,
)
from workbench.task_trajectory import build_task_trajectory


@pytest.fixture(scope="module")
def planned(scene, default_scenario):
    events = []
    plan = plan_task(
        scene,
        default_scenario.cube_start,
        default_scenario.cube_goal,
        rng=np.random.default_rng(0),
        on_event=events.append,
    )
    assert plan.ok, plan.message
    return plan, events


def _with_phase(plan, name: str, q: np.ndarray):
    """The plan's phases with one phase's configurations replaced."""
    phases = list(plan.phases)
    index = PHASES.index(name)
    old = phases[index]
    phases[index] = dataclasses.replace(old, path=GraspPath(old.path.placements, q))
    return tuple(phases)


def test_the_lab_task_is_planned_phase_by_phase(scene, default_scenario, planned):
    plan, _ = planned
    assert [p.name for p in plan.phases] == list(PHASES)
    assert [p.held for p in plan.phases] == [p in HELD_PHASES for p in PHASES]
    verdict = verify_task_plan(scene, plan, default_scenario.cube_start, default_scenario.cube_goal)
    assert verdict.ok, verdict.message
    # From rest back to rest, each phase starting where the one before ended.
    assert np.array_equal(plan.phases[0].path.q[0], scene.q_rest)
    assert np.array_equal(plan.phases[-1].path.q[-1], scene.q_rest)
    for before, after in zip(plan.phases, plan.phases[1:]):
        assert np.array_equal(before.path.q[-1], after.path.q[0]), after.name
    # The cube is taken where it lies and lifted by the lift height before the carry.
    pick = resting_placement(default_scenario, default_scenario.cube_start)
    lift = plan.phase("lift").path
    assert np.allclose(lift.placements[0].translation, pick.translation)
    rise = lift.placements[-1].translation - lift.placements[0].translation
    assert np.allclose(rise, [0.0, 0.0, TaskOptions().lift_height])
    assert min(p.translation[2] for p in plan.phase("carry").path.placements) >= (
        pick.translation[2] + TaskOptions().lift_height - 1e-9
    )
    # The whole motion, for display, has each waypoint once.
    assert len(plan.path) == plan.waypoints - (len(PHASES) - 1)
    assert plan.phase_starts()[PHASES.index("lift")] == sum(
        len(p.path) - 1 for p in plan.phases[:2]
    )


def test_phase_events_feed_the_display(planned):
    _, events = planned
    started = [e.name for e in events if isinstance(e, PhaseStarted)]
    found = {e.phase for e in events if isinstance(e, PathFound)}
    assert set(started) == set(PHASES)
    assert found == set(PHASES)
    # The carry's trees grow after both ends are planned.
    first_tree = next(i for i, e in enumerate(events) if isinstance(e, TreeExtended))
    assert events.index(PhaseStarted("carry")) < first_tree
    assert started[-1] == "carry"


def test_verify_catches_a_waypoint_moved_into_the_wall(scene, default_scenario, planned):
    plan, _ = planned
    approach = plan.phase("approach").path.q.copy()
    assert len(approach) >= 3, "the test needs an inner vertex"
    # An inner vertex moved so that the right hand is in the wall.
    left, right = scene.hand_placements(approach[1])
    wall = default_scenario.obstacles[0].placement.xyz
    inside = solve_hands(scene, (left, pin.SE3(right.rotation, np.array(wall))), approach[1])
    approach[1] = inside.q
    phases = _with_phase(plan, "approach", approach)
    verdict = verify_task_plan(
        scene, phases, default_scenario.cube_start, default_scenario.cube_goal
    )
    assert not verdict.ok and verdict.reason == "collision"
    assert verdict.phase == "approach" and "obstacle:wall" in verdict.message


def test_verify_catches_an_approach_whose_line_between_free_waypoints_collides(
    scene, default_scenario, planned
):
    """The approach's inner vertex dropped (a planted defect): its two remaining waypoints,
    the rest posture and the pre-grasp, are free, but the straight line between them is not
    (the vertex was there to go around): collision, between waypoints 0 and 1."""
    plan, _ = planned
    approach = plan.phase("approach").path
    assert len(approach) == 3, "the test drops the one inner vertex"
    phases = list(plan.phases)
    phases[PHASES.index("approach")] = dataclasses.replace(
        plan.phase("approach"),
        path=GraspPath(approach.placements[::2], approach.q[::2]),
    )
    resting = resting_placement(default_scenario, default_scenario.cube_start)
    for q in approach.q[::2]:
        assert not scene.collides(q, resting, TaskTolerances().clearance)
    verdict = verify_task_plan(
        scene, tuple(phases), default_scenario.cube_start, default_scenario.cube_goal
    )
    assert not verdict.ok and verdict.reason == "collision"
    assert verdict.phase == "approach" and verdict.index == 1
    assert "collides between waypoints 0 and 1" in verdict.message


def test_verify_catches_a_jump_between_phases(scene, default_scenario, planned):
    plan, _ = planned
    lift = plan.phase("lift").path.q.copy()
    lift[0] += 0.01
    phases = _with_phase(plan, "lift", lift)
    verdict = verify_task_plan(
        scene, phases, default_scenario.cube_start, default_scenario.cube_goal
    )
    assert not verdict.ok and verdict.reason == "discontinuous" and verdict.phase == "lift"


def test_verify_catches_a_hand_inside_the_cube_during_the_approach(
    scene, default_scenario, planned
):
    plan, _ = planned
    approach = plan.phase("approach").path.q.copy()
    grasp = plan.phase("close").path.q[-1]  # the hands on the hooks, touching the cube
    approach[-2] = grasp
    phases = _with_phase(plan, "approach", approach)
    verdict = verify_task_plan(
        scene, phases, default_scenario.cube_start, default_scenario.cube_goal
    )
    assert not verdict.ok and verdict.reason == "hands_on_cube" and verdict.phase == "approach"


def test_verify_catches_a_close_that_does_not_end_on_the_hooks(scene, default_scenario, planned):
    """The close stops one sample short of the hooks: alone, a jump to the lift; with the
    lift made to start there too, a close that does not grasp."""
    plan, _ = planned
    start, goal = default_scenario.cube_start, default_scenario.cube_goal
    close = plan.phase("close").path.q.copy()
    close[-1] = close[-2]
    verdict = verify_task_plan(scene, _with_phase(plan, "close", close), start, goal)
    assert not verdict.ok and verdict.reason == "discontinuous" and verdict.phase == "lift"
    phases = list(_with_phase(plan, "close", close))
    lift = phases[PHASES.index("lift")]
    lifted = lift.path.q.copy()
    lifted[0] = close[-1]
    phases[PHASES.index("lift")] = dataclasses.replace(
        lift, path=GraspPath(lift.path.placements, lifted)
    )
    verdict = verify_task_plan(scene, tuple(phases), start, goal)
    assert not verdict.ok and verdict.reason == "not_grasped" and verdict.phase == "close"


def test_verify_checks_the_phase_order(scene, default_scenario, planned):
    plan, _ = planned
    swapped = (plan.phases[1], plan.phases[0], *plan.phases[2:])
    verdict = verify_task_plan(
        scene, swapped, default_scenario.cube_start, default_scenario.cube_goal
    )
    assert not verdict.ok and verdict.reason == "phases"


def test_yaw_is_an_angle(scene, default_scenario, planned):
    """The start turned by a full turn is the same placement: the same plan, as fast."""
    plan, _ = planned
    start = default_scenario.cube_start
    turned = Placement(start.xyz, start.yaw + 2 * math.pi)
    goal = Placement(default_scenario.cube_goal.xyz, default_scenario.cube_goal.yaw - 4 * math.pi)
    again = plan_task(scene, turned, goal, rng=np.random.default_rng(0))
    assert again.ok, again.message
    assert again.carry.stats.iterations == plan.carry.stats.iterations
    assert len(again.phase("carry").path) == len(plan.phase("carry").path)
    np.testing.assert_allclose(again.path.q, plan.path.q, atol=1e-9)
    verdict = verify_task_plan(scene, again, turned, goal)
    assert verdict.ok, verdict.message


def test_a_goal_graspable_only_with_the_hands_swapped_says_so(scene, default_scenario):
    goal = default_scenario.cube_goal
    turned = Placement(goal.xyz, goal.yaw + math.pi)
    plan = plan_task(scene, default_scenario.cube_start, turned, rng=np.random.default_rng(0))
    assert not plan.ok and plan.reason == "swapped_hands"
    assert "half a turn" in plan.message and "goal" in plan.message


def test_a_pre_grasp_failure_names_its_candidates(default_scenario, assets_dir):
    """No wall, but a post 8 to 10 cm outside the goal's right hook, at its height: the one
    opening allowed (5 cm straight out) runs into it, the grasp itself does not."""
    goal = resting_placement(default_scenario, default_scenario.cube_goal)
    scene = Scene(default_scenario, assets_dir)
    right_hook = scene.hook_placements(goal)[1]
    outward = right_hook.rotation[:, 1]
    post = Obstacle(
        "post", (0.02, 0.02, 0.02), Placement(tuple(right_hook.translation + 0.09 * outward))
    )
    blocked = Scene(default_scenario.replace(obstacles=(post,)), assets_dir)
    options = TaskOptions(
        standoffs=(0.05,),
        raise_angles=(0.0,),
        tilt_angles=(0.0,),
        redundant_turns=(0.3,),
        grasp_restarts=0,
    )
    plan = plan_task(
        blocked,
        default_scenario.cube_start,
        default_scenario.cube_goal,
        options=options,
        rng=np.random.default_rng(0),
    )
    assert not plan.ok and plan.reason == "no_pregrasp", plan.message
    assert "at the goal" in plan.message and "post" in plan.message
    tried = [c for c in plan.candidates if c.end == "goal"]
    assert tried and all(c.reason == "collision" for c in tried)
    assert all("obstacle:post" in c.message for c in tried)
    # One opening allowed: one candidate per grasp tried (the IK's, the chest turned, and
    # those along their self-motions), each named by its grasp.
    assert len({c.grasp for c in tried}) == len(tried)
    # The start's end was planned: its candidate that was used is recorded.
    assert any(c.end == "start" and c.reason == "ok" for c in plan.candidates)


def test_a_rest_posture_in_collision_is_refused(scene, default_scenario, assets_dir):
    """An obstacle where the right hand rests: the task would start inside it."""
    _, right = scene.hand_placements(scene.q_rest)
    post = Obstacle("post", (0.04, 0.04, 0.04), Placement(tuple(right.translation)))
    blocked = Scene(default_scenario.replace(obstacles=(post,)), assets_dir)
    plan = plan_task(blocked, default_scenario.cube_start, default_scenario.cube_goal)
    assert not plan.ok and plan.reason == "rest_in_collision"
    assert "RARM_JOINT5_Link-obstacle:post" in plan.message


def test_cancel_stops_the_task_plan(scene, default_scenario):
    cancel = threading.Event()
    cancel.set()
    plan = plan_task(scene, default_scenario.cube_start, default_scenario.cube_goal, cancel=cancel)
    assert not plan.ok and plan.reason == "cancelled"


def test_without_obstacles_the_cube_is_lifted_and_carried(default_scenario, assets_dir):
    """With nothing in the way the carry could stay at table height: the lift takes the cube
    up first, and the simulated delivery checks that it was."""
    scene = Scene(default_scenario.replace(obstacles=()), assets_dir)
    plan = plan_task(
        scene, default_scenario.cube_start, default_scenario.cube_goal, rng=np.random.default_rng(0)
    )
    assert plan.ok, plan.message
    built = build_task_trajectory(scene, plan)
    assert built.ok, built.message
    result = simulate_task(
        scene,
        lambda: SimWorld.for_scene(scene),
        built.trajectory,
        tolerances=DeliveryTolerances.for_task(TaskOptions()),
    )
    assert result.ok, result.message
    assert result.metrics.lifted_m >= TaskOptions().lift_height - 0.01


ACROSS_013 = (
    Placement((0.3595, -0.3379, 0.93), -0.1323),
    Placement((0.2829, 0.111, 0.93), -0.2162),
)
"""across_wall.toml's across-013, the goal 12 cm from the chest: the goal's first grasp
lifts the cube 3 cm into a pocket it cannot leave (the right upper arm meets the chest),
a grasp with the chest turned the other way lifts it 2-2.5 cm and carries it away."""


def test_a_boxed_in_goal_says_what_stops_it(scene):
    """With one carry allowed, the failure names the boxed-in tree and the collision."""
    plan = plan_task(
        scene,
        *ACROSS_013,
        rng=np.random.default_rng(0),
        options=TaskOptions(carry_attempts=1),
        carry=CarryOptions(max_iterations=300),
    )
    assert not plan.ok and plan.reason == "max_iterations", plan.message
    assert "the goal's tree" in plan.message and "above the lifted goal" in plan.message
    assert "CHEST_JOINT0_Link-RARM_JOINT2_Link" in plan.message


def test_a_boxed_in_goal_is_planned_again_from_another_grasp(scene):
    """The next carry starts from another grasp of the goal, outside the pocket: the plan
    is found, and verified, with a set-down that the arms stop short of 3 cm."""
    plan = plan_task(
        scene, *ACROSS_013, rng=np.random.default_rng(0), carry=CarryOptions(max_iterations=300)
    )
    assert plan.ok, plan.message
    assert "another grasp at the goal's end" in plan.phase("carry").message
    set_down = plan.phase("set_down").path.placements
    drop = set_down[0].translation[2] - set_down[-1].translation[2]
    assert TaskOptions().lift_height - LIFT_MARGIN <= drop < TaskOptions().lift_height
    assert "stopped" in plan.phase("set_down").message


def test_the_pocket_flood_gets_out_from_the_grasps_outside_across_013s_pocket(
    scene, default_scenario
):
    """examples/pocket_flood.py, the evidence for a boxed-in end: from the grasps of
    across-013's goal with the chest turned away from the pocket, the fill reaches 10 cm
    up in a few hundred states; from the pocket's first grasp, not within 500."""
    from examples.pocket_flood import ESCAPE_RISE, chest_index, flood

    start, goal = (resting_placement(default_scenario, p) for p in ACROSS_013)
    ends = EndPlanner(scene, TaskOptions(), CarryOptions(), np.random.default_rng(0), None, None)
    grasps = list(ends.grasps("goal", goal, None))
    pocket = [q for q in grasps if q[chest_index(scene)] > 0.1]
    away = [q for q in grasps if q[chest_index(scene)] < -0.1]
    assert pocket and away
    fill = flood(scene, goal, start, pocket[0], most_states=500)
    assert fill.verdict == "stopped" and fill.highest < ESCAPE_RISE, fill
    fill = flood(scene, goal, start, away[0], most_states=500)
    assert fill.verdict == "escaped" and fill.highest >= ESCAPE_RISE, fill


def test_a_lift_stopped_short_counts_only_above_the_margin(scene, default_scenario):
    """A line up that stops at 2.5 cm is a lift for a 3 cm lift height (the margin is 1 cm),
    not for a 4 cm one; `verify_task_plan` asks as much of the plan's lift."""
    pick = resting_placement(default_scenario, default_scenario.cube_start)
    grasp = solve_grasp(scene, pick)
    line = plan_straight(scene, pick, raised(pick, 0.025), grasp.q)
    assert line.ok, line.message
    stopped = dataclasses.replace(line, ok=False, reason="blocked", message="stopped: a test")
    for height, accepted in ((0.03, True), (0.04, False)):
        planner = TaskPlanner(
            scene, TaskOptions(lift_height=height), CarryOptions(), None, None, None
        )
        assert planner.stopped_short(stopped).ok is accepted


def test_held_paths_between_waypoints_keep_the_clearance_asked_for(planned, scene):
    """The lab's set-down passes its right wrist 2.5 mm above the wall: clear at the task's
    1 mm (what the trajectory is held to), not at 2.5 mm."""
    plan, _ = planned
    set_down = plan.phase("set_down").path
    assert path_interpolation_is_free(scene, set_down, 0.003, TaskOptions().clearance)
    assert not path_interpolation_is_free(scene, set_down, 0.003, 0.0025)


class _SomethingOnALine:
    """The scene, with something planted on the straight motion from `q_a` to `q_b` only,
    where `verify_path` does not look (it checks the motion at `BETWEEN`, halfway): every
    configuration strictly between them but there collides (a defect that the waypoints'
    checks and the halfway check cannot see)."""

    def __init__(self, scene, q_a, q_b):
        self._scene, self._q_a, self._line = scene, q_a, q_b - q_a

    def __getattr__(self, name):
        return getattr(self._scene, name)

    def collides(self, q, cube, *args, **kwargs):
        fraction = float((q - self._q_a) @ self._line / (self._line @ self._line))
        on_the_line = np.abs(q - self._q_a - fraction * self._line).max() < 1e-12
        seen = min(abs(fraction - f) for f in (0.0, *BETWEEN, 1.0)) < 1e-9
        if on_the_line and 0.0 < fraction < 1.0 and not seen:
            return True
        return self._scene.collides(q, cube, *args, **kwargs)


def test_verify_catches_a_carry_that_touches_something_between_two_waypoints(
    scene, default_scenario, planned
):
    """Something planted between two middle waypoints of the carry, off its halfway point:
    `verify_path` (waypoints, halfway) passes the carry, and the task's own check of the
    held motion between waypoints, every `collision_step`, refuses it."""
    plan, _ = planned
    carry = plan.phase("carry").path
    k = len(carry) // 2
    planted = _SomethingOnALine(scene, carry.q[k - 1], carry.q[k])
    start, goal = default_scenario.cube_start, default_scenario.cube_goal
    assert verify_path(planted, carry, carry.placements[0], carry.placements[-1]).ok
    verdict = verify_task_plan(planted, plan, start, goal)
    assert not verdict.ok and verdict.reason == "collision" and verdict.phase == "carry"
    assert verdict.message == "carry: touches something between two waypoints"


def test_searches_go_to_the_first_searched_grasp_then_one_to_each_of_the_next(scene):
    def budgets(searches: int) -> list[int]:
        options = TaskOptions(searched_candidates=searches)
        return TaskPlanner(scene, options, CarryOptions(), None, None, None).search_budgets()

    assert budgets(3) == [3, 1, 1]
    assert budgets(0) == []  # no searches at all, as the option says


def test_verify_catches_a_lift_off_the_vertical_or_too_low(scene, default_scenario, planned):
    plan, _ = planned
    start, goal = default_scenario.cube_start, default_scenario.cube_goal
    too_high = TaskTolerances(lift=TaskOptions().lift_height + 0.005)
    verdict = verify_task_plan(scene, plan, start, goal, tolerances=too_high)
    assert not verdict.ok and verdict.reason == "lift" and verdict.phase == "lift"
    assert "less than 3.5 cm" in verdict.message
    # An inner waypoint of the lift moved 1 mm sideways (its grasp moved with it).
    phases = list(plan.phases)
    lift = phases[PHASES.index("lift")].path
    placements = list(lift.placements)
    placements[2] = pin.SE3(placements[2].rotation, placements[2].translation + [0.001, 0, 0])
    moved = GraspPath(tuple(placements), lift.q)
    phases[PHASES.index("lift")] = dataclasses.replace(phases[PHASES.index("lift")], path=moved)
    verdict = verify_task_plan(scene, tuple(phases), start, goal)
    assert not verdict.ok and verdict.reason == "lift", verdict.message
    assert "off the vertical line" in verdict.message


class _FirstGraspsUnopenable(TaskPlanner):
    """A planner whose grasps before `free_from` (in the order tried) have no free opening,
    as if something stood beside their hands: what the pre-grasp search must walk past."""

    free_from = 2

    def pregrasps(self, end, grasp, resting, q_grasp, q_rest):
        if grasp < self.free_from:
            self.candidates.append(
                Candidate(end, grasp, 0.03, 0.0, 0.0, "collision", q=q_grasp, hands_clearance=0.0)
            )
            return [], None
        return super().pregrasps(end, grasp, resting, q_grasp, q_rest)


def test_a_pre_grasp_found_only_on_the_third_grasp(scene, default_scenario):
    resting = resting_placement(default_scenario, default_scenario.cube_start)
    planner = _FirstGraspsUnopenable(
        scene, TaskOptions(), CarryOptions(), np.random.default_rng(0), None, None
    )
    end = next(planner.ends("start", resting, scene.q_rest, None))
    assert end.close.message.startswith("hands grasp 2,")
    assert verify_grasp(scene, end.close.path.q[-1], resting).ok
    used = [c for c in planner.candidates if c.reason == "ok"]
    assert [c.grasp for c in used] == [2]
    assert {0, 1} <= {c.grasp for c in planner.candidates if c.reason == "collision"}


def test_no_pregrasp_only_after_every_grasp(scene, default_scenario):
    """With no grasp openable, the verdict comes after every grasp that the ends produce,
    and says how many."""
    resting = resting_placement(default_scenario, default_scenario.cube_start)
    options = TaskOptions(grasp_restarts=30)
    every = list(
        TaskPlanner(scene, options, CarryOptions(), np.random.default_rng(0), None, None).grasps(
            "start", resting, None
        )
    )
    assert len(every) > 3
    planner = _FirstGraspsUnopenable(
        scene, options, CarryOptions(), np.random.default_rng(0), None, None
    )
    planner.free_from = len(every) + 1
    with pytest.raises(Failed) as failure:
        next(planner.ends("start", resting, scene.q_rest, None))
    assert failure.value.reason == "no_pregrasp"
    opened, lifts = re.search(
        r"openings of (\d+) grasps tried.*; (\d+) more grasps cannot lift", failure.value.message
    ).groups()
    assert int(opened) + int(lifts) == len(every)


class _FirstLiftBent(TaskPlanner):
    """A planner whose first lift at the start leaves the grasp halfway up (as a lift that
    grazes something between waypoints would fail its check): the task must plan that end
    again, not return the refused plan."""

    def ends(self, end, resting, q_rest, hint):
        planned = super().ends(end, resting, q_rest, hint)
        if end == "start":
            first = next(planned)
            q = first.lift.path.q.copy()
            q[len(q) // 2, 3] += 0.05  # a left-arm joint: the hand leaves its hook
            bent = dataclasses.replace(first.lift, path=GraspPath(first.lift.path.placements, q))
            yield dataclasses.replace(first, lift=bent)
        yield from planned


def test_a_phase_that_fails_the_check_is_planned_again(scene, default_scenario):
    start, goal = default_scenario.cube_start, default_scenario.cube_goal
    planner = _FirstLiftBent(
        scene, TaskOptions(), CarryOptions(), np.random.default_rng(0), None, None
    )
    plan = planner.run(start, goal, scene.q_rest, (None, None))
    assert plan.ok, plan.message
    assert verify_task_plan(scene, plan.phases, start, goal).ok
    bent = _FirstLiftBent(
        scene, TaskOptions(), CarryOptions(), np.random.default_rng(0), None, None
    )
    first = next(bent.ends("start", resting_placement(default_scenario, start), scene.q_rest, None))
    assert not np.array_equal(first.lift.path.q, plan.phase("lift").path.q)


def test_verify_catches_a_close_whose_hands_leave_their_line(scene, default_scenario, planned):
    """A middle sample of the close moved 1 cm up (both hands, still clear of everything):
    off_line, at that sample."""
    plan, _ = planned
    close = plan.phase("close").path.q.copy()
    middle = len(close) // 2
    hands = scene.hand_placements(close[middle])
    up = [pin.SE3(h.rotation, h.translation + np.array([0.0, 0.0, 0.01])) for h in hands]
    close[middle] = solve_hands(scene, up, close[middle]).q
    verdict = verify_task_plan(
        scene,
        _with_phase(plan, "close", close),
        default_scenario.cube_start,
        default_scenario.cube_goal,
    )
    assert not verdict.ok and verdict.reason == "off_line", verdict.message
    assert verdict.phase == "close" and verdict.index == middle


def test_verify_catches_an_approach_past_a_joint_limit(scene, default_scenario, planned):
    """A vertex added halfway along the approach's first line, one joint pushed past its
    limit there: limits, naming the joint."""
    plan, _ = planned
    phases = list(plan.phases)
    approach = phases[0]
    q = np.insert(approach.path.q, 1, approach.path.q[:2].mean(axis=0), axis=0)
    joint = scene.joint_names.index("LARM_JOINT0")
    q[1, joint] = scene.upper[joint] + 0.01
    placements = (approach.path.placements[0], *approach.path.placements)
    phases[0] = dataclasses.replace(approach, path=GraspPath(placements, q))
    verdict = verify_task_plan(
        scene, tuple(phases), default_scenario.cube_start, default_scenario.cube_goal
    )
    assert not verdict.ok and verdict.reason == "limits"
    assert verdict.phase == "approach" and verdict.index == 1 and "LARM_JOINT0" in verdict.message


def test_the_task_time_limit_bounds_the_whole_task_plan_all_attempts_together(
    scene, default_scenario
):
    """No way over the wall (no lift, wide margins): the plan ends at its time limit, the
    ends and every carry attempt included, not at one limit per attempt."""
    limit = 1.0
    starts = []
    plan = plan_task(
        scene,
        default_scenario.cube_start,
        default_scenario.cube_goal,
        rng=np.random.default_rng(0),
        on_event=lambda event: starts.append(event) if event == PhaseStarted("carry") else None,
        options=TaskOptions(time_limit=limit),
        carry=CarryOptions(lift=0.0, margin_xy=0.3, max_iterations=1_000_000),
    )
    assert plan.reason == "timeout", plan.message
    assert f"no path in {limit:g} s" in plan.message
    assert plan.seconds < limit + 0.5, f"the plan took {plan.seconds:.2f} s for a {limit:g} s limit"
    # Each attempt gets its share of the time left (a fresh search beats a stuck one).
    assert 1 <= len(starts) <= TaskOptions().carry_attempts


ANYWHERE_048_START = Placement((0.2601, 0.0229, 0.93), -0.2308)
"""anywhere.toml's anywhere-048 start, in front of the chest: every pre-grasp has a forearm
turned half a turn onto its limit and both elbows a few mm from the chest."""


def test_an_approach_that_only_one_arm_at_a_time_finds(scene, default_scenario):
    """The searches of every joint at once fail (they did, and the end was
    approach_blocked); one arm after the other reaches a pre-grasp, every 3 mrad free."""
    resting = resting_placement(default_scenario, ANYWHERE_048_START)
    planner = TaskPlanner(
        scene, TaskOptions(), CarryOptions(), np.random.default_rng(0), None, None
    )
    end = next(planner.ends("start", resting, scene.q_rest, None))
    assert "one group of joints at a time" in end.free.message, end.free.message
    q = end.free.path.q
    assert np.array_equal(q[0], scene.q_rest) and np.array_equal(q[-1], end.close.path.q[0])
    is_free = planner.is_free(resting)
    assert all(segment_is_free(is_free, a, b, 0.003) for a, b in zip(q, q[1:]))
