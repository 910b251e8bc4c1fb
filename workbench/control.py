"""Torque control of the transport in pybullet: inverse-dynamics PD plus a squeezing force.

The control law, at 1 kHz::

    ddq* = ddq_ref + Kp (q_ref - q) + Kd (dq_ref - dq)
    tau  = M(q) ddq* + h(q, dq) + J_L(q)^T f_L + J_R(q)^T f_R

(`pin.rnea` with ddq* gives M ddq* + h in one call.) J_L, J_R are the translational
Jacobians of the hand frames in LOCAL_WORLD_ALIGNED (world-frame forces at the hand frames'
origins); f_L = F u + w, f_R = -F u + w, with u the unit vector from the left hand to the
right one, so each hand pushes toward the other with the squeezing force F, and w half the
cube's weight upward (scaled like F), so the PD does not have to sag to carry it. The cube
is held by friction only.

A run (`simulate_transport`) goes through the phases of `events.PHASES`:

- approach: rest posture -> pre-grasp (hands `standoff` outside the hooks along the line
  between them, less and a little raised when an obstacle leaves no room), a straight
  joint-space motion checked for collisions at fine steps; when it collides, the straight
  motion goes to a posture with the hands raised above the pre-grasp, and they come down
  on vertical lines (IK at 1 cm steps, each checked, the hands against the cube too);
- close: the hands close on straight lines onto the hooks of the cube where it lies (in
  pybullet it settles ~4 mm below the scenario's resting height), the force ramps up, and
  the hands lift it to the carry trajectory's start;
- carry: the carry trajectory, force held;
- release: the hands put the cube down on the table, the force ramps down, the hands open
  on straight lines;
- retreat: back to the rest posture (the approach's way, reversed).

Contacts are queried every step by default (`contact_every`; one pybullet call, ~5 us).
The run is then judged by `verify_delivery`, which reads only the recorded steps.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import pinocchio as pin

from workbench.events import PHASES, EventSink, Progress, SimSteps
from workbench.grasp import solve_hands
from workbench.options import AT_LEAST_ONE, NON_NEGATIVE, POSITIVE, check_ranges
from workbench.planner import JointPlanOptions, plan_joint_path, segment_is_free
from workbench.scenario import CUBE_REST_TOLERANCE, CUBE_SIZE, Placement, Scenario
from workbench.scene import HEAD_JOINTS, Scene
from workbench.sim import GRAVITY, SimWorld
from workbench.trajectory import Trajectory, TrajectoryOptions, fit_spline, joint_motion

REASONS = (
    "ok",
    "wrong_start",
    "rest_in_collision",
    "no_pregrasp",
    "approach_blocked",
    "unstable",
    "cancelled",
    "hit_obstacle",
    "dropped",
    "not_lifted",
    "missed_goal",
)

APPROACH, CLOSE, CARRY, RELEASE, RETREAT = range(len(PHASES))
RESTING_MARGIN = 0.001
"""Height (m) of pybullet's resting cube above the table top (its collision margins;
measured 0.99 mm), which also keeps the Scene's cube-table pair apart."""
HANDS_OFF_CUBE = 0.003
"""How far (m) the hands keep from the cube when they are not holding it."""
RISE_STEP = 0.01
"""Spacing (m) of the IK samples when the hands rise above the pre-grasp."""
START_TOLERANCE = 0.01
"""Largest distance (m) between the carry's first cube placement and the scenario's start
(where the simulated cube is put)."""
_STAGE = "control"


class Reference(Protocol):
    """A timed joint reference (workbench.trajectory's trajectories are ones)."""

    duration: float

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, dq, ddq), each (k, nq) for a (k,) array of times clipped to [0, duration]."""
        ...

    def cube_poses(self, t) -> np.ndarray | None:
        """(k, 7) planned cube placements (x y z qx qy qz qw), or None without a cube."""
        ...


@dataclass(frozen=True)
class ControlOptions:
    """Gains, force and phase timing. The defaults carry the default scenario's cube."""

    kp: float = 400.0
    """Position gain (1/s^2): a 20 rad/s bandwidth on every joint (inverse dynamics makes
    the joints' error dynamics decoupled and unit-mass)."""
    kd: float = 40.0
    """Velocity gain (1/s): 2 sqrt(kp), critically damped."""
    squeeze_force: float = 15.0
    """Force (N) with which each hand pushes toward the other while holding. The hands'
    friction with the cube is 0.5 (pybullet multiplies the robot's 0.5 by the cube's 1.0),
    so two hands hold 15 N of friction against the cube's 1.4 N weight."""
    cube_mass: float = 0.14
    """Mass (kg) of the cube (its URDF's), for the weight feedforward."""
    weight_feedforward: bool = True
    force_ramp_s: float = 0.3
    """Time to ramp the squeezing force up (close) or down (release)."""
    settle_s: float = 0.2
    """Hold before carrying and before releasing, force on, for the contacts to settle."""
    standoff: float = 0.03
    """Distance (m) of each hand outside its hook before closing and after opening."""
    raise_height: float = 0.1
    """How far above the cube the hands go when the straight approach collides (m)."""
    motion: TrajectoryOptions = TrajectoryOptions(velocity_scale=0.8)
    """Limits of the phase motions (`trajectory.joint_motion`): 80% of the URDF's speeds."""
    clearance: float = 0.001
    """Clearance (m) that the phase motions keep from the table and obstacles. Less than
    the planner's: the hands leave the cube beside the wall, where the lab's goal grasp
    leaves the right wrist 2.5 mm from it."""
    collision_step: float = 0.003
    """Largest joint change (rad) between collision checks of a phase motion: a link tip
    half a metre out moves 1.5 mm per check, about the clearance (0.01 rad let a wrist
    graze the wall between two checks)."""
    batch_steps: int = 100
    """Steps per SimSteps event (and between cancel checks): 0.1 s at 1 kHz."""
    contact_every: int = 1
    """Query pybullet's contacts every this many steps (rows between repeat the last)."""

    def __post_init__(self) -> None:
        check_ranges(
            self,
            kp=NON_NEGATIVE,
            kd=NON_NEGATIVE,
            squeeze_force=NON_NEGATIVE,
            cube_mass=NON_NEGATIVE,
            force_ramp_s=NON_NEGATIVE,
            settle_s=NON_NEGATIVE,
            standoff=NON_NEGATIVE,
            raise_height=NON_NEGATIVE,
            clearance=NON_NEGATIVE,
            collision_step=POSITIVE,
            batch_steps=AT_LEAST_ONE,
            contact_every=AT_LEAST_ONE,
        )


@dataclass(frozen=True)
class DeliveryTolerances:
    position: float = 0.02
    """Largest distance (m) of the cube's final position from the goal."""
    yaw: float = 0.1
    """Largest yaw error (rad) of the cube's final placement."""
    lift: float = 0.01
    """Smallest height (m) of the cube's bottom above the table during the carry."""
    slip: float = 0.02
    """Largest drift (m) of the cube's centre from the hands' midpoint during the carry."""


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


# ---------------------------------------------------------------------------- the law


class ControlLaw:
    """The torque law of this module's docstring, with its own pinocchio Data."""

    def __init__(self, scene: Scene, options: ControlOptions = ControlOptions()):
        self.model = scene.model
        self.data = scene.model.createData()
        self.options = options
        self.left = scene.left_hand_id
        self.right = scene.right_hand_id
        self.effort_limit = scene.model.effortLimit.copy()
        self.half_weight = np.array([0.0, 0.0, options.cube_mass * GRAVITY / 2])

    def torque(self, q, dq, q_ref, dq_ref, ddq_ref, force: float) -> np.ndarray:
        """Joint torques for the measured (q, dq), the reference and the squeezing force (N).

        Clipped to the URDF's effort limits. Leaves the hand placements in `self.data.oMf`.
        """
        model, data, options = self.model, self.data, self.options
        acceleration = ddq_ref + options.kp * (q_ref - q) + options.kd * (dq_ref - dq)
        tau = pin.rnea(model, data, q, dq, acceleration).copy()
        pin.computeJointJacobians(model, data, q)
        left = pin.updateFramePlacement(model, data, self.left).translation
        right = pin.updateFramePlacement(model, data, self.right).translation
        if force > 0.0:
            between = right - left
            push = force / math.sqrt(between @ between) * between
            weight = (
                self.half_weight * (force / options.squeeze_force)
                if options.weight_feedforward and options.squeeze_force > 0
                else 0.0
            )
            rotation = pin.LOCAL_WORLD_ALIGNED
            jacobian_left = pin.getFrameJacobian(model, data, self.left, rotation)[:3]
            jacobian_right = pin.getFrameJacobian(model, data, self.right, rotation)[:3]
            tau += jacobian_left.T @ (push + weight) + jacobian_right.T @ (weight - push)
        # (np.minimum/np.maximum: half the cost of np.clip on small vectors)
        return np.minimum(np.maximum(tau, -self.effort_limit), self.effort_limit)

    def hands(self) -> tuple[pin.SE3, pin.SE3]:
        """The hand placements of the last `torque` call."""
        return self.data.oMf[self.left], self.data.oMf[self.right]


# ---------------------------------------------------------------------------- references


class _Hold:
    """A reference that stays at q for `duration` (while the force ramps or settles)."""

    def __init__(self, q, duration: float):
        self.q = np.asarray(q, dtype=float)
        self.duration = float(duration)

    def evaluate(self, t):
        count = len(np.atleast_1d(t))
        zero = np.zeros((count, len(self.q)))
        return np.tile(self.q, (count, 1)), zero, zero.copy()

    def cube_poses(self, t):
        return None


@dataclass(frozen=True)
class _Segment:
    phase: int
    reference: Reference
    force: tuple[float, float]
    """Squeezing force at the segment's start and end (smoothstep between)."""
    cube: np.ndarray | None
    """Planned cube pose during the segment, or None: the reference's cube_poses."""

    @property
    def duration(self) -> float:
        return self.reference.duration


class _Schedule:
    """The phases' segments end to end, evaluated in batches of times."""

    def __init__(self, segments: list[_Segment]):
        self.segments = segments
        self.starts = np.cumsum([0.0] + [s.duration for s in segments])
        self.duration = float(self.starts[-1])

    def evaluate(self, t: np.ndarray):
        """phase, q_ref, dq_ref, ddq_ref, force, cube_ref for the times t (k,)."""
        which = np.clip(
            np.searchsorted(self.starts, t, side="right") - 1, 0, len(self.segments) - 1
        )
        k, nq = len(t), len(self.segments[0].reference.evaluate(np.zeros(1))[0][0])
        phase = np.empty(k, dtype=int)
        q, dq, ddq = np.empty((k, nq)), np.empty((k, nq)), np.empty((k, nq))
        force, cube = np.empty(k), np.empty((k, 7))
        for index in np.unique(which):
            segment = self.segments[index]
            rows = which == index
            local = t[rows] - self.starts[index]
            phase[rows] = segment.phase
            q[rows], dq[rows], ddq[rows] = segment.reference.evaluate(local)
            s = np.clip(local / segment.duration, 0.0, 1.0) if segment.duration > 0 else 1.0
            start, end = segment.force
            force[rows] = start + (end - start) * (3 * s**2 - 2 * s**3)
            cube[rows] = (
                segment.cube if segment.cube is not None else segment.reference.cube_poses(local)
            )
        return phase, q, dq, ddq, force, cube


# ---------------------------------------------------------------------------- phase planning


@dataclass(frozen=True)
class _Plan:
    ok: bool
    reason: str
    message: str
    schedule: _Schedule | None = None


def _plan_phases(scene: Scene, carry: Reference, options: ControlOptions, rng) -> _Plan:
    """The segments of a run around the carry trajectory (see the module docstring)."""
    q_grasp_start = carry.evaluate(np.zeros(1))[0][0]
    q_grasp_goal = carry.evaluate(np.array([carry.duration]))[0][0]
    if carry.cube_poses(np.zeros(1)) is None:
        carry = _HeldCube(scene, carry)
    cube_start, cube_goal = carry.cube_poses(np.array([0.0, carry.duration]))
    start_offset = np.linalg.norm(cube_start[:3] - np.array(scene.scenario.cube_start.xyz))
    if start_offset > START_TOLERANCE:
        return _Plan(
            False,
            "wrong_start",
            f"the carry starts with the cube {start_offset * 100:.1f} cm from the scenario's start",
        )
    rest_start = _on_table(scene, cube_start)
    if scene.collides(scene.q_rest, pin.XYZQUATToSE3(rest_start)):
        pairs = scene.collision_pairs(scene.q_rest, pin.XYZQUATToSE3(rest_start))
        pairs = ", ".join(f"{a}-{b}" for a, b in pairs)
        return _Plan(False, "rest_in_collision", f"the rest posture collides: {pairs}")
    # The cube rests a few mm lower in pybullet than the scenario's resting height (the
    # lab's 5 mm gap): the hands take it where it lies, then lift it to the planned grasp,
    # and at the goal put it down on the table before letting go.
    rest_goal = _on_table(scene, cube_goal)
    q_pick = _regrasp(scene, rest_start, q_grasp_start, options.clearance)
    q_place = _regrasp(scene, rest_goal, q_grasp_goal, options.clearance)
    opening_start = _widest_opening(scene, rest_start, q_pick, options)
    opening_goal = _widest_opening(scene, rest_goal, q_place, options)
    if opening_start is None or opening_goal is None:
        where = "start" if opening_start is None else "goal"
        return _Plan(False, "no_pregrasp", f"no collision-free pre-grasp at the cube's {where}")
    q_pre_start, q_pre_goal = opening_start[-1], opening_goal[-1]
    approach = _free_motion(scene, q_pre_start, rest_start, options, rng)
    retreat = _free_motion(scene, q_pre_goal, rest_goal, options, rng)
    if approach is None or retreat is None:
        which = "approach" if approach is None else "retreat"
        return _Plan(
            False,
            "approach_blocked",
            f"no collision-free {which} between the rest posture and the pre-grasp "
            "(straight, with the hands raised, or planned)",
        )

    force, motion = options.squeeze_force, options.motion
    held = (force, force)
    segments = [
        *(
            _Segment(APPROACH, reference, (0.0, 0.0), rest_start)
            for reference in _way_there(scene, approach, motion)
        ),
        _Segment(CLOSE, _along(scene, opening_start[::-1], motion), (0.0, 0.0), rest_start),
        _Segment(CLOSE, _Hold(q_pick, options.force_ramp_s), (0.0, force), rest_start),
        _Segment(CLOSE, _Hold(q_pick, options.settle_s), held, rest_start),
        _Segment(CLOSE, joint_motion(scene, q_pick, q_grasp_start, motion), held, cube_start),
        _Segment(CARRY, carry, held, None),
        _Segment(RELEASE, joint_motion(scene, q_grasp_goal, q_place, motion), held, rest_goal),
        _Segment(RELEASE, _Hold(q_place, options.settle_s), held, rest_goal),
        _Segment(RELEASE, _Hold(q_place, options.force_ramp_s), (force, 0.0), rest_goal),
        _Segment(RELEASE, _along(scene, opening_goal, motion), (0.0, 0.0), rest_goal),
        *(
            _Segment(RETREAT, reference, (0.0, 0.0), rest_goal)
            for reference in _way_back(scene, retreat, motion)
        ),
    ]
    return _Plan(True, "ok", "phases planned", _Schedule(segments))


def _on_table(scene: Scene, pose: np.ndarray) -> np.ndarray:
    """The cube pose moved down (or up) onto the table top, where pybullet's cube lies,
    when it is near it (within the scenario's resting tolerance); else unchanged."""
    scenario = scene.scenario
    if abs(pose[2] - scenario.cube_rest_z) > CUBE_REST_TOLERANCE:
        return pose
    resting = np.array(pose, dtype=float)
    resting[2] = scenario.table_surface_z + CUBE_SIZE / 2 + RESTING_MARGIN
    return resting


def _regrasp(scene: Scene, cube: np.ndarray, q_near: np.ndarray, clearance: float) -> np.ndarray:
    """The grasp of the cube at `cube` nearest q_near (warm-started IK), or q_near itself
    when that is out of reach, beyond the limits or in collision."""
    placement = pin.XYZQUATToSE3(cube)
    q = solve_hands(scene, scene.hook_placements(placement), q_near)
    if q is None or not scene.within_limits(q) or scene.collides(q, placement, clearance):
        return np.asarray(q_near, dtype=float)
    return q


class _HeldCube:
    """A carry reference without cube poses, given the cube that its left hand holds."""

    def __init__(self, scene: Scene, carry: Reference):
        self.scene, self.carry, self.duration = scene, carry, carry.duration
        self.left_hook_inverse = scene.hook_offsets[0].inverse()

    def evaluate(self, t):
        return self.carry.evaluate(t)

    def cube_poses(self, t):
        q = self.carry.evaluate(np.atleast_1d(t))[0]
        return np.array(
            [
                pin.SE3ToXYZQUAT(self.scene.hand_placements(row)[0] * self.left_hook_inverse)
                for row in q
            ]
        )


def _way_there(scene: Scene, way, options: TrajectoryOptions) -> list[Reference]:
    """The motions from the rest posture to the pre-grasp along `way` (`_free_motion`)."""
    line, rise = way
    motions = [joint_motion(scene, line[0], line[-1], options, via=line[1:-1])]
    return motions if rise is None else [*motions, _along(scene, rise[::-1], options)]


def _way_back(scene: Scene, way, options: TrajectoryOptions) -> list[Reference]:
    """The motions from the pre-grasp back to the rest posture along `way`."""
    line, rise = way
    motions = [joint_motion(scene, line[-1], line[0], options, via=line[-2:0:-1])]
    return motions if rise is None else [_along(scene, rise, options), *motions]


def _widest_opening(scene: Scene, cube: np.ndarray, q_grasp, options: ControlOptions):
    """The opening of the hands (`_opening`) widest, then lowest, that is free of
    collisions: the full `options.standoff` outward when there is room, else less and
    raised a little (next to an obstacle a wrist may have no room to open sideways, but
    room above). None when every candidate collides."""
    placement = pin.XYZQUATToSE3(cube)
    for fraction in (1.0, 2 / 3, 1 / 3, 1 / 6):
        for lift in (0.0, 1 / 3, 2 / 3, 1.0, 5 / 3):
            path = _opening(
                scene,
                placement,
                q_grasp,
                fraction * options.standoff,
                lift * options.standoff,
                options.clearance,
            )
            if path is not None:
                return path
    return None


def _opening(
    scene: Scene,
    cube: pin.SE3,
    q_grasp: np.ndarray,
    standoff: float,
    lift: float,
    clearance: float,
    samples=16,
) -> np.ndarray | None:
    """(samples + 1, nq) configurations from q_grasp to the pre-grasp, each hand moving on
    a straight line to `standoff` outside its hook (along the line between the hooks: the
    hooks' +y axes point outward) and `lift` above it (`_hands_path`)."""
    hooks = scene.hook_placements(cube)

    def targets(s: float) -> list[pin.SE3]:
        up = pin.SE3(np.eye(3), np.array([0.0, 0.0, s * lift]))
        outward = pin.SE3(np.eye(3), np.array([0.0, s * standoff, 0.0]))
        return [up * hook * outward for hook in hooks]

    return _hands_path(scene, q_grasp, targets, cube, samples, clearance, hands_too=False)


def _hands_path(
    scene: Scene, q_from, targets, cube: pin.SE3, samples: int, clearance: float, hands_too: bool
):
    """(samples + 1, nq) configurations from q_from with the hands at `targets(s)` for s
    evenly spaced in (0, 1] (warm-started IK), each within limits and collision free (the
    hands against the cube too, when `hands_too`); None otherwise. The hands move on the
    Cartesian lines asked for: a straight joint-space line between the ends would bend
    the wrists into an obstacle a few mm away, or the hands into the cube."""
    hands_clearance = HANDS_OFF_CUBE if hands_too else None
    path = [np.asarray(q_from, dtype=float)]
    for index in range(1, samples + 1):
        q = solve_hands(scene, targets(index / samples), path[-1])
        if (
            q is None
            or not scene.within_limits(q)
            or scene.collides(q, cube, clearance, hands_clearance)
        ):
            return None
        path.append(q)
    return np.array(path)


def _along(scene: Scene, path: np.ndarray, options: TrajectoryOptions) -> Trajectory:
    """A rest-to-rest motion through a dense joint path: the C2 spline fitted to it
    (`trajectory.fit_spline`), timed like the straight joint motion between its ends and
    eased in and out (the path's samples placed at quintic times)."""
    duration = joint_motion(scene, path[0], path[-1], options).duration
    count = len(path) - 1
    # Sample i is at fraction i/count of the path: reached at the time where the quintic
    # 10 x^3 - 15 x^4 + 6 x^5 equals it (by bisection, vectorised).
    fractions = np.arange(count + 1) / count
    low, high = np.zeros_like(fractions), np.ones_like(fractions)
    for _ in range(40):
        middle = (low + high) / 2
        below = 10 * middle**3 - 15 * middle**4 + 6 * middle**5 < fractions
        low, high = np.where(below, middle, low), np.where(below, high, middle)
    times = duration * (low + high) / 2
    return Trajectory(fit_spline(times, path, count))


def _free_motion(scene: Scene, q_pre: np.ndarray, cube, options: ControlOptions, rng):
    """A collision-free way between the rest posture and the pre-grasp q_pre, as
    (line, rise): `line` the vertices of a joint-space polyline from the rest posture,
    `rise` None when that line ends at q_pre, else the dense path that raises both hands
    vertically from q_pre to line[-1]. Tried in turn: the straight line; the hands raised
    by `raise_height` (else 2x or 3x that) and a straight line from there; a joint-space
    RRT-Connect (`planner.plan_joint_path`). None when every way collides."""
    step = options.collision_step
    if _line_is_free(scene, scene.q_rest, q_pre, cube, step, options.clearance):
        return [scene.q_rest, q_pre], None
    placement = pin.XYZQUATToSE3(cube)
    start = scene.hand_placements(q_pre)
    for level in (1, 2, 3):
        height = level * options.raise_height

        def targets(s: float, height=height) -> list[pin.SE3]:
            up = pin.SE3(np.eye(3), np.array([0.0, 0.0, s * height]))
            return [up * hand for hand in start]

        samples = max(1, int(math.ceil(height / RISE_STEP)))
        rise = _hands_path(
            scene, q_pre, targets, placement, samples, options.clearance, hands_too=True
        )
        if rise is not None and _line_is_free(
            scene, scene.q_rest, rise[-1], cube, step, options.clearance
        ):
            return [scene.q_rest, rise[-1]], rise

    def is_free(q: np.ndarray) -> bool:
        return not scene.collides(q, placement, options.clearance, HANDS_OFF_CUBE)

    head = [scene.model.joints[scene.model.getJointId(n)].idx_q for n in HEAD_JOINTS]
    moving = np.ones(scene.model.nq, dtype=bool)
    moving[head] = False  # the head moves nothing that could collide: keep it still
    line = plan_joint_path(
        is_free,
        scene.q_rest,
        q_pre,
        scene.lower,
        scene.upper,
        rng,
        JointPlanOptions(step=step),
        moving,
    )
    return None if line is None else (line, None)


def _line_is_free(scene: Scene, q_from, q_to, cube, step: float, clearance: float) -> bool:
    """Whether the straight joint-space line is free of collisions at steps of `step` rad,
    the hands against the cube included (the Scene lets them touch it)."""
    placement = pin.XYZQUATToSE3(cube)

    def is_free(q: np.ndarray) -> bool:
        return not scene.collides(q, placement, clearance, HANDS_OFF_CUBE)

    q_from = np.asarray(q_from, dtype=float)
    return is_free(q_from) and segment_is_free(is_free, q_from, np.asarray(q_to, float), step)


# ---------------------------------------------------------------------------- the run


def simulate_transport(
    scene: Scene,
    sim_or_factory: SimWorld | Callable[[], SimWorld],
    carry_trajectory: Reference,
    options: ControlOptions = ControlOptions(),
    on_event: EventSink | None = None,
    cancel: threading.Event | None = None,
    rng: np.random.Generator | None = None,
) -> ControlResult:
    """Simulate the whole transport (approach, close, carry, release, retreat) and verify it.

    `rng` drives the joint-space planner of the approach and retreat when they need one.

    `sim_or_factory` is a SimWorld (reset here: robot at rest, cube at the scenario's
    start; the caller closes it) or a callable that makes one (closed here). Emits a
    SimSteps batch and a Progress event every `options.batch_steps` steps and checks
    `cancel` as often. `ok` only when `verify_delivery` passes.
    """
    started = time.perf_counter()
    plan = _plan_phases(
        scene, carry_trajectory, options, rng if rng is not None else np.random.default_rng(0)
    )
    if not plan.ok:
        return _failed(scene, plan.reason, plan.message, started)
    owned = not isinstance(sim_or_factory, SimWorld)
    sim = sim_or_factory() if owned else sim_or_factory
    try:
        loop_started = time.perf_counter()
        steps, stopped = _run(scene, sim, plan.schedule, options, on_event, cancel)
        loop_wall = time.perf_counter() - loop_started
    finally:
        if owned:
            sim.close()
    duration = float(len(steps)) * sim.dt
    wall = time.perf_counter() - started
    verdict = verify_delivery(scene.scenario, steps, scene)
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


def _run(scene, sim: SimWorld, schedule: _Schedule, options, on_event, cancel):
    """The 1 kHz loop; returns (all steps, None or (reason, message) when stopped early)."""
    law = ControlLaw(scene, options)
    placements = law.data.oMf
    sim.reset(scene.q_rest)
    sim.place_cube(scene.scenario.cube_start)
    total = int(round(schedule.duration / sim.dt)) + 1
    nq = scene.model.nq
    batches = []
    stopped = None
    contacts = np.zeros(3)
    hook_offsets = scene.hook_offsets
    for first in range(0, total, options.batch_steps):
        if cancel is not None and cancel.is_set():
            stopped = ("cancelled", f"cancelled at t = {first * sim.dt:.2f} s")
            break
        k = min(options.batch_steps, total - first)
        t = (first + np.arange(k)) * sim.dt
        phase, q_ref, dq_ref, ddq_ref, force, cube_ref = schedule.evaluate(t)
        q_log, dq_log, tau_log = np.empty((k, nq)), np.empty((k, nq)), np.empty((k, nq))
        cube_log, contact_log = np.empty((k, 7)), np.empty((k, 3))
        hand_positions, hand_rotations = np.empty((k, 2, 3)), np.empty((k, 2, 3, 3))
        for i in range(k):
            q, dq = sim.state()
            cube_log[i] = sim.cube_pose()
            tau = law.torque(q, dq, q_ref[i], dq_ref[i], ddq_ref[i], force[i])
            left, right = placements[law.left], placements[law.right]
            hand_positions[i, 0], hand_positions[i, 1] = left.translation, right.translation
            hand_rotations[i, 0], hand_rotations[i, 1] = left.rotation, right.rotation
            sim.step(tau)
            if (first + i) % options.contact_every == 0:
                contacts = sim.contact_counts()
            q_log[i], dq_log[i], tau_log[i], contact_log[i] = q, dq, tau, contacts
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
            hand_errors=_hand_errors(hand_positions, hand_rotations, cube_log, hook_offsets),
            force=force,
            contacts=contact_log,
        )
        batches.append(batch)
        if on_event is not None:
            on_event(batch)
            on_event(Progress(_STAGE, min(1.0, (first + k) / total), PHASES[phase[-1]]))
        if not np.all(np.isfinite(q_log)):
            stopped = ("unstable", f"the simulation diverged at t = {t[-1]:.2f} s")
            break
    steps = SimSteps.concatenate(batches) if batches else _empty_steps(nq)
    return steps, stopped


def _hand_errors(hand_positions, hand_rotations, cube_poses, hook_offsets) -> np.ndarray:
    """(k, 4) distance and angle from each hand to its hook on the simulated cube."""
    cube_rotations = _quaternion_matrices(cube_poses[:, 3:])
    errors = np.empty((len(cube_poses), 4))
    for side, offset in enumerate(hook_offsets):
        hook_positions = cube_poses[:, :3] + cube_rotations @ offset.translation
        hook_rotations = cube_rotations @ offset.rotation
        errors[:, 2 * side] = np.linalg.norm(hook_positions - hand_positions[:, side], axis=1)
        # trace(R_hand^T R_hook) = 1 + 2 cos(angle)
        trace = np.einsum("kij,kij->k", hand_rotations[:, side], hook_rotations)
        errors[:, 2 * side + 1] = np.arccos(np.clip((trace - 1) / 2, -1.0, 1.0))
    return errors


def _quaternion_matrices(quaternions: np.ndarray) -> np.ndarray:
    """(k, 3, 3) rotation matrices of (k, 4) unit quaternions qx, qy, qz, qw."""
    x, y, z, w = quaternions.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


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
    return ControlResult(False, reason, message, _empty_steps(scene.model.nq), metrics)


# ---------------------------------------------------------------------------- verification


def verify_delivery(
    scenario: Scenario,
    result_or_steps: ControlResult | SimSteps,
    scene: Scene,
    tolerances: DeliveryTolerances = DeliveryTolerances(),
) -> DeliveryVerdict:
    """Judge a simulated run from its recorded steps alone (not the controller's word).

    In order: the robot never touched an obstacle; during the carry the cube's centre
    never drifted more than `tolerances.slip` from the hands' midpoint (relative to its
    offset when the carry started), else it was dropped; it was lifted at least
    `tolerances.lift` off the table; its final placement is within `tolerances.position`
    and `tolerances.yaw` of the scenario's goal. `scene` gives the hands' kinematics.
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
    resting_z = scenario.table_surface_z + CUBE_SIZE / 2
    lifted = float(np.max(steps.cube[carrying, 2]) - resting_z) if carrying.size else 0.0
    slip = _max_slip(scene, steps, carrying)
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
            f"the cube slipped {slip * 100:.1f} cm from between the hands during the carry",
            *figures,
        )
    if lifted < tolerances.lift:
        return DeliveryVerdict(
            False,
            "not_lifted",
            f"the cube was lifted only {lifted * 100:.1f} cm off the table",
            *figures,
        )
    if position_error > tolerances.position or yaw_error > tolerances.yaw:
        return DeliveryVerdict(
            False,
            "missed_goal",
            f"the cube ended {position_error * 100:.1f} cm and {yaw_error:.3f} rad from the goal",
            *figures,
        )
    return DeliveryVerdict(
        True,
        "ok",
        f"delivered: {position_error * 100:.1f} cm and {yaw_error:.3f} rad from the goal, "
        f"lifted {lifted * 100:.1f} cm, slipped at most {slip * 100:.1f} cm",
        *figures,
    )


def _max_slip(scene: Scene, steps: SimSteps, rows: np.ndarray) -> float:
    """Largest drift of the cube's centre from the hands' midpoint over `rows`, relative to
    its offset at the first of them."""
    if rows.size == 0:
        return math.inf
    model, data = scene.model, scene.model.createData()
    offsets = np.empty((rows.size, 3))
    for row, index in enumerate(rows):
        pin.forwardKinematics(model, data, steps.q[index])
        left = pin.updateFramePlacement(model, data, scene.left_hand_id).translation
        right = pin.updateFramePlacement(model, data, scene.right_hand_id).translation
        offsets[row] = steps.cube[index, :3] - (left + right) / 2
    return float(np.max(np.linalg.norm(offsets - offsets[0], axis=1)))
