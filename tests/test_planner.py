"""Planner: verified dense paths, explicit failures, events in tree order, cancel."""

from __future__ import annotations

import threading
import time

import numpy as np
import pinocchio as pin
import pytest

from workbench.events import PathFound, PathImproved, TreeExtended
from workbench.grasp import solve_grasp
from workbench.path import GraspPath
from workbench.planner import CarryOptions, plan_transport, verify_path
from workbench.scenario import Placement


@pytest.fixture(scope="module")
def grasps(scene, default_scenario):
    start = solve_grasp(scene, default_scenario.cube_start)
    goal = solve_grasp(scene, default_scenario.cube_goal)
    assert start.ok and goal.ok
    return start.q, goal.q


@pytest.fixture(scope="module")
def planned(scene, default_scenario, grasps):
    events = []
    result = plan_transport(
        scene,
        default_scenario.cube_start,
        default_scenario.cube_goal,
        *grasps,
        rng=np.random.default_rng(3),
        on_event=events.append,
    )
    return result, events


def test_default_scenario_gives_a_verified_dense_path(scene, default_scenario, planned):
    result, _ = planned
    assert result.ok, result.message
    verdict = verify_path(
        scene, result.path, default_scenario.cube_start, default_scenario.cube_goal
    )
    assert verdict.ok, verdict.message
    # The cube has to rise over the 12 cm wall on its way.
    assert result.path.cube_positions[:, 2].max() > 0.93 + 0.05
    assert result.stats.ik_calls >= len(result.path)


def test_events_arrive_in_tree_order(planned):
    result, events = planned
    seen = {0: set(), 1: set()}
    for event in (e for e in events if isinstance(e, TreeExtended)):
        assert event.parent_index == -1 or event.parent_index in seen[event.tree]
        seen[event.tree].add(event.node_index)
    assert [len(seen[0]), len(seen[1])] == [len(tree) for tree in result.trees]
    kinds = [type(e) for e in events if isinstance(e, (PathFound, PathImproved))]
    assert kinds == [PathFound, PathImproved]


def _broken(path: GraspPath, index: int, placement=None, q=None) -> GraspPath:
    placements = list(path.placements)
    qs = path.q.copy()
    if placement is not None:
        placements[index] = placement
    if q is not None:
        qs[index] = q
    return GraspPath(tuple(placements), qs)


def test_verify_path_rejects_a_gap(scene, default_scenario, planned):
    path = planned[0].path
    middle = len(path) // 2
    gapped = GraspPath(
        path.placements[:middle] + path.placements[middle + 3 :],
        np.delete(path.q, range(middle, middle + 3), axis=0),
    )
    verdict = verify_path(scene, gapped, default_scenario.cube_start, default_scenario.cube_goal)
    assert verdict.reason == "gap"


def test_verify_path_rejects_a_waypoint_off_the_grasp(scene, default_scenario, planned):
    path = planned[0].path
    index = len(path) // 2
    q = path.q[index].copy()
    q[5] += 0.02
    verdict = verify_path(
        scene, _broken(path, index, q=q), default_scenario.cube_start, default_scenario.cube_goal
    )
    assert verdict.reason == "bad_waypoint" and verdict.index == index
    assert "off the hooks" in verdict.message


def test_verify_path_rejects_a_colliding_waypoint(scene, default_scenario, planned):
    path = planned[0].path
    wall = default_scenario.obstacles[0].placement.se3()
    # A grasp of the cube inside the wall: hands on the hooks, cube in the obstacle.
    q = solve_grasp(scene, wall, path.q[len(path) // 2]).q
    verdict = verify_path(
        scene,
        _broken(path, len(path) // 2, wall, q),
        default_scenario.cube_start,
        default_scenario.cube_goal,
    )
    assert verdict.reason == "bad_waypoint"
    assert "collision" in verdict.message


def test_verify_path_checks_the_ends(scene, default_scenario, planned):
    path = planned[0].path
    verdict = verify_path(scene, path, default_scenario.cube_goal, default_scenario.cube_goal)
    assert verdict.reason == "wrong_start"


def test_verify_path_rejects_a_last_waypoint_off_the_goal(scene, default_scenario, planned):
    """A planted defect: the planned (verified) path, checked against a goal 2 cm beside its
    own; the start is right, so only the goal's check can refuse it."""
    path = planned[0].path
    x, y, z = default_scenario.cube_goal.xyz
    beside = Placement((x, y + 0.02, z), default_scenario.cube_goal.yaw)
    verdict = verify_path(scene, path, default_scenario.cube_start, beside)
    assert not verdict.ok
    assert verdict.reason == "wrong_goal"
    assert verdict.index == len(path) - 1
    assert verdict.message.startswith("the last waypoint is 0.02 m")


def test_goal_inside_the_obstacle_fails_fast(scene, default_scenario, grasps):
    wall = default_scenario.obstacles[0].placement
    goal = Placement((wall.xyz[0], wall.xyz[1], 0.93))
    started = time.perf_counter()
    result = plan_transport(scene, default_scenario.cube_start, goal, grasps[0], None)
    assert result.reason == "collision"
    assert result.message.startswith("no grasp at the goal: ")
    assert "collision" not in result.message  # the reason word, said once
    assert time.perf_counter() - started < 1.0


def test_goal_out_of_reach_fails_fast(scene, default_scenario, grasps):
    result = plan_transport(
        scene, default_scenario.cube_start, Placement((1.2, 0.3, 0.93)), grasps[0]
    )
    assert result.reason in ("unreachable", "joint_limits", "not_converged")
    assert result.message.startswith("no grasp at the goal: ") and "reach" in result.message


def test_cancel_stops_the_planner(scene, default_scenario, grasps):
    cancel = threading.Event()
    after_cancel = []

    def on_event(event):
        if cancel.is_set():
            after_cancel.append(event)
        elif isinstance(event, TreeExtended) and event.node_index >= 20:
            cancel.set()

    options = CarryOptions(goal_bias=0.0)
    result = plan_transport(
        scene,
        default_scenario.cube_start,
        default_scenario.cube_goal,
        *grasps,
        options,
        np.random.default_rng(0),
        on_event,
        cancel,
    )
    assert result.reason == "cancelled"
    assert len(after_cancel) <= 1  # at most the step under way when it was set
    assert sum(len(tree) for tree in result.trees) > 20  # the trees so far are kept


def test_iteration_cap_is_reported(scene, default_scenario, grasps):
    options = CarryOptions(max_iterations=1, goal_bias=0.0, bidirectional=False)
    result = plan_transport(
        scene,
        default_scenario.cube_start,
        default_scenario.cube_goal,
        *grasps,
        options,
        np.random.default_rng(0),
    )
    assert result.reason == "max_iterations"
    assert result.path is None


def test_single_tree_also_finds_a_path(scene, default_scenario, grasps):
    options = CarryOptions(bidirectional=False)
    result = plan_transport(
        scene,
        default_scenario.cube_start,
        default_scenario.cube_goal,
        *grasps,
        options,
        np.random.default_rng(1),
    )
    assert result.ok, result.message
    assert len(result.trees) == 1
    # Like RRT-Connect's, the path ends at the goal's grasp (the task's set-down starts there).
    np.testing.assert_array_equal(result.path.q[-1], grasps[1])
    np.testing.assert_array_equal(result.path.q[0], grasps[0])


def test_yaw_is_an_angle(scene, default_scenario, grasps, planned):
    """A goal at yaw + 2 pi k is the goal at yaw: the same search, the same path."""
    goal = default_scenario.cube_goal
    turned = Placement(goal.xyz, goal.yaw + 2 * np.pi)
    start = default_scenario.cube_start
    result = plan_transport(
        scene,
        Placement(start.xyz, start.yaw - 4 * np.pi),
        turned,
        *grasps,
        rng=np.random.default_rng(3),
    )
    assert result.ok, result.message
    assert result.stats.iterations == planned[0].stats.iterations
    np.testing.assert_allclose(result.path.q, planned[0].path.q, atol=1e-9)
    assert verify_path(scene, result.path, start, turned).ok


def test_same_seed_same_path(scene, default_scenario, grasps):
    def plan():
        return plan_transport(
            scene,
            default_scenario.cube_start,
            default_scenario.cube_goal,
            *grasps,
            rng=np.random.default_rng(5),
        )

    first, second = plan(), plan()
    assert first.ok and np.array_equal(first.path.q, second.path.q)


def test_tree_segments_join_parents_to_children(planned):
    tree = planned[0].trees[0]
    segments = tree.segments()
    assert segments.shape == (len(tree) - 1, 2, 3)
    child = np.flatnonzero(tree.parents >= 0)[0]
    assert np.allclose(segments[0, 0], tree.positions[tree.parents[child]])


def test_upright_placements_only(scene, default_scenario, grasps):
    tilted = pin.SE3(pin.rpy.rpyToMatrix(0.3, 0.0, 0.0), np.array([0.4, 0.11, 0.93]))
    result = plan_transport(scene, default_scenario.cube_start, tilted, grasps[0], grasps[1])
    assert not result.ok and result.reason == "not_upright"
    assert result.message.startswith("the goal is tilted") and "upright" in result.message


class _CollidingBetween:
    """The scene, but with something planted between two of the path's waypoints only: every
    configuration that is not one of `waypoints` collides (a defect the waypoints' own
    checks cannot see)."""

    def __init__(self, scene, waypoints):
        self._scene, self._waypoints = scene, waypoints

    def __getattr__(self, name):
        return getattr(self._scene, name)

    def collides(self, q, cube, *args, **kwargs):
        if np.abs(self._waypoints - q).max(axis=1).min() < 1e-12:
            return self._scene.collides(q, cube, *args, **kwargs)
        return True


def test_verify_path_rejects_a_collision_between_waypoints(scene, default_scenario, planned):
    path = planned[0].path
    planted = _CollidingBetween(scene, path.q)
    verdict = verify_path(planted, path, default_scenario.cube_start, default_scenario.cube_goal)
    assert verdict.reason == "collision_between" and verdict.index == 1
    assert verify_path(scene, path, default_scenario.cube_start, default_scenario.cube_goal).ok
