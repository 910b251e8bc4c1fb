"""Bezier curves, the fitted trajectory of a grasp path, joint motions, verify_trajectory."""

from __future__ import annotations

import copy
import math

import numpy as np
import pinocchio as pin
import pytest

from workbench.curves import (
    Bezier,
    PiecewiseBezier,
    SplineFit,
    bernstein,
    fit_spline,
    segment_demand,
    solve_banded,
)
from workbench.grasp import GraspOptions, solve_grasp
from workbench.path import GraspPath
from workbench.quaternions import quaternions_of
from workbench.scenario import Obstacle, Placement
from workbench.scene import Scene
from workbench.trajectory import (
    CubeMotion,
    Trajectory,
    TrajectoryOptions,
    build_trajectory,
    joint_motion,
    through_waypoints,
    verify_trajectory,
)


def polyline_path(scene, start: pin.SE3, offsets, step: float = 0.005) -> GraspPath:
    """Cube placements along a polyline from `start` (offsets in metres), every `step`,
    each held by a warm-started grasp; fails the test if a grasp is not verified."""
    corners = [start.translation.copy()]
    for offset in offsets:
        corners.append(corners[-1] + np.asarray(offset, dtype=float))
    points = [corners[0]]
    for a, b in zip(corners[:-1], corners[1:]):
        count = max(1, math.ceil(np.linalg.norm(b - a) / step))
        points += [a + (b - a) * k / count for k in range(1, count + 1)]
    q = scene.q_rest
    waypoints = []
    for point in points:
        placement = pin.SE3(start.rotation, point)
        grasp = solve_grasp(scene, placement, q, options=GraspOptions(restarts=0))
        assert grasp.ok, grasp.message
        q = grasp.q
        waypoints.append((placement, q))
    return GraspPath.from_waypoints(waypoints)


@pytest.fixture(scope="module")
def path(scene, default_scenario) -> GraspPath:
    """Up 8 cm, 10 cm away from the robot, down: two right-angle corners."""
    return polyline_path(
        scene, default_scenario.cube_start.se3(), [(0, 0, 0.08), (0.1, 0, 0), (0, 0, -0.08)]
    )


@pytest.fixture(scope="module")
def built(scene, path):
    return build_trajectory(scene, path)


# ---------------------------------------------------------------------------- Bezier


def test_bernstein_basis_is_a_partition_of_unity_and_matches_the_formula():
    s = np.linspace(0.0, 1.0, 11)
    basis = bernstein(7, s)
    assert basis.shape == (11, 8)
    np.testing.assert_allclose(basis.sum(axis=1), 1.0, atol=1e-14)
    assert (basis >= 0).all()
    np.testing.assert_allclose(basis[:, 2], math.comb(7, 2) * s**2 * (1 - s) ** 5, atol=1e-15)
    # High degree: no overflow, still a partition of unity.
    np.testing.assert_allclose(bernstein(200, s).sum(axis=1), 1.0, atol=1e-12)


def test_degree_one_bezier_is_a_line():
    line = Bezier(np.array([[0.0, 1.0], [2.0, -1.0]]), duration=4.0)
    t = np.array([0.0, 1.0, 2.0, 4.0])
    np.testing.assert_allclose(line(t), [[0, 1], [0.5, 0.5], [1, 0], [2, -1]], atol=1e-15)
    np.testing.assert_allclose(line.derivative()(t), [[0.5, -0.5]] * 4, atol=1e-15)
    np.testing.assert_allclose(line(10.0), [2.0, -1.0])  # clipped, scalar in -> (d,) out


def test_degree_two_bezier_is_a_parabola():
    # Control points 0, 0, 1 on [0, 2]: x(t) = (t / 2)^2.
    parabola = Bezier(np.array([[0.0], [0.0], [1.0]]), duration=2.0)
    t = np.linspace(0.0, 2.0, 9)
    np.testing.assert_allclose(parabola(t)[:, 0], (t / 2) ** 2, atol=1e-15)
    np.testing.assert_allclose(parabola.derivative(1)(t)[:, 0], t / 2, atol=1e-15)
    np.testing.assert_allclose(parabola.derivative(2)(t)[:, 0], 0.5, atol=1e-15)


def test_derivatives_match_finite_differences():
    rng = np.random.default_rng(3)
    curve = Bezier(rng.normal(size=(7, 3)), duration=1.7)
    t = np.linspace(0.05, 1.65, 17)
    step = 1e-5
    for order in (1, 2, 3):
        lower = curve.derivative(order - 1)
        numeric = (lower(t + step) - lower(t - step)) / (2 * step)
        np.testing.assert_allclose(curve.derivative(order)(t), numeric, rtol=1e-6, atol=1e-6)
        assert curve.derivative(order).degree == 6 - order


def test_derivative_beyond_the_degree_is_zero():
    curve = Bezier(np.array([[1.0, 2.0], [3.0, 5.0], [-1.0, 0.0]]))
    for order in (3, 4):
        zero = curve.derivative(order)
        assert zero.degree == 0
        np.testing.assert_array_equal(zero(np.linspace(0, 1, 5)), 0.0)


def test_degree_elevation_keeps_the_curve():
    rng = np.random.default_rng(4)
    curve = Bezier(rng.normal(size=(4, 2)), duration=0.8)
    t = np.linspace(0.0, 0.8, 13)
    np.testing.assert_allclose(curve.elevated(7)(t), curve(t), atol=1e-13)


def test_piecewise_bezier_is_its_segments_laid_end_to_end():
    first = Bezier(np.array([[0.0], [1.0], [1.0], [2.0]]), duration=1.0)
    second = Bezier(np.array([[2.0], [3.0], [1.0]]), duration=0.5)
    curve = PiecewiseBezier.from_segments([first, second])
    np.testing.assert_allclose(curve.breakpoints, [0.0, 1.0, 1.5])
    np.testing.assert_allclose(curve(np.array([0.25, 0.75])), first(np.array([0.25, 0.75])))
    np.testing.assert_allclose(curve(1.25), second(0.25))
    np.testing.assert_allclose(curve.derivative(2)(1.25), second.derivative(2)(0.25))


# ---------------------------------------------------------------------------- spline fit


def test_fit_spline_is_c2_and_starts_and_ends_at_rest():
    times = np.linspace(0.0, 2.0, 41)
    q = np.stack([np.sin(times), times**2], axis=1)
    curve = fit_spline(times, q, 12)
    for order in range(3):
        derivative = curve.derivative(order)
        inner = curve.breakpoints[1:-1]
        np.testing.assert_allclose(derivative(inner - 1e-12), derivative(inner + 1e-12), atol=1e-8)
    np.testing.assert_allclose(curve(0.0), q[0], atol=1e-14)
    np.testing.assert_allclose(curve(2.0), q[-1], atol=1e-14)
    for order in (1, 2):
        np.testing.assert_allclose(curve.derivative(order)(np.array([0.0, 2.0])), 0.0, atol=1e-12)


def test_a_spline_basis_gives_the_curve_s_values_for_any_control_points():
    rng = np.random.default_rng(3)
    times = np.sort(rng.uniform(0.0, 3.0, 50))
    fit = SplineFit(np.r_[0.0, times, 3.0], rng.normal(size=(52, 2)), 9)
    at = np.r_[0.0, rng.uniform(0.0, 3.0, 40), 3.0]
    basis = fit.basis(at)
    other = rng.normal(size=(12, 2))
    other[:3], other[-3:] = fit.q[0], fit.q[-1]  # the fixed ends, as in any fit
    for control in (fit.control_points(1e-3), other):
        np.testing.assert_allclose(basis(control), fit.bezier(control)(at), atol=1e-14)
        np.testing.assert_allclose(basis[::3](control), basis(control)[::3], atol=0)
    np.testing.assert_allclose(basis.rows.sum(axis=1), 1.0, atol=1e-15)


@pytest.mark.parametrize("smoothing", [1e-12, 1e-3, 1.0])
def test_a_spline_fit_is_the_least_squares_one(smoothing):
    """The normal equations, assembled from the basis's non-zeros, solve the stacked least
    squares problem written out densely: the samples, and the penalty's second differences
    of the control points, the three at either end fixed."""
    rng = np.random.default_rng(7)
    times = np.r_[0.0, np.sort(rng.uniform(0.0, 2.0, 60)), 2.0]
    q = rng.normal(size=(62, 3))
    segments = 160  # banded: more unknowns than three blocks of the solve
    fit = SplineFit(times, q, segments)
    size, span = segments + 3, 2.0 / segments
    design = np.zeros((len(times), size))
    basis = fit.basis(times)
    design[np.arange(len(times))[:, None], basis.columns] = basis.rows
    penalty = np.diff(np.eye(size), n=2, axis=0) * math.sqrt(smoothing / span**3)
    stacked = np.vstack([design / math.sqrt(len(times)), penalty])
    target = np.vstack([q / math.sqrt(len(times)), np.zeros((size - 2, 3))])
    control = fit.control_points(smoothing)
    free = np.arange(3, segments)
    target -= stacked[:, np.r_[0:3, segments:size]] @ control[np.r_[0:3, segments:size]]
    expected = np.linalg.lstsq(stacked[:, free], target, rcond=None)[0]
    np.testing.assert_allclose(control[free], expected, atol=1e-9)
    np.testing.assert_allclose(control[:3], np.broadcast_to(q[0], (3, 3)), atol=0)


@pytest.mark.parametrize("n", [20, 50, 60, 97, 100, 145, 146, 244])
def test_the_banded_solve_is_the_dense_one(n):
    """Block elimination, blocks of 48: a last block of 1 or 2 rows (50, 97, 145, 146) is
    merged, and one block left (50) is solved densely."""
    rng = np.random.default_rng(n)
    lower = np.tril(np.triu(rng.uniform(-1.0, 1.0, (n, n)), -3))
    matrix = lower @ lower.T + np.eye(n)  # positive definite, half-bandwidth 6
    rhs = rng.normal(size=(n, 5))
    np.testing.assert_allclose(solve_banded(matrix, rhs, 6), np.linalg.solve(matrix, rhs))
    np.testing.assert_allclose(
        solve_banded(matrix, rhs[:, 0], 6), np.linalg.solve(matrix, rhs[:, 0])
    )


def test_segment_demand_is_the_exact_peak():
    rng = np.random.default_rng(5)
    curve = fit_spline(np.linspace(0, 1, 30), rng.normal(size=(30, 2)), 8)
    velocity, acceleration = np.array([1.0, 0.5]), np.array([2.0, 3.0])
    peak_velocity, peak_acceleration = segment_demand(curve, velocity, acceleration)
    t = np.linspace(0, 1, 200001)
    sampled_velocity = (np.abs(curve.derivative(1)(t)) / velocity).max()
    sampled_acceleration = (np.abs(curve.derivative(2)(t)) / acceleration).max()
    assert sampled_velocity <= peak_velocity.max() <= sampled_velocity * (1 + 1e-6)
    assert sampled_acceleration <= peak_acceleration.max() <= sampled_acceleration * (1 + 1e-9)


# ---------------------------------------------------------------------------- built trajectory


def test_trajectory_of_a_path_is_verified_within_limits_and_close_to_the_grasp(scene, path, built):
    assert built.ok, built.message
    assert built.max_velocity_ratio <= 1.0 + 1e-9
    assert built.max_acceleration_ratio <= 1.0 + 1e-9
    # As fast as the limits allow: one of them is reached.
    assert max(built.max_velocity_ratio, built.max_acceleration_ratio) > 0.99
    assert built.max_hand_deviation_m < 0.005
    assert built.duration_s <= built.uniform_duration_s


def test_trajectory_ends_at_the_path_ends_at_rest(path, built):
    trajectory = built.trajectory
    q, dq, ddq = trajectory.evaluate(np.array([0.0, trajectory.duration]))
    np.testing.assert_allclose(q, path.q[[0, -1]], atol=1e-12)
    np.testing.assert_allclose(dq, 0.0, atol=1e-12)
    np.testing.assert_allclose(ddq, 0.0, atol=1e-12)
    cube = trajectory.cube_placements(np.array([0.0, trajectory.duration]))
    np.testing.assert_allclose(cube[0], pin.SE3ToXYZQUAT(path.placements[0]), atol=1e-12)
    np.testing.assert_allclose(cube[1], pin.SE3ToXYZQUAT(path.placements[-1]), atol=1e-12)


def test_hands_follow_the_cube_independently_measured(scene, built):
    trajectory = built.trajectory
    times = np.linspace(0.0, trajectory.duration, 401)
    q = trajectory.evaluate(times)[0]
    worst = 0.0
    for configuration, pose in zip(q, trajectory.cube_placements(times)):
        hands = scene.hand_placements(configuration)
        hooks = scene.hook_placements(pin.XYZQUATToSE3(pose))
        for hand, hook in zip(hands, hooks):
            worst = max(worst, float(np.linalg.norm(hand.translation - hook.translation)))
    assert worst < 0.005
    assert worst == pytest.approx(built.max_hand_deviation_m, abs=5e-4)


def test_evaluate_scalar_and_batch_agree_and_clip(built):
    trajectory = built.trajectory
    times = np.array([-1.0, 0.3, 1.1, trajectory.duration + 2.0])
    batch = trajectory.evaluate(times)
    for k, t in enumerate(times):
        single = trajectory.evaluate(float(t))
        for part_batch, part_single in zip(batch, single):
            assert part_single.shape == (trajectory.nq,)
            np.testing.assert_allclose(part_batch[k], part_single, atol=1e-12)
    np.testing.assert_allclose(batch[0][0], trajectory.evaluate(0.0)[0])
    np.testing.assert_allclose(batch[0][-1], trajectory.evaluate(trajectory.duration)[0])


def test_velocity_and_acceleration_are_the_derivatives_of_position(built):
    trajectory = built.trajectory
    t = np.linspace(0.1, trajectory.duration - 0.1, 23)
    step = 1e-6
    q_plus, dq_plus, _ = trajectory.evaluate(t + step)
    q_minus, dq_minus, _ = trajectory.evaluate(t - step)
    _, dq, ddq = trajectory.evaluate(t)
    np.testing.assert_allclose(dq, (q_plus - q_minus) / (2 * step), atol=1e-6)
    np.testing.assert_allclose(ddq, (dq_plus - dq_minus) / (2 * step), atol=1e-4)


def test_slower_options_give_a_slower_trajectory(scene, path, built):
    slow = build_trajectory(scene, path, TrajectoryOptions(velocity_scale=0.3))
    assert slow.ok, slow.message
    assert slow.max_velocity_ratio <= 1.0 + 1e-9
    assert slow.duration_s > built.duration_s
    # And the peak velocity respects the scaled limit, checked here directly.
    times = np.linspace(0, slow.duration_s, 2001)
    assert np.abs(slow.trajectory.evaluate(times)[1]).max() <= 0.3 * (1 + 1e-6)


def test_uniform_time_scaling_alone_is_verified_too(scene, path, built):
    uniform = build_trajectory(scene, path, TrajectoryOptions(profiled_timing=False))
    assert uniform.ok, uniform.message
    assert uniform.duration_s == pytest.approx(uniform.uniform_duration_s)
    assert uniform.duration_s >= built.duration_s


def test_a_path_of_one_waypoint_is_refused(scene, path):
    result = build_trajectory(scene, GraspPath(path.placements[:1], path.q[:1]))
    assert not result.ok
    assert result.reason == "bad_path"
    assert result.trajectory is None


# ---------------------------------------------------------------------------- verify


def test_verify_rejects_a_trajectory_above_the_velocity_limit(scene, path, built):
    fast = built.trajectory.time_scaled(0.5)
    verdict = verify_trajectory(scene, fast, path)
    assert not verdict.ok
    assert verdict.reason in ("velocity", "acceleration")
    assert verdict.max_velocity_ratio > 1.0 or verdict.max_acceleration_ratio > 1.0
    # With only the velocity limit tightened, it is the velocity that fails.
    verdict = verify_trajectory(
        scene, built.trajectory, path, TrajectoryOptions(velocity_scale=0.5)
    )
    assert not verdict.ok
    assert verdict.reason == "velocity"
    assert verdict.max_velocity_ratio > 1.0


def test_verify_rejects_a_trajectory_above_the_acceleration_limit_alone(scene, path, built):
    """The same trajectory against acceleration limits drawn 1 % inside its own peak
    acceleration, the velocity limits as built (it runs below them): the acceleration
    check, exactly, refuses it."""
    assert built.max_velocity_ratio < 0.99
    tight = TrajectoryOptions(acceleration_scale=built.max_acceleration_ratio / 1.01)
    verdict = verify_trajectory(scene, built.trajectory, path, tight)
    assert not verdict.ok
    assert verdict.reason == "acceleration"
    assert verdict.max_acceleration_ratio == pytest.approx(1.01, rel=1e-9)
    assert verdict.max_velocity_ratio == pytest.approx(built.max_velocity_ratio, rel=1e-9)


def test_verify_rejects_a_trajectory_that_leaves_the_grasp(scene, path, built):
    # The straight joint-space line between the path's ends, with the path's cube motion,
    # at a pace within the limits: right ends, right limits, hands off the hooks between.
    straight = joint_motion(scene, path.q[0], path.q[-1])
    cube = CubeMotion(np.linspace(0.0, straight.duration, len(path)), path.placements)
    verdict = verify_trajectory(scene, Trajectory(straight.positions, cube), path)
    assert not verdict.ok
    assert verdict.reason == "off_grasp"
    assert verdict.max_hand_deviation_m > 0.005


def test_verify_rejects_a_trajectory_that_does_not_end_at_the_path(scene, path, built):
    reversed_path = GraspPath(path.placements[::-1], path.q[::-1])
    verdict = verify_trajectory(scene, built.trajectory, reversed_path)
    assert not verdict.ok
    assert verdict.reason == "endpoints"


def test_verify_rejects_joints_that_end_off_the_path_while_the_cube_ends_on_it(scene, path, built):
    """A planted defect: the path's last configuration moved 0.1 mrad on one joint, its
    placements kept, so the trajectory's cube still starts and ends where the path's does
    and only its joints end elsewhere (every later check passes: 0.1 mrad moves the hands
    by far less than the grasp's tolerance)."""
    q = path.q.copy()
    q[-1, 3] += 1e-4
    verdict = verify_trajectory(scene, built.trajectory, GraspPath(path.placements, q))
    assert not verdict.ok
    assert verdict.reason == "endpoints"
    assert "from the path's ends" in verdict.message


def test_verify_rejects_a_cube_that_ends_off_the_path_while_the_joints_end_on_it(
    scene, path, built
):
    """A planted defect: the path's last placement moved 0.1 mm, its configurations kept,
    so the trajectory's joints start and end where the path's do and only its cube ends
    elsewhere (0.1 mm is within the path and grasp tolerances of the later checks)."""
    last = path.placements[-1]
    moved = pin.SE3(last.rotation, last.translation + np.array([1e-4, 0.0, 0.0]))
    shifted = GraspPath((*path.placements[:-1], moved), path.q)
    verdict = verify_trajectory(scene, built.trajectory, shifted)
    assert not verdict.ok
    assert verdict.reason == "endpoints"
    assert "the cube does not start and end" in verdict.message


# ---------------------------------------------------------------------------- joint motion


def test_joint_motion_ends_at_rest_within_limits(scene):
    options = TrajectoryOptions()
    q_to = scene.q_rest.copy()
    q_to[3] += 0.6
    q_to[10] -= 0.2
    motion = joint_motion(scene, scene.q_rest, q_to, options)
    assert motion.cube is None and motion.cube_placements(0.0) is None
    q, dq, ddq = motion.evaluate(np.array([0.0, motion.duration]))
    np.testing.assert_allclose(q, [scene.q_rest, q_to], atol=1e-12)
    np.testing.assert_allclose(dq, 0.0, atol=1e-12)
    np.testing.assert_allclose(ddq, 0.0, atol=1e-12)
    times = np.linspace(0.0, motion.duration, 20001)
    _, dq, ddq = motion.evaluate(times)
    velocity_ratio = np.abs(dq).max() / scene.model.velocityLimit[3]
    acceleration_ratio = np.abs(ddq).max() / scene.acceleration_limit[3]
    # The closed-form duration is the shortest: one limit is met exactly, none exceeded.
    assert max(velocity_ratio, acceleration_ratio) == pytest.approx(1.0, abs=1e-6)
    assert velocity_ratio <= 1 + 1e-9 and acceleration_ratio <= 1 + 1e-9


def test_joint_motion_through_via_points_stops_at_each(scene):
    a = scene.q_rest
    b = a + 0.1
    c = a - 0.05
    motion = joint_motion(scene, a, c, via=[b])
    assert len(motion.positions.segments) == 2
    middle = motion.positions.breakpoints[1]
    q, dq, ddq = motion.evaluate(middle)
    np.testing.assert_allclose(q, b, atol=1e-12)
    np.testing.assert_allclose(dq, 0.0, atol=1e-12)
    np.testing.assert_allclose(ddq, 0.0, atol=1e-12)


def test_joint_motion_that_does_not_move_holds_still(scene):
    motion = joint_motion(scene, scene.q_rest, scene.q_rest)
    assert motion.duration > 0
    q, dq, _ = motion.evaluate(np.linspace(0, motion.duration, 5))
    np.testing.assert_allclose(q, np.tile(scene.q_rest, (5, 1)))
    np.testing.assert_allclose(dq, 0.0)


def test_a_fit_that_cuts_the_corners_gives_way_to_the_verified_waypoints(scene, path):
    """Four spans cannot follow two right-angle corners: every fit, refined or not, leaves
    the grasp there. The last resort stops at each of the path's (verified) waypoints,
    and that passes the same check."""
    coarse = TrajectoryOptions(max_segments=4)
    result = build_trajectory(scene, path, coarse)
    assert result.ok, result.message
    assert "stopping at each waypoint" in result.message
    assert verify_trajectory(scene, result.trajectory, path, coarse).ok
    q = result.trajectory.evaluate(np.array([0.0, result.trajectory.duration]))[0]
    assert np.abs(q - path.q[[0, -1]]).max() < 1e-9
    assert result.fit == "through_waypoints"


def test_a_fit_that_cuts_the_corners_is_refitted_closer_without_the_waypoints(scene, path, built):
    """Aiming at 2 cm, the first fit rounds the corners so wide that a hand leaves its hook
    by ~2 cm (off_grasp), and the first refit (a third of that) by ~6 mm; the second
    refit (a ninth) follows the grasp and is verified: the builder keeps it, not the
    curve stopping at each waypoint (which it would only take if every refit failed)."""
    loose = TrajectoryOptions(target_deviation=0.02)
    result = build_trajectory(scene, path, loose)
    assert result.ok, result.message
    assert result.fit == "refitted 2"
    assert result.figures()["fit"] == "refitted 2"
    assert "stopping at each waypoint" not in result.message
    assert verify_trajectory(scene, result.trajectory, path, loose).ok
    assert result.max_hand_deviation_m < loose.target_deviation / 3
    assert built.fit == "fitted"  # the defaults' first fit needs no refit


def test_through_waypoints_is_the_path_itself(scene, path):
    motion = through_waypoints(scene, path, TrajectoryOptions())
    assert verify_trajectory(scene, motion, path).ok
    breaks = motion.positions.breakpoints
    q = motion.evaluate(breaks)[0]
    assert np.abs(q - path.q).max() < 1e-12  # at rest at each waypoint, on it


def test_verify_rejects_a_trajectory_past_a_joint_limit(scene, path, built):
    """The same trajectory against limits drawn just inside its own range (a planted
    defect): joint_limits, naming the joint."""
    q = built.trajectory.evaluate(np.linspace(0.0, built.trajectory.duration, 200))[0]
    joint = int(np.argmax(q.max(axis=0) - q.min(axis=0)))
    narrowed = copy.copy(scene)
    narrowed.upper = scene.upper.copy()
    narrowed.upper[joint] = q[:, joint].max() - 0.01
    verdict = verify_trajectory(narrowed, built.trajectory, path)
    assert not verdict.ok and verdict.reason == "joint_limits"
    assert scene.joint_names[joint] in verdict.message


def test_verify_rejects_a_trajectory_off_the_path(scene, path, built):
    """The trajectory of the path's corners checked against the straight path between the
    same ends: the cube leaves that path's polyline."""
    straight = polyline_path(scene, path.placements[0], [(0.1, 0, 0)])
    moved = GraspPath(
        (path.placements[0], straight.placements[-1]), np.array([path.q[0], path.q[-1]])
    )
    verdict = verify_trajectory(scene, built.trajectory, moved)
    assert not verdict.ok and verdict.reason == "off_path"


def test_verify_rejects_a_trajectory_into_an_obstacle(default_scenario, assets_dir, path, built):
    """A post planted where the cube passes, halfway along (a defect the path never had)."""
    middle = path.placements[len(path) // 2].translation
    post = Obstacle("post", (0.03, 0.03, 0.03), Placement(tuple(middle)))
    blocked = Scene(default_scenario.replace(obstacles=(post,)), assets_dir)
    verdict = verify_trajectory(blocked, built.trajectory, path)
    assert not verdict.ok and verdict.reason == "collision"
    assert "post" in verdict.message


# ---------------------------------------------------------------------------- vectorised parts


def test_cube_motion_is_pinocchios_interpolation_all_at_once():
    rng = np.random.default_rng(3)
    placements = [pin.SE3.Random() for _ in range(5)]
    # a turn below the series' threshold, and a pure translation
    placements.append(placements[-1] * pin.exp6(np.array([0.01, 0.0, 0.0, 0.0, 0.0, 1e-6])))
    placements.append(placements[-1] * pin.exp6(np.array([0.01, 0.02, 0.0, 0.0, 0.0, 0.0])))
    motion = CubeMotion(np.cumsum(rng.uniform(0.1, 1.0, len(placements))), tuple(placements))
    times = np.linspace(motion.times[0] - 0.5, motion.times[-1] + 0.5, 2001)
    clipped = np.clip(times, motion.times[0], motion.times[-1])
    index = np.minimum(np.searchsorted(motion.times, clipped, side="right") - 1, 5)
    alpha = (clipped - motion.times[index]) / np.diff(motion.times)[index]
    expected = [
        pin.SE3ToXYZQUAT(
            placements[i] * pin.exp6(a * pin.log6(placements[i].actInv(placements[i + 1])).vector)
        )
        for i, a in zip(index, alpha)
    ]
    assert np.allclose(motion.xyzquat(times), expected, atol=1e-12, rtol=0)
    assert np.allclose(motion.xyzquat(float(times[7])), expected[7], atol=1e-12, rtol=0)
    for placement, row in zip(motion.placements_at(times[::50]), expected[::50]):
        assert np.allclose(pin.SE3ToXYZQUAT(placement), row, atol=1e-12, rtol=0)


def test_quaternions_of_rotations_have_pinocchios_signs():
    rotations = [pin.SE3.Random().rotation for _ in range(500)]
    rotations += [pin.exp3(np.array(v)) for v in ([math.pi, 0, 0], [0, 3.1, 0.1], [0, 0, 0])]
    expected = [pin.SE3ToXYZQUAT(pin.SE3(r, np.zeros(3)))[3:] for r in rotations]
    assert np.allclose(quaternions_of(np.array(rotations)), expected, atol=1e-15, rtol=0)


def _plain_passes(ceiling, acceleration, turn, slope, step) -> np.ndarray:
    """`profiled_times`' passes as first written: one point at a time, in NumPy."""

    def rise(k, x):
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.maximum(acceleration - turn[k] * x, 0.0)
            return 2.0 * step * float(np.min(room / slope[k]))

    x = ceiling.copy()
    for k in range(len(x) - 1):
        x[k + 1] = min(x[k + 1], x[k] + rise(k, x[k]))
    for k in range(len(x) - 1, 0, -1):
        x[k - 1] = min(x[k - 1], x[k] + rise(k, x[k]))
    return x


def test_phase_plane_passes_are_the_point_by_point_passes():
    """The passes computed where they bind only are the plain loops' numbers, exactly
    (joints standing still included: their 0 / 0 bounds nothing)."""
    from workbench.trajectory_timing import _phase_plane_passes

    rng = np.random.default_rng(11)
    for trial in range(30):
        n, joints = int(rng.integers(2, 300)), 4
        acceleration = rng.uniform(0.5, 3.0, joints)
        slope = np.abs(rng.normal(size=(n, joints))) * rng.uniform(0, 2, joints)
        turn = np.abs(rng.normal(size=(n, joints))) * rng.uniform(0, 5, joints)
        slope[:, trial % joints] = 0.0
        if trial % 3 == 0:
            turn[:, trial % joints] = 0.0
        ceiling = rng.uniform(0.0, 2.0, n)
        ceiling[[0, -1]] = 0.0
        arguments = (ceiling, acceleration, turn, slope, 1.0 / n)
        assert np.array_equal(_phase_plane_passes(*arguments), _plain_passes(*arguments)), trial
