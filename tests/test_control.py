"""The torque law, its hold of the rest posture, a whole carry in pybullet, and its verdict."""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
import pinocchio as pin
import pytest

from workbench.control import (
    CARRY,
    ControlLaw,
    ControlOptions,
    simulate_task,
    verify_delivery,
)
from workbench.events import Progress, SimSteps
from workbench.scenario import Placement
from workbench.scene import Scene
from workbench.sim import SimWorld
from workbench.task import HELD_PHASES, PHASES, plan_task
from workbench.task_trajectory import TaskSegment, TaskTrajectory, build_task_trajectory, hold


class Hold:
    """A reference that stays at q."""

    def __init__(self, q, duration=1.0):
        self.q, self.duration = np.asarray(q, dtype=float), duration

    def evaluate(self, t):
        t = np.atleast_1d(t)
        zero = np.zeros((len(t), len(self.q)))
        return np.tile(self.q, (len(t), 1)), zero, zero.copy()


GOAL_SHIFT = np.array([0.1, 0.0, 0.0])
"""The test task's goal: 10 cm from the default start, away from the wall."""


@pytest.fixture(scope="module")
def carry_scene(default_scenario, assets_dir) -> Scene:
    start = np.array(default_scenario.cube_start.xyz)
    goal = Placement(tuple(start + GOAL_SHIFT), default_scenario.cube_start.yaw)
    return Scene(default_scenario.replace(cube_goal=goal), assets_dir)


@pytest.fixture(scope="module")
def carry(carry_scene):
    """The timed task (plan and trajectory, both verified) of the carry scene."""
    scenario = carry_scene.scenario
    plan = plan_task(
        carry_scene, scenario.cube_start, scenario.cube_goal, rng=np.random.default_rng(0)
    )
    assert plan.ok, plan.message
    built = build_task_trajectory(carry_scene, plan)
    assert built.ok, built.message
    return built.trajectory


@pytest.fixture(scope="module")
def carried(carry_scene, carry):
    """One whole task in pybullet, with its events."""
    events = []
    result = simulate_task(
        carry_scene, lambda: SimWorld.for_scene(carry_scene), carry, on_event=events.append
    )
    return result, events


# ---------------------------------------------------------------------------- the law


def test_holds_the_rest_posture_within_a_milliradian(scene):
    law = ControlLaw(scene)
    reference = Hold(scene.q_rest)
    q_ref, dq_ref, ddq_ref = (v[0] for v in reference.evaluate(0.0))
    worst = 0.0
    with SimWorld.for_scene(scene) as sim:
        sim.reset(scene.q_rest)
        for _ in range(2000):  # 2 s
            q, dq = sim.state()
            sim.step(law.torque(q, dq, q_ref, dq_ref, ddq_ref, 0.0))
            worst = max(worst, float(np.max(np.abs(q - scene.q_rest))))
    assert worst < 1e-3


def test_pd_pulls_back_toward_the_reference(scene):
    """Started 0.05 rad off on every joint, the arms converge (critically damped: no
    overshoot beyond a few percent) within half a second."""
    law = ControlLaw(scene)
    zero = np.zeros(scene.model.nv)
    with SimWorld.for_scene(scene) as sim:
        sim.reset(scene.q_rest + 0.05)
        for _ in range(500):
            q, dq = sim.state()
            sim.step(law.torque(q, dq, scene.q_rest, zero, zero, 0.0))
        q, _ = sim.state()
    assert np.max(np.abs(q - scene.q_rest)) < 0.05 * 0.01


def test_torque_matches_a_hand_computation(scene):
    options = ControlOptions(kp=300.0, kd=30.0, squeeze_force=12.0)
    law = ControlLaw(scene, options)
    model, data = scene.model, scene.model.createData()
    rng = np.random.default_rng(7)
    q = scene.q_rest + rng.normal(0, 0.05, model.nq)
    dq, q_ref = rng.normal(0, 0.3, model.nv), scene.q_rest
    dq_ref, ddq_ref = rng.normal(0, 0.2, model.nv), rng.normal(0, 0.5, model.nv)
    force = 6.0  # half the nominal force: the weight feedforward is halved too

    mass = pin.crba(model, data, q)
    mass = np.triu(mass) + np.triu(mass, 1).T
    bias = pin.nonLinearEffects(model, data, q, dq)
    acceleration = ddq_ref + 300.0 * (q_ref - q) + 30.0 * (dq_ref - dq)
    pin.computeJointJacobians(model, data, q)
    pin.framesForwardKinematics(model, data, q)
    left = data.oMf[scene.left_hand_id].translation
    right = data.oMf[scene.right_hand_id].translation
    u = (right - left) / np.linalg.norm(right - left)
    lift = np.array([0.0, 0.0, scene.scenario.cube.mass * 9.81 / 2 * 0.5])  # the box's weight
    world = pin.LOCAL_WORLD_ALIGNED
    jacobian_left = pin.getFrameJacobian(model, data, scene.left_hand_id, world)[:3]
    jacobian_right = pin.getFrameJacobian(model, data, scene.right_hand_id, world)[:3]
    expected = (
        mass @ acceleration
        + bias
        + jacobian_left.T @ (force * u + lift)
        + jacobian_right.T @ (-force * u + lift)
    )
    assert np.allclose(law.torque(q, dq, q_ref, dq_ref, ddq_ref, force), expected, atol=1e-9)


def test_min_stiffness_raises_only_the_light_joints_gains(scene):
    """A joint whose inertia times kp is below the floor gets the floor's stiffness (and the
    same damping ratio); the others keep kp and kd."""
    model = scene.model
    inertia = np.diag(pin.crba(model, model.createData(), scene.pin_q(scene.q_rest)))
    floor = float(np.median(inertia)) * 400.0
    law = ControlLaw(scene, ControlOptions(kp=400.0, kd=40.0, min_stiffness=floor))
    light = inertia * 400.0 < floor
    assert light.any() and (~light).any()
    np.testing.assert_allclose(law.kp[light] * inertia[light], floor)
    np.testing.assert_allclose(law.kd[light], 2.0 * np.sqrt(law.kp[light]))
    assert np.all(law.kp[~light] == 400.0) and np.all(law.kd[~light] == 40.0)
    assert np.all(ControlLaw(scene).kp == ControlOptions().kp)


def test_squeeze_pushes_the_hands_toward_each_other(scene):
    """With the robot held still, the squeeze torques do work that closes the hands: the
    hands' velocities they cause (through M^-1) point toward each other."""
    law = ControlLaw(scene, ControlOptions(weight_feedforward=False))
    model, data = scene.model, scene.model.createData()
    q, zero = scene.q_rest, np.zeros(model.nv)
    squeeze = law.torque(q, zero, q, zero, zero, 10.0) - law.torque(q, zero, q, zero, zero, 0.0)
    acceleration = pin.aba(model, data, q, zero, squeeze) - pin.aba(model, data, q, zero, zero)
    pin.computeJointJacobians(model, data, q)
    world = pin.LOCAL_WORLD_ALIGNED
    left, right = scene.hand_placements(q)
    u = right.translation - left.translation
    moving_left = pin.getFrameJacobian(model, data, scene.left_hand_id, world)[:3] @ acceleration
    moving_right = pin.getFrameJacobian(model, data, scene.right_hand_id, world)[:3] @ acceleration
    assert moving_left @ u > 0 and moving_right @ u < 0


def test_torques_are_clipped_to_the_effort_limits(scene):
    law = ControlLaw(scene)
    zero = np.zeros(scene.model.nv)
    tau = law.torque(scene.q_rest, zero, scene.q_rest + 2.0, zero, zero, 0.0)
    assert np.all(np.abs(tau) <= scene.model.effortLimit + 1e-12)
    assert np.any(np.isclose(np.abs(tau), scene.model.effortLimit))


# ---------------------------------------------------------------------------- a whole task


def test_carry_delivers_the_cube(carried):
    result, _ = carried
    assert result.ok, result.message
    assert result.reason == "ok"
    metrics = result.metrics
    assert metrics.final_position_error_m < 0.02
    assert metrics.final_yaw_error_rad < 0.1
    assert metrics.lifted_m > 0.02  # the task lifts it 3 cm before carrying
    assert metrics.max_slip_m < 0.005
    assert metrics.obstacle_contacts == 0
    assert metrics.tracking_rms_rad < 0.002
    assert metrics.tracking_max_rad < 0.01
    assert metrics.duration_s == pytest.approx(len(result.steps) * 1e-3)


def test_the_squeezed_cube_moves_with_the_hands(carried):
    """The contacts are solved exactly at every step (`SimOptions.exact_contacts`): the cube
    stays within 30 um of where the hands took it. The 50 sweeps of sequential impulses,
    which never converge on a squeeze, let it slip 56 um on this carry."""
    assert carried[0].metrics.max_slip_m < 3e-5


def test_carry_goes_through_every_phase_in_order(carried):
    steps = carried[0].steps
    assert list(np.unique(steps.phase)) == list(range(len(PHASES)))
    assert np.all(np.diff(steps.phase) >= 0)
    assert np.allclose(np.diff(steps.t), 1e-3)
    carrying = steps.phase == CARRY
    held = np.isin(steps.phase, [PHASES.index(name) for name in HELD_PHASES])
    free = np.isin(steps.phase, [PHASES.index("approach"), PHASES.index("retreat")])
    assert np.all(steps.force[held] == pytest.approx(ControlOptions().squeeze_force))
    assert np.all(steps.force[free] == 0.0)
    # Both hands touch the cube while holding it, none while moving free, and nothing
    # touches an obstacle.
    assert np.all(steps.contacts[held, 2] == 2)
    assert np.all(steps.contacts[free, 2] == 0)
    assert np.all(steps.contacts[:, 0] == 0)
    # The hands stay on the simulated cube's hooks while carrying (a few mm: the squeeze).
    assert np.max(steps.hand_errors[carrying][:, [0, 2]]) < 0.01
    assert np.max(steps.hand_errors[carrying][:, [1, 3]]) < 0.02
    # The run ends at the rest posture, the cube left on the table.
    assert np.max(np.abs(steps.q[-1] - steps.q_ref[-1])) < 1e-3


def test_carry_events_are_the_run(carried):
    result, events = carried
    batches = [e for e in events if isinstance(e, SimSteps)]
    progress = [e for e in events if isinstance(e, Progress)]
    assert len(batches) == len(progress) > 10
    whole = SimSteps.concatenate(batches)
    for name in SimSteps.__dataclass_fields__:
        assert np.array_equal(getattr(whole, name), getattr(result.steps, name)), name
    fractions = [p.fraction for p in progress]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    assert progress[-1].message == "retreat"


def test_cancel_stops_the_run(carry_scene, carry):
    cancel = threading.Event()

    def sink(event):
        if isinstance(event, SimSteps):
            cancel.set()

    options = ControlOptions(batch_steps=50)
    result = simulate_task(
        carry_scene,
        lambda: SimWorld.for_scene(carry_scene),
        carry,
        options,
        on_event=sink,
        cancel=cancel,
    )
    assert not result.ok and result.reason == "cancelled"
    assert len(result.steps) == 50


# ---------------------------------------------------------------------------- the verdict


def _changed(steps: SimSteps, **arrays) -> SimSteps:
    return dataclasses.replace(steps, **arrays)


def test_verify_accepts_the_carry(carried, carry_scene):
    verdict = verify_delivery(carry_scene.scenario, carried[0], carry_scene)
    assert verdict.ok and verdict.reason == "ok"


def test_verify_rejects_a_dropped_cube(carried, carry_scene):
    steps = carried[0].steps
    carrying = np.flatnonzero(steps.phase == CARRY)
    cube = steps.cube.copy()
    # Halfway through the carry the cube falls back to where it started.
    falls = carrying[len(carrying) // 2 :]
    cube[falls] = steps.cube[carrying[0]]
    verdict = verify_delivery(carry_scene.scenario, _changed(steps, cube=cube), carry_scene)
    assert not verdict.ok and verdict.reason == "dropped"
    assert verdict.max_slip_m > 0.05


def test_verify_rejects_a_cube_far_from_the_goal(carried, carry_scene):
    steps = carried[0].steps
    cube = steps.cube.copy()
    after = steps.phase >= PHASES.index("release")
    cube[after, 0] += 0.05  # pushed 5 cm once let go
    verdict = verify_delivery(carry_scene.scenario, _changed(steps, cube=cube), carry_scene)
    assert not verdict.ok and verdict.reason == "missed_goal"
    assert verdict.position_error_m == pytest.approx(0.05, abs=0.01)
    # The other scenario's goal is far from where this cube went.
    other = verify_delivery(
        carry_scene.scenario.replace(cube_goal=Placement((0.4, 0.11, 0.93))), steps, carry_scene
    )
    assert not other.ok and other.reason == "missed_goal"


def test_verify_rejects_an_obstacle_touch_and_a_cube_never_lifted(carried, carry_scene):
    steps = carried[0].steps
    contacts = steps.contacts.copy()
    contacts[len(contacts) // 3, 0] = 1
    verdict = verify_delivery(carry_scene.scenario, _changed(steps, contacts=contacts), carry_scene)
    assert not verdict.ok and verdict.reason == "hit_obstacle"
    # A "carry" in which the hands (and so the cube) stayed on the table, as before the lift.
    carrying = steps.phase == CARRY
    on_table = np.flatnonzero(steps.phase == PHASES.index("lift"))[0]
    cube, q = steps.cube.copy(), steps.q.copy()
    cube[carrying] = steps.cube[on_table]
    q[carrying] = steps.q[on_table]
    verdict = verify_delivery(carry_scene.scenario, _changed(steps, cube=cube, q=q), carry_scene)
    assert not verdict.ok and verdict.reason == "not_lifted"


def test_a_reference_that_does_not_start_at_the_cube_is_refused(scene):
    """The cube of a reference that holds still at the rest posture is 30 cm from the
    scenario's start: the controller refuses it before simulating anything."""
    elsewhere = np.array([0.5, 0.2, 0.93, 0.0, 0.0, 0.0, 1.0])
    still = TaskTrajectory((TaskSegment("approach", hold(scene.q_rest, 1.0), (0, 0), elsewhere),))
    result = simulate_task(scene, lambda: SimWorld.for_scene(scene), still)
    assert not result.ok and result.reason == "wrong_start"
    assert "from the scenario's start" in result.message
    assert len(result.steps) == 0
