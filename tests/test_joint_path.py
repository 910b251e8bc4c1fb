"""The joint-space RRT-Connect of the free phases, on a toy free space with a known answer."""

from __future__ import annotations

import threading

import numpy as np

from workbench.joint_path import (
    JointPathOptions,
    plan_group_by_group,
    plan_joint_path,
    segment_is_free,
)

LOWER, UPPER = np.zeros(2), np.ones(2)


def thin_wall(q: np.ndarray) -> bool:
    """Free unless in a 4 mm thick wall at x = 0.5 below y = 0.8: coarse checks (1 cm
    apart) can step over it, the fine ones (3 mm) cannot."""
    return not (0.5 <= q[0] <= 0.504 and q[1] < 0.8)


def test_the_straight_line_when_it_is_free():
    result = plan_joint_path(
        lambda q: True,
        np.array([0.1, 0.1]),
        np.array([0.9, 0.2]),
        LOWER,
        UPPER,
        np.random.default_rng(0),
    )
    assert result.ok and len(result.waypoints) == 2
    assert result.message == "the straight line is free"


def test_a_path_around_a_wall_the_coarse_checks_would_miss():
    start, goal = np.array([0.2, 0.2]), np.array([0.8, 0.2])
    options = JointPathOptions(step=0.003, search_step=0.01, extend=0.2)
    for seed in range(5):
        result = plan_joint_path(
            thin_wall, start, goal, LOWER, UPPER, np.random.default_rng(seed), options
        )
        assert result.ok, result.message
        path = result.waypoints
        assert np.array_equal(path[0], start) and np.array_equal(path[-1], goal)
        # Every edge is free at the fine step: the path goes over the wall's end.
        for a, b in zip(path, path[1:]):
            assert segment_is_free(thin_wall, a, b, 0.001)
        assert max(q[1] for q in path) >= 0.8


def test_the_same_seed_gives_the_same_path():
    start, goal = np.array([0.2, 0.2]), np.array([0.8, 0.2])

    def plan():
        return plan_joint_path(thin_wall, start, goal, LOWER, UPPER, np.random.default_rng(4))

    np.testing.assert_array_equal(plan().waypoints, plan().waypoints)


def test_failures_have_reasons():
    start, goal = np.array([0.2, 0.2]), np.array([0.8, 0.2])
    rng = np.random.default_rng(0)
    blocked = plan_joint_path(lambda q: q[0] < 0.5, start, goal, LOWER, UPPER, rng)
    assert not blocked.ok and blocked.reason == "goal_blocked" and blocked.waypoints is None
    inside = plan_joint_path(lambda q: q[0] > 0.5, start, goal, LOWER, UPPER, rng)
    assert inside.reason == "start_blocked"
    # A wall across the whole space: no path, within the iterations given.
    wall = plan_joint_path(
        lambda q: not 0.45 < q[0] < 0.55,
        start,
        goal,
        LOWER,
        UPPER,
        rng,
        JointPathOptions(max_iterations=200),
    )
    assert not wall.ok and wall.reason == "max_iterations" and wall.iterations == 200
    cancel = threading.Event()
    cancel.set()
    cancelled = plan_joint_path(thin_wall, start, goal, LOWER, UPPER, rng, cancel=cancel)
    assert cancelled.reason == "cancelled"


def test_joints_not_moving_keep_their_values():
    start, goal = np.array([0.2, 0.2, 0.7]), np.array([0.8, 0.2, 0.7])
    result = plan_joint_path(
        lambda q: thin_wall(q[:2]),
        start,
        goal,
        np.zeros(3),
        np.ones(3),
        np.random.default_rng(1),
        moving=np.array([True, True, False]),
    )
    assert result.ok
    assert np.all(result.waypoints[:, 2] == 0.7)


def two_wells(q: np.ndarray) -> bool:
    """Two arms of two joints each (q[:2], q[2:]); past x = 0.6 each must keep within 2 cm
    of y = 0.5, and past x = 0.8 within a funnel that widens from there: a search of both at
    once must keep both arms in their wells at the same time."""
    return all(x < 0.6 or abs(y - 0.5) < 0.02 + max(0.0, x - 0.8) for x, y in (q[:2], q[2:]))


def test_one_group_at_a_time_passes_what_both_at_once_cannot():
    start, goal = np.array([0.2, 0.2, 0.2, 0.8]), np.array([0.9, 0.55, 0.9, 0.45])
    lower, upper = np.zeros(4), np.ones(4)
    options = JointPathOptions(max_iterations=1000)
    both = plan_joint_path(two_wells, start, goal, lower, upper, np.random.default_rng(0), options)
    assert not both.ok and both.reason == "max_iterations"
    result = plan_group_by_group(
        two_wells, start, goal, lower, upper, np.random.default_rng(0), [[0, 1], [2, 3]], options
    )
    assert result.ok, result.message
    assert "one group of joints at a time" in result.message
    path = result.waypoints
    assert np.array_equal(path[0], start) and np.array_equal(path[-1], goal)
    assert all(segment_is_free(two_wells, a, b, options.step) for a, b in zip(path, path[1:]))


def test_one_group_at_a_time_says_why_not():
    start, goal = np.array([0.2, 0.5, 0.2, 0.5]), np.array([0.8, 0.5, 0.8, 0.5])
    walled = lambda q: two_wells(q) and not (0.49 <= q[2] <= 0.51)  # noqa: E731
    result = plan_group_by_group(
        walled,
        start,
        goal,
        np.zeros(4),
        np.ones(4),
        np.random.default_rng(0),
        [[0, 1], [2, 3]],
        JointPathOptions(max_iterations=50),
    )
    assert not result.ok and result.reason == "max_iterations"
    assert result.iterations >= 50 and result.waypoints is None
