"""Torque control of the task in pybullet: inverse-dynamics PD plus a squeezing force.

The control law, at 1 kHz::

    ddq* = ddq_ref + Kp (q_ref - q) + Kd (dq_ref - dq)
    tau  = M(q) ddq* + h(q, dq) + J_L(q)^T f_L + J_R(q)^T f_R

(`pin.rnea` with ddq* gives M ddq* + h in one call.) J_L, J_R are the translational
Jacobians of the hand frames in LOCAL_WORLD_ALIGNED (world-frame forces at the hand frames'
origins); f_L = F u + w, f_R = -F u + w, with u the unit vector from the left hand to the
right one, so each hand pushes toward the other with the squeezing force F, and w half the
cube's weight upward (scaled like F), so the PD does not have to sag to carry it. The cube
is held by friction only. F is the reference's grip (0 to 1) times `squeeze_force`.

`simulate_task` tracks a timed task plan (`task_trajectory.TaskTrajectory`): it plans
nothing, so the run is the motion that was planned and shown. Contacts are queried every
step by default (`contact_every`; one pybullet call, ~5 us). The run is then judged by
`verify_delivery`, which reads only the recorded steps.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from workbench.events import EventSink, Progress, SimSteps
from workbench.frame_positions import FramePositions
from workbench.options import AT_LEAST_ONE, NON_NEGATIVE, Range, check_ranges
from workbench.quaternions import rotation_matrices
from workbench.scenario import Placement, Scenario
from workbench.scene import Scene
from workbench.sim import GRAVITY, SimWorld
from workbench.task import HELD_PHASES, LIFT_MARGIN, PHASES, TaskOptions
from workbench.task_trajectory import TaskTrajectory

REASONS = (
    "ok",
    "wrong_start",
    "unstable",
    "cancelled",
    "hit_obstacle",
    "dropped",
    "not_lifted",
    "missed_goal",
)

CARRY = PHASES.index("carry")
HELD = [PHASES.index(name) for name in sorted(HELD_PHASES)]
START_TOLERANCE = 0.01
"""Largest distance (m) between the reference's first cube placement and the scenario's
start (where the simulated cube is put)."""
_STAGE = "control"


MAX_KP = Range(0.0, 1e6)
"""Position gains up to a 1000 rad/s bandwidth: beyond it the 1 kHz loop (one step is then
a radian of the error's motion) no longer tracks, it rings or diverges."""
MAX_KD = Range(0.0, 2e3)
"""Velocity gains up to the critical damping of the largest `MAX_KP` (2 sqrt(kp))."""
MAX_SQUEEZE_FORCE = Range(0.0, 200.0)
"""Squeeze forces (N per hand) up to 13 times the default: far more than holds any box the
Nextage may carry (1.5 kg per arm, 30 N of squeeze at the hands' 0.5 friction), and within
what its arms' 100-150 N m joints push at the hands."""


@dataclass(frozen=True)
class ControlOptions:
    """Gains and force. The defaults carry the default scenario's cube."""

    kp: float = 400.0
    """Position gain (1/s^2): a 20 rad/s bandwidth on every joint (inverse dynamics makes
    the joints' error dynamics decoupled and unit-mass)."""
    kd: float = 40.0
    """Velocity gain (1/s): 2 sqrt(kp), critically damped."""
    min_stiffness: float = 0.0
    """Least stiffness (N m/rad) of every joint's PD: a joint whose own inertia at the rest
    posture is I (the joint-space inertia's diagonal) gets max(kp, min_stiffness / I) and
    the velocity gain that keeps kd's damping ratio. Inverse dynamics gives each joint
    kp * I: a wrist of 0.00065 kg m^2 (Tiago Pro's last) holds 0.26 N m/rad at kp 400,
    Baxter's 16, and a box's contact forces turn it; a kp high enough for it saturates the
    shoulders. 0: kp for every joint."""
    squeeze_force: float = 15.0
    """Force (N) with which each hand pushes toward the other while holding. The hands'
    friction with the cube is 0.5 (pybullet multiplies the robot's 0.5 by the cube's 1.0),
    so two hands hold 15 N of friction against the cube's 1.4 N weight."""
    weight_feedforward: bool = True
    """Feed half the box's weight (the scenario's mass) forward at each hand."""
    batch_steps: int = 100
    """Steps per SimSteps event (and between cancel checks): 0.1 s at 1 kHz."""
    contact_every: int = 1
    """Query pybullet's contacts every this many steps (rows between repeat the last)."""

    def for_robot(self, scene: Scene) -> ControlOptions:
        """These options with the robot profile's `[control]` values in place of the
        defaults (a field set to anything but its default is kept: the run's own choice)."""
        default = ControlOptions()
        changes = {
            name: value
            for name, value in scene.robot.control.items()
            if getattr(self, name) == getattr(default, name)
        }
        return dataclasses.replace(self, **changes) if changes else self

    def __post_init__(self) -> None:
        check_ranges(
            self,
            kp=MAX_KP,
            kd=MAX_KD,
            min_stiffness=NON_NEGATIVE,
            squeeze_force=MAX_SQUEEZE_FORCE,
            batch_steps=AT_LEAST_ONE,
            contact_every=AT_LEAST_ONE,
        )


@dataclass(frozen=True)
class DeliveryTolerances:
    position: float = 0.02
    """Largest distance (m) of the cube's final position from the goal."""
    yaw: float = 0.1
    """Largest yaw error (rad) of the cube's final placement."""
    lift: float = TaskOptions().lift_height - LIFT_MARGIN
    """How high (m) above where it rested the cube must get during the carry (so that it
    was carried, not slid): the task's lift, less `LIFT_MARGIN` (`for_task`)."""
    slip: float = 0.02
    """Largest drift (m) of the cube's centre from the hands' midpoint while held."""

    @staticmethod
    def for_task(options: TaskOptions) -> DeliveryTolerances:
        """The tolerances for a task planned with `options` (its lift height)."""
        return DeliveryTolerances(lift=options.lift_height - LIFT_MARGIN)


@dataclass(frozen=True)
class DeliveryVerdict:
    ok: bool
    reason: str
    """"ok", "hit_obstacle", "dropped", "not_lifted" or "missed_goal" (the first that fails)."""
    message: str
    position_error_m: float
    yaw_error_rad: float
    lifted_m: float
    max_slip_m: float
    obstacle_contacts: int
    """Steps during which the robot touched an obstacle."""


@dataclass(frozen=True)
class ControlMetrics:
    final_position_error_m: float
    final_yaw_error_rad: float
    lifted_m: float
    max_slip_m: float
    obstacle_contacts: int
    tracking_rms_rad: float
    """RMS of q - q_ref over the carry phase, all joints."""
    tracking_max_rad: float
    """Largest |q - q_ref| over the carry phase."""
    duration_s: float
    """Simulated time."""
    wall_s: float
    """Wall time of the whole stage: planning the phases, simulating, verifying."""
    simulation_wall_s: float = math.nan
    """Wall time of the 1 kHz loop alone."""

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per second of the 1 kHz loop."""
        wall = self.simulation_wall_s
        return self.duration_s / wall if wall > 0 else math.inf


@dataclass(frozen=True)
class ControlResult:
    ok: bool
    """Only when `verify_delivery` accepted the run."""
    reason: str
    """One of REASONS."""
    message: str
    steps: SimSteps = field(repr=False)
    metrics: ControlMetrics

    def figures(self) -> dict:
        """Where the cube ended, how the robot tracked, how fast it simulated
        (`ControlMetrics`); ``seconds`` is the stage's wall time."""
        metrics = self.metrics
        return {
            "seconds": metrics.wall_s,
            **dataclasses.asdict(metrics),
            "real_time_factor": metrics.real_time_factor,
        }


# ---------------------------------------------------------------------------- the law


class ControlLaw:
    """The torque law of this module's docstring, with its own pinocchio Data and buffers
    (the 1 kHz loop makes no arrays but the ones pinocchio's bindings return)."""

    def __init__(self, scene: Scene, options: ControlOptions = ControlOptions()):
        self.model = scene.model
        self.pin_q = scene.pin_q
        self.data = scene.model.createData()
        self.options = options
        self.left = scene.left_hand_id
        self.right = scene.right_hand_id
        self.hooks = scene.hook_ids
        """Where the squeeze and the weight act: at the hooks, where the hands touch the box
        (a hand frame 10 cm up the gripper from it, as Talos's, would add a couple)."""
        self.effort_limit = scene.model.effortLimit.copy()
        self._effort_floor = -self.effort_limit
        self.half_weight = np.array([0.0, 0.0, scene.scenario.cube.mass * GRAVITY / 2])
        self._feeds_weight = options.weight_feedforward and options.squeeze_force > 0
        self._squeeze = options.squeeze_force
        self._hooks_are_hands = tuple(self.hooks) == (self.left, self.right)
        self.kp, self.kd = _gains(scene, options)
        self._acceleration = np.empty(scene.model.nv)
        self._error = np.empty(scene.model.nv)
        self.hands: tuple[pin.SE3, pin.SE3] | None = None
        """The hand frames' placements at the last `torque`'s q."""

    def torque(self, q, dq, q_ref, dq_ref, ddq_ref, force: float, out=None) -> np.ndarray:
        """Joint torques for the measured (q, dq), the reference and the squeezing force (N).

        Clipped to the URDF's effort limits; written into `out` when given. Leaves the hand
        placements at q in `self.hands` (and `self.data.oMf`).
        """
        model, data = self.model, self.data
        # q - q_ref is pinocchio's difference in the workbench's chart (`Scene.pin_q`).
        # ddq* = ddq_ref + kp (q_ref - q) + kd (dq_ref - dq), in place, in that order.
        acceleration, error = self._acceleration, self._error
        np.subtract(q_ref, q, out=error)
        np.multiply(self.kp, error, out=error)
        np.add(ddq_ref, error, out=acceleration)
        np.subtract(dq_ref, dq, out=error)
        np.multiply(self.kd, error, out=error)
        np.add(acceleration, error, out=acceleration)
        configuration = self.pin_q(q)
        tau = pin.rnea(model, data, configuration, dq, acceleration)  # (a new array)
        if force > 0.0:
            pin.computeJointJacobians(model, data, configuration)  # and the placements
        else:
            pin.forwardKinematics(model, data, configuration)  # the placements alone
        frame = pin.updateFramePlacement
        self.hands = (frame(model, data, self.left), frame(model, data, self.right))
        if force > 0.0:
            # (The expression of the docstring as first written, operation for operation:
            # rounding differently, a run's contacts end up elsewhere, 1-2 mrad of tracking.)
            if self._hooks_are_hands:
                left, right = self.hands[0].translation, self.hands[1].translation
            else:
                left = frame(model, data, self.hooks[0]).translation
                right = frame(model, data, self.hooks[1]).translation
            between = right - left
            push = force / math.sqrt(between @ between) * between
            weight = self.half_weight * (force / self._squeeze) if self._feeds_weight else 0.0
            rotation = pin.LOCAL_WORLD_ALIGNED
            jacobian_left = pin.getFrameJacobian(model, data, self.hooks[0], rotation)[:3]
            jacobian_right = pin.getFrameJacobian(model, data, self.hooks[1], rotation)[:3]
            tau += jacobian_left.T @ (push + weight) + jacobian_right.T @ (weight - push)
        # (np.minimum/np.maximum: half the cost of np.clip on small vectors)
        np.maximum(tau, self._effort_floor, out=tau)
        return np.minimum(tau, self.effort_limit, out=tau if out is None else out)


def _gains(scene: Scene, options: ControlOptions) -> tuple[np.ndarray, np.ndarray]:
    """Each joint's (kp, kd): `ControlOptions.kp` and `kd`, raised where `min_stiffness`
    asks for more than kp times the joint's inertia at the rest posture."""
    kp = np.full(scene.model.nv, options.kp)
    if options.min_stiffness > 0:
        inertia = pin.crba(scene.model, scene.model.createData(), scene.pin_q(scene.q_rest))
        kp = np.maximum(kp, options.min_stiffness / np.diag(inertia))
    ratio = options.kd / (2.0 * math.sqrt(options.kp)) if options.kp > 0 else 1.0
    kd = np.where(kp > options.kp, 2.0 * ratio * np.sqrt(kp), options.kd)
    return kp, kd


# ---------------------------------------------------------------------------- the run


def simulate_task(
    scene: Scene,
    sim_or_factory: SimWorld | Callable[[], SimWorld],
    reference: TaskTrajectory,
    options: ControlOptions = ControlOptions(),
    on_event: EventSink | None = None,
    cancel: threading.Event | None = None,
    tolerances: DeliveryTolerances = DeliveryTolerances(),
) -> ControlResult:
    """Track the timed task in the simulator and verify the delivery.

    `sim_or_factory` is a SimWorld (reset here: the robot at the reference's first
    configuration, the cube at the scenario's start, resting where the plan takes it; the
    caller closes it) or a callable that makes one (closed here). Emits a SimSteps batch
    and a Progress event every `options.batch_steps` steps and checks `cancel` as often.
    `ok` only when `verify_delivery` (with `tolerances`) passes.
    """
    started = time.perf_counter()
    options = options.for_robot(scene)
    first = reference.sample(0.0)
    start = scene.scenario.cube_start
    offset = float(np.linalg.norm(first.cube[0, :3] - np.array(start.xyz)))
    if offset > START_TOLERANCE:
        return _failed(
            scene,
            "wrong_start",
            f"the reference starts with the cube {offset * 1e3:.1f} mm from the scenario's start",
            started,
        )
    owned = not isinstance(sim_or_factory, SimWorld)
    sim = sim_or_factory() if owned else sim_or_factory
    try:
        loop_started = time.perf_counter()
        steps, stopped = _run(scene, sim, reference, options, on_event, cancel)
        loop_wall = time.perf_counter() - loop_started
    finally:
        if owned:
            sim.close()
    duration = float(len(steps)) * sim.dt
    wall = time.perf_counter() - started
    verdict = verify_delivery(scene.scenario, steps, scene, tolerances)
    carrying = steps.phase == CARRY
    error = (steps.q - steps.q_ref)[carrying]
    metrics = ControlMetrics(
        final_position_error_m=verdict.position_error_m,
        final_yaw_error_rad=verdict.yaw_error_rad,
        lifted_m=verdict.lifted_m,
        max_slip_m=verdict.max_slip_m,
        obstacle_contacts=verdict.obstacle_contacts,
        tracking_rms_rad=float(np.sqrt(np.mean(error**2))) if error.size else math.nan,
        tracking_max_rad=float(np.max(np.abs(error))) if error.size else math.nan,
        duration_s=duration,
        wall_s=wall,
        simulation_wall_s=loop_wall,
    )
    if stopped is not None:
        reason, message = stopped
        return ControlResult(False, reason, message, steps, metrics)
    return ControlResult(verdict.ok, verdict.reason, verdict.message, steps, metrics)


def _run(scene, sim: SimWorld, reference: TaskTrajectory, options, on_event, cancel):
    """The 1 kHz loop; returns (all steps, None or (reason, message) when stopped early)."""
    law = ControlLaw(scene, options)
    # The loop's calls, bound once (each step makes five of them).
    read_state, read_cube, step = sim.read_state, sim.read_cube, sim.step
    torque, contact_counts, every = law.torque, sim.contact_counts, options.contact_every
    initial = reference.sample(0.0)
    sim.reset(initial.q[0])
    sim.place_cube(pin.XYZQUATToSE3(initial.cube[0]))
    total = int(round(reference.duration / sim.dt)) + 1
    nq = scene.model.nv  # one coordinate per degree of freedom (`Scene.pin_q`)
    batches = []
    stopped = None
    contacts = (0, 0, 0)
    hook_offsets = scene.hook_offsets
    # The whole reference at once (half the cost of sampling it batch by batch).
    times = np.arange(total) * sim.dt
    planned = reference.sample(times)
    forces = options.squeeze_force * planned.grip
    for batch_start in range(0, total, options.batch_steps):
        if cancel is not None and cancel.is_set():
            stopped = ("cancelled", f"cancelled at t = {batch_start * sim.dt:.2f} s")
            break
        k = min(options.batch_steps, total - batch_start)
        rows = slice(batch_start, batch_start + k)
        t, phase, cube_ref, force = (
            times[rows],
            planned.phase[rows],
            planned.cube[rows],
            forces[rows],
        )
        q_ref, dq_ref, ddq_ref = planned.q[rows], planned.dq[rows], planned.ddq[rows]
        q_log, dq_log, tau_log = np.empty((k, nq)), np.empty((k, nq)), np.empty((k, nq))
        cube_log, contact_log = np.empty((k, 7)), np.empty((k, 3))
        hands = np.empty((k, 2, 4, 4))  # the hand frames' homogeneous placements
        # The rows of the logs and the reference, and the forces as plain floats: the
        # loop indexes nothing and compares no NumPy scalars.
        rows_of_step = zip(
            range(batch_start, batch_start + k),
            q_log,
            dq_log,
            tau_log,
            cube_log,
            hands,
            contact_log,
            q_ref,
            dq_ref,
            ddq_ref,
            force.tolist(),
        )
        for index, q, dq, tau, cube, hand, contact, qr, dqr, ddqr, f in rows_of_step:
            read_state(q, dq)
            read_cube(cube)
            step(torque(q, dq, qr, dqr, ddqr, f, tau))
            left, right = law.hands
            hand[0], hand[1] = left.homogeneous, right.homogeneous
            if index % every == 0:
                contacts = contact_counts()
            contact[:] = contacts
        batch = SimSteps(
            t=t,
            phase=phase,
            q=q_log,
            dq=dq_log,
            tau=tau_log,
            q_ref=q_ref,
            dq_ref=dq_ref,
            cube=cube_log,
            cube_ref=cube_ref,
            hand_errors=_hand_errors(hands, cube_log, hook_offsets),
            force=force,
            contacts=contact_log,
        )
        batches.append(batch)
        if on_event is not None:
            on_event(batch)
            on_event(Progress(_STAGE, min(1.0, (batch_start + k) / total), PHASES[phase[-1]]))
        if not np.all(np.isfinite(q_log)):
            stopped = ("unstable", f"the simulation diverged at t = {t[-1]:.2f} s")
            break
    steps = SimSteps.concatenate(batches) if batches else _empty_steps(nq)
    return steps, stopped


def _hand_errors(hands, cube_placements, hook_offsets) -> np.ndarray:
    """(k, 4) distance and angle from each hand ((k, 2, 4, 4) homogeneous placements) to
    its hook on the simulated cube."""
    hand_positions, hand_rotations = hands[:, :, :3, 3], hands[:, :, :3, :3]
    cube_rotations = rotation_matrices(cube_placements[:, 3:])
    errors = np.empty((len(cube_placements), 4))
    rows = cube_rotations.reshape(-1, 3)  # the stacked rotations' rows, for plain products
    for side, offset in enumerate(hook_offsets):
        hook_positions = cube_placements[:, :3] + np.dot(cube_rotations, offset.translation)
        hook_rotations = np.dot(rows, offset.rotation).reshape(cube_rotations.shape)
        errors[:, 2 * side] = np.linalg.norm(hook_positions - hand_positions[:, side], axis=1)
        # trace(R_hand^T R_hook) = 1 + 2 cos(angle)
        trace = np.einsum("kij,kij->k", hand_rotations[:, side], hook_rotations)
        errors[:, 2 * side + 1] = np.arccos(np.clip((trace - 1) / 2, -1.0, 1.0))
    return errors


def _empty_steps(nq: int) -> SimSteps:
    return SimSteps(
        t=np.empty(0),
        phase=np.empty(0, dtype=int),
        q=np.empty((0, nq)),
        dq=np.empty((0, nq)),
        tau=np.empty((0, nq)),
        q_ref=np.empty((0, nq)),
        dq_ref=np.empty((0, nq)),
        cube=np.empty((0, 7)),
        cube_ref=np.empty((0, 7)),
        hand_errors=np.empty((0, 4)),
        force=np.empty(0),
        contacts=np.empty((0, 3)),
    )


def _failed(scene: Scene, reason: str, message: str, started: float) -> ControlResult:
    nan = math.nan
    metrics = ControlMetrics(nan, nan, nan, nan, 0, nan, nan, 0.0, time.perf_counter() - started)
    return ControlResult(False, reason, message, _empty_steps(scene.model.nv), metrics)


# ---------------------------------------------------------------------------- verification


def verify_delivery(
    scenario: Scenario,
    result_or_steps: ControlResult | SimSteps,
    scene: Scene,
    tolerances: DeliveryTolerances = DeliveryTolerances(),
) -> DeliveryVerdict:
    """Judge a simulated run from its recorded steps alone (not the controller's word).

    In order: the robot never touched an obstacle; while held (lift, carry, set down) the
    cube's centre never drifted more than `tolerances.slip` from the hands' midpoint
    (relative to its offset when the lift started), else it was dropped; during the carry
    it was at least `tolerances.lift` off the table; its final placement is within
    `tolerances.position` and `tolerances.yaw` of the scenario's goal. `scene` gives the
    hands' kinematics.
    """
    steps = result_or_steps.steps if isinstance(result_or_steps, ControlResult) else result_or_steps
    if len(steps) == 0:
        return DeliveryVerdict(False, "missed_goal", "nothing was simulated", *(math.nan,) * 4, 0)
    goal = scenario.cube_goal
    final = steps.cube[-1]
    position_error = float(np.linalg.norm(final[:3] - np.array(goal.xyz)))
    final_yaw = Placement.from_se3(pin.XYZQUATToSE3(final)).yaw
    yaw_error = abs(math.remainder(final_yaw - goal.yaw, 2 * math.pi))
    carrying = np.flatnonzero(steps.phase == CARRY)
    resting_z = scenario.table_surface_z + scenario.cube.size[2] / 2
    lifted = float(np.max(steps.cube[carrying, 2]) - resting_z) if carrying.size else 0.0
    slip = _max_slip(scene, steps, np.flatnonzero(np.isin(steps.phase, HELD)))
    touches = int(np.count_nonzero(steps.contacts[:, 0]))
    figures = (position_error, yaw_error, lifted, slip, touches)
    if touches:
        return DeliveryVerdict(
            False, "hit_obstacle", f"the robot touched an obstacle during {touches} steps", *figures
        )
    if not carrying.size or slip > tolerances.slip:
        return DeliveryVerdict(
            False,
            "dropped",
            f"the cube slipped {slip * 1e3:.1f} mm from between the hands while held",
            *figures,
        )
    if lifted < tolerances.lift:
        return DeliveryVerdict(
            False,
            "not_lifted",
            f"the cube was lifted only {lifted * 1e3:.0f} mm off the table",
            *figures,
        )
    if position_error > tolerances.position or yaw_error > tolerances.yaw:
        return DeliveryVerdict(
            False,
            "missed_goal",
            f"the cube ended {position_error * 1e3:.1f} mm and {yaw_error:.3f} rad from the goal",
            *figures,
        )
    return DeliveryVerdict(
        True,
        "ok",
        f"delivered: {position_error * 1e3:.1f} mm and {yaw_error:.3f} rad from the goal, "
        f"lifted {lifted * 1e3:.0f} mm, slipped at most {slip * 1e3:.1f} mm",
        *figures,
    )


def _max_slip(scene: Scene, steps: SimSteps, rows: np.ndarray) -> float:
    """Largest drift of the cube's centre from the hooks' midpoint over `rows`, relative to
    its offset at the first of them. The hooks', not the hand frames': a hand frame 10 cm
    up the gripper from the box (Talos's) swings its offset round as the box turns."""
    if rows.size == 0:
        return math.inf
    hooks = FramePositions(scene.model, scene.hook_ids, scene.pin_q)(steps.q[rows])
    offsets = steps.cube[rows, :3] - (hooks[:, 0] + hooks[:, 1]) / 2
    return float(np.max(np.linalg.norm(offsets - offsets[0], axis=1)))
