"""The timed task: every phase from rest to rest within the limits, the grip changing only
while the robot stands still, and planted defects caught by the verifier."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from workbench.curves import fit_spline
from workbench.task import HELD_PHASES, PHASES, plan_task
from workbench.task_trajectory import (
    TaskTrajectory,
    build_task_trajectory,
    dense_motion,
    verify_task_trajectory,
)
from workbench.trajectory import TrajectoryOptions


@pytest.fixture(scope="module")
def plan(scene, default_scenario):
    planned = plan_task(
        scene, default_scenario.cube_start, default_scenario.cube_goal, rng=np.random.default_rng(0)
    )
    assert planned.ok, planned.message
    return planned


@pytest.fixture(scope="module")
def built(scene, plan):
    result = build_task_trajectory(scene, plan)
    assert result.ok, result.message
    return result


def test_every_phase_is_timed_in_order(built, plan):
    trajectory = built.trajectory
    times = trajectory.phase_times()
    assert list(times) == list(PHASES)
    starts = [start for start, _ in times.values()]
    assert starts == sorted(starts) and starts[0] == 0.0
    assert times["retreat"][1] == pytest.approx(trajectory.duration)
    assert sum(built.phase_durations.values()) == pytest.approx(trajectory.duration)
    # It starts and ends at the rest posture, at rest.
    q, dq, ddq = trajectory.evaluate(np.array([0.0, trajectory.duration]))
    np.testing.assert_allclose(q[0], plan.phases[0].path.q[0], atol=1e-9)
    np.testing.assert_allclose(q[1], plan.phases[-1].path.q[-1], atol=1e-9)
    assert np.abs(dq).max() < 1e-8 and np.abs(ddq).max() < 1e-8


def test_the_grip_changes_only_while_standing_still(built):
    trajectory = built.trajectory
    t = np.arange(0.0, trajectory.duration, 1e-3)
    reference = trajectory.sample(t)
    held = np.isin(reference.phase, [PHASES.index(p) for p in HELD_PHASES])
    assert np.all(reference.grip[held] == 1.0)
    free = np.isin(reference.phase, [PHASES.index("approach"), PHASES.index("retreat")])
    assert np.all(reference.grip[free] == 0.0)
    ramping = (reference.grip > 0.0) & (reference.grip < 1.0)
    assert ramping.sum() > 400  # two ramps of 0.3 s
    assert np.abs(reference.dq[ramping]).max() < 1e-12


def test_the_cube_follows_the_plan(built, plan):
    trajectory = built.trajectory
    start, end = trajectory.phase_times()["carry"]
    cube = trajectory.cube_placements(np.array([0.0, start, end, trajectory.duration]))
    carry = plan.phase("carry").path
    np.testing.assert_allclose(cube[0, :3], plan.phases[0].path.placements[0].translation)
    np.testing.assert_allclose(cube[1, :3], carry.placements[0].translation, atol=1e-9)
    np.testing.assert_allclose(cube[2, :3], carry.placements[-1].translation, atol=1e-9)
    np.testing.assert_allclose(cube[3, :3], plan.phases[-1].path.placements[0].translation)


def test_verify_rejects_a_grip_change_while_moving(scene, built, plan):
    segments = list(built.trajectory.segments)
    index = next(i for i, s in enumerate(segments) if s.phase == "approach")
    segments[index] = dataclasses.replace(segments[index], grip=(0.0, 1.0))
    verdict = verify_task_trajectory(scene, TaskTrajectory(tuple(segments)), plan)
    assert not verdict.ok and verdict.reason == "grip"


def test_verify_rejects_segments_out_of_order(scene, built, plan):
    segments = list(built.trajectory.segments)
    segments[0], segments[1] = segments[1], segments[0]
    verdict = verify_task_trajectory(scene, TaskTrajectory(tuple(segments)), plan)
    assert not verdict.ok and verdict.reason in ("phases", "discontinuous")


def test_verify_rejects_a_free_motion_above_the_limits(scene, built, plan):
    segments = list(built.trajectory.segments)
    index = next(i for i, s in enumerate(segments) if s.phase == "retreat")
    fast = segments[index].trajectory.time_scaled(0.5)
    segments[index] = dataclasses.replace(segments[index], trajectory=fast)
    verdict = verify_task_trajectory(scene, TaskTrajectory(tuple(segments)), plan)
    assert not verdict.ok and verdict.reason in ("velocity", "acceleration")


def test_slower_limits_give_a_slower_task(scene, built, plan):
    slower = build_task_trajectory(scene, plan, TrajectoryOptions(velocity_scale=0.5))
    assert slower.ok, slower.message
    assert slower.duration_s > built.duration_s


def test_a_close_from_a_grasp_on_a_joint_limit_stays_within_the_limits(scene):
    """The hands' samples run a joint onto its limit and along it (a grasp often sits
    exactly there): the unclamped fit overshoots the corner, the close's does not."""
    joint = scene.joint_names.index("RARM_JOINT5")
    high = scene.upper[joint]
    samples = np.tile(scene.q_rest, (21, 1))
    samples[:, joint] = np.minimum(high - 0.3 + np.arange(21) * 0.06, high)
    times = np.linspace(0.0, 1.0, 200)
    unclamped = fit_spline(np.arange(21) / 20, samples, 20)(times)
    assert unclamped[:, joint].max() > high + 1e-4  # what the close used to do
    motion = dense_motion(scene, samples, TrajectoryOptions())
    q = motion.evaluate(np.linspace(0.0, motion.duration, 500))[0]
    assert q[:, joint].max() <= high + 1e-12
    assert np.all(q >= scene.lower - 1e-12) and np.all(q <= scene.upper + 1e-12)
    assert np.abs(q[-1] - samples[-1]).max() < 1e-12


def test_verify_reuses_only_the_verdicts_of_the_same_trajectories(scene, built, plan):
    """The build passes its own held verdicts on (not sampled again); a verdict is tied to
    its trajectory object, so a changed phase is checked in full."""
    verdict = verify_task_trajectory(scene, built.trajectory, plan)
    assert verdict.ok and verdict.max_hand_deviation_m == built.max_hand_deviation_m
    segments = list(built.trajectory.segments)
    index = next(i for i, s in enumerate(segments) if s.phase == "carry")
    carry = segments[index].trajectory
    passed = {carry: dataclasses.replace(verdict, message="reused")}
    # The same objects: the given verdict stands for the carry.
    assert verify_task_trajectory(scene, built.trajectory, plan, checked=passed).ok
    # A carry that runs too fast is another object: checked again, and refused.
    fast = carry.time_scaled(0.5)
    segments[index] = dataclasses.replace(segments[index], trajectory=fast)
    refused = verify_task_trajectory(scene, TaskTrajectory(tuple(segments)), plan, checked=passed)
    assert not refused.ok and refused.reason in ("velocity", "acceleration")
