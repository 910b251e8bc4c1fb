"""The task plan timed: one reference q(t), cube(t) and grip(t) for the whole pick and place.

`build_task_trajectory` times each phase of a `task.TaskPlan` on its own terms and lays
them end to end, each from rest to rest (so the velocity is zero wherever the grip
changes):

- approach, retreat (joint-space polylines): `trajectory.joint_motion` through the vertices,
  straight lines stopping at each, so the motion is exactly the checked polyline;
- close, release (dense samples of the hands' straight lines): a C2 spline through the
  samples (`curves.SplineFit`, clamped to the limits), timed like the straight joint
  motion between the ends and eased in and out;
- lift, carry, set down (dense grasp paths): `trajectory.build_trajectory`, the hands on the
  hooks of the interpolated cube within the limits.

Between the close and the lift the robot holds still while the grip ramps up
(`grip_ramp`) and the contacts settle (`settle`); before the release, the reverse. The
grip is 0 (open) to 1 (squeezing); the controller scales it by its squeezing force.

`verify_task_trajectory` checks the result by sampling, independently of how it was built.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from workbench.curves import Bezier, PiecewiseBezier, SplineFit, segment_demand
from workbench.scene import Scene, format_pairs
from workbench.task import PHASES, Phase, TaskPlan
from workbench.trajectory import (
    LIMIT_SLACK,
    Trajectory,
    TrajectoryOptions,
    TrajectoryTolerances,
    TrajectoryVerdict,
    build_trajectory,
    joint_motion,
    limits,
    time_scale_for,
    verify_trajectory,
)
from workbench.trajectory import REASONS as TRAJECTORY_REASONS

REASONS = (*TRAJECTORY_REASONS, "bad_plan", "phases", "discontinuous", "grip")
"""The held phases' reasons (`trajectory.REASONS`), and the task's own."""
_EASE_BISECTIONS = 40
"""Halvings of [0, 1] that find the eased times of `dense_motion`: 2^-40 (1e-12) of the
motion, below what a time can tell."""


@dataclass(frozen=True)
class TaskSegment:
    """One stretch of the reference: a phase's motion, or a hold within a phase."""

    phase: str
    trajectory: Trajectory
    """q(t) from t = 0; its cube motion when the hands carry the cube."""
    grip: tuple[float, float]
    """Grip at the segment's start and end (0 open, 1 squeezing), smoothstep between."""
    cube: np.ndarray | None = field(default=None, repr=False)
    """(7,) the resting cube (x y z qx qy qz qw) when the trajectory carries none."""

    @property
    def duration(self) -> float:
        return self.trajectory.duration


@dataclass(frozen=True)
class Reference:
    """The reference at k sample times: what the controller tracks."""

    phase: np.ndarray
    """(k,) index into `task.PHASES`."""
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    grip: np.ndarray
    """(k,) in [0, 1]."""
    cube: np.ndarray
    """(k, 7) where the plan has the cube."""


@dataclass(frozen=True, eq=False)
class TaskTrajectory:
    """The segments end to end, from t = 0."""

    segments: tuple[TaskSegment, ...]

    def __post_init__(self):
        if not self.segments:
            raise ValueError("a task trajectory needs at least one segment")
        starts = np.cumsum([0.0] + [s.duration for s in self.segments])
        object.__setattr__(self, "_starts", starts)

    @property
    def duration(self) -> float:
        return float(self._starts[-1])

    def phase_times(self) -> dict[str, tuple[float, float]]:
        """(start, end) time of each phase."""
        times: dict[str, tuple[float, float]] = {}
        for segment, start, end in zip(self.segments, self._starts, self._starts[1:]):
            first = times.get(segment.phase, (float(start), float(end)))[0]
            times[segment.phase] = (first, float(end))
        return times

    def sample(self, t) -> Reference:
        """The reference at times t (clipped to [0, duration])."""
        t = np.clip(np.asarray(t, dtype=float).reshape(-1), 0.0, self.duration)
        which = np.clip(
            np.searchsorted(self._starts, t, side="right") - 1, 0, len(self.segments) - 1
        )
        k, nq = len(t), self.segments[0].trajectory.nq
        phase = np.empty(k, dtype=int)
        q, dq, ddq = np.empty((k, nq)), np.empty((k, nq)), np.empty((k, nq))
        grip, cube = np.empty(k), np.empty((k, 7))
        # (np.bincount, not np.unique: its first call imports numpy.ma, 20-50 ms)
        for index in np.flatnonzero(np.bincount(which, minlength=len(self.segments))):
            segment = self.segments[index]
            rows = which == index
            local = t[rows] - self._starts[index]
            phase[rows] = PHASES.index(segment.phase)
            q[rows], dq[rows], ddq[rows] = segment.trajectory.evaluate(local)
            s = np.clip(local / segment.duration, 0.0, 1.0)
            start, end = segment.grip
            grip[rows] = start + (end - start) * (3 * s**2 - 2 * s**3)
            cube[rows] = (
                segment.cube
                if segment.cube is not None
                else segment.trajectory.cube_placements(local)
            )
        return Reference(phase, q, dq, ddq, grip, cube)

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, dq, ddq) at times t: each (k, nq) for (k,) times, (nq,) for a scalar."""
        reference = self.sample(t)
        if np.ndim(t) == 0:
            return reference.q[0], reference.dq[0], reference.ddq[0]
        return reference.q, reference.dq, reference.ddq

    def cube_placements(self, t) -> np.ndarray:
        """(k, 7) where the plan has the cube at times t; (7,) for a scalar."""
        cube = self.sample(t).cube
        return cube[0] if np.ndim(t) == 0 else cube


@dataclass(frozen=True)
class TaskTrajectoryResult:
    """The outcome of `build_task_trajectory`: `ok` only when `verify_task_trajectory`
    accepted it. The ratios are the peaks over the whole task."""

    ok: bool
    reason: str
    """One of REASONS."""
    message: str
    trajectory: TaskTrajectory | None = field(repr=False)
    duration_s: float = math.nan
    phase_durations: dict[str, float] = field(default_factory=dict)
    max_hand_deviation_m: float = math.nan
    """Over the held phases."""
    max_velocity_ratio: float = math.nan
    max_acceleration_ratio: float = math.nan
    seconds: float = 0.0
    uniform_duration_s: float = math.nan
    """What uniform time scaling would have needed for the carry."""

    def figures(self) -> dict:
        """The task's duration (and each phase's), its peaks against the limits, the
        build's time."""
        return {
            "seconds": self.seconds,
            "duration_s": self.duration_s,
            "phase_durations_s": dict(self.phase_durations),
            "uniform_duration_s": self.uniform_duration_s,
            "max_hand_deviation_m": self.max_hand_deviation_m,
            "max_velocity_ratio": self.max_velocity_ratio,
            "max_acceleration_ratio": self.max_acceleration_ratio,
        }


def build_task_trajectory(
    scene: Scene,
    plan: TaskPlan | tuple[Phase, ...],
    options: TrajectoryOptions = TrajectoryOptions(),
    tolerances: TrajectoryTolerances = TrajectoryTolerances(),
) -> TaskTrajectoryResult:
    """Time every phase of the plan and lay them end to end (see the module docstring);
    checked by `verify_task_trajectory`."""
    started = time.perf_counter()
    phases = plan.phases if isinstance(plan, TaskPlan) else tuple(plan)
    if tuple(p.name for p in phases) != PHASES:
        return TaskTrajectoryResult(
            False,
            "bad_plan",
            f"a task trajectory needs the phases {', '.join(PHASES)}",
            None,
            seconds=time.perf_counter() - started,
        )
    segments: list[TaskSegment] = []
    checked: dict[Trajectory, TrajectoryVerdict] = {}  # what build_trajectory verified
    uniform = math.nan
    for phase in phases:
        if phase.held:
            built = build_trajectory(scene, phase.path, options, tolerances)
            if not built.ok:
                return TaskTrajectoryResult(
                    False,
                    built.reason,
                    f"{phase.name}: {built.message}",
                    None,
                    seconds=time.perf_counter() - started,
                )
            if phase.name == "carry":
                uniform = built.uniform_duration_s
            segments.append(TaskSegment(phase.name, built.trajectory, (1.0, 1.0)))
            checked[built.trajectory] = TrajectoryVerdict(
                True,
                built.reason,
                built.message,
                built.max_hand_deviation_m,
                built.max_velocity_ratio,
                built.max_acceleration_ratio,
            )
            continue
        resting = pin.SE3ToXYZQUAT(phase.path.placements[0])
        q = phase.path.q
        if phase.name in ("approach", "retreat"):
            motion = joint_motion(scene, q[0], q[-1], options, via=q[1:-1])
        else:
            motion = dense_motion(scene, q, options)
        if phase.name == "release":
            segments += _grip_change(phase.name, q[0], (1.0, 0.0), resting, options)
        segments.append(TaskSegment(phase.name, motion, (0.0, 0.0), resting))
        if phase.name == "close":
            segments += _grip_change(phase.name, q[-1], (0.0, 1.0), resting, options)
    trajectory = TaskTrajectory(tuple(segments))
    verdict = verify_task_trajectory(scene, trajectory, phases, options, tolerances, checked)
    durations = {name: end - start for name, (start, end) in trajectory.phase_times().items()}
    return TaskTrajectoryResult(
        ok=verdict.ok,
        reason=verdict.reason,
        message=verdict.message,
        trajectory=trajectory,
        duration_s=trajectory.duration,
        phase_durations=durations,
        max_hand_deviation_m=verdict.max_hand_deviation_m,
        max_velocity_ratio=verdict.max_velocity_ratio,
        max_acceleration_ratio=verdict.max_acceleration_ratio,
        seconds=time.perf_counter() - started,
        uniform_duration_s=uniform,
    )


def _grip_change(phase, q, grip, resting, options: TrajectoryOptions) -> list[TaskSegment]:
    """Hold still at q while the grip ramps (grip = (from, to)) and the contacts settle:
    after the ramp when closing, before it when releasing."""
    ramp = TaskSegment(phase, hold(q, options.grip_ramp), grip, resting)
    squeezing = (1.0, 1.0)
    settle = TaskSegment(phase, hold(q, options.settle), squeezing, resting)
    return [ramp, settle] if grip[1] > grip[0] else [settle, ramp]


def hold(q: np.ndarray, duration: float) -> Trajectory:
    """Standing still at q for `duration` seconds."""
    return Trajectory(PiecewiseBezier.from_segments([Bezier(np.array([q] * 4), duration)]))


def dense_motion(scene: Scene, q: np.ndarray, options: TrajectoryOptions) -> Trajectory:
    """A rest-to-rest motion through the dense joint samples q (n, nq): the C2 spline
    fitted to them at eased times (sample i where the quintic 10 x^3 - 15 x^4 + 6 x^5
    reaches i / n), its control points clamped to the joint limits (the curve stays within
    them), then scaled in time so that its exact peaks meet the limits."""
    count = len(q) - 1
    fractions = np.arange(count + 1) / count
    low, high = np.zeros_like(fractions), np.ones_like(fractions)
    for _ in range(_EASE_BISECTIONS):  # bisection on the quintic, vectorised
        middle = (low + high) / 2
        below = 10 * middle**3 - 15 * middle**4 + 6 * middle**5 < fractions
        low, high = np.where(below, middle, low), np.where(below, high, middle)
    # Clamped like the held phases: a grasp often sits exactly on a limit, where the fit
    # would overshoot it.
    shape = SplineFit((low + high) / 2, q, count).curve(lower=scene.lower, upper=scene.upper)
    scale = time_scale_for(*segment_demand(shape, *limits(scene, options)))
    return Trajectory(shape.time_scaled(scale))


# ---------------------------------------------------------------------------- verification


def verify_task_trajectory(
    scene: Scene,
    trajectory: TaskTrajectory,
    phases: TaskPlan | tuple[Phase, ...],
    options: TrajectoryOptions = TrajectoryOptions(),
    tolerances: TrajectoryTolerances = TrajectoryTolerances(),
    checked: Mapping[Trajectory, TrajectoryVerdict] | None = None,
) -> TrajectoryVerdict:
    """Check a task trajectory against its plan by sampling:

    - its segments follow the plan's phases in order, each starting where the last ended,
      at rest; the grip is 1 in the held phases, 0 in the approach and retreat, and changes
      only while the robot stands still;
    - held phases pass `trajectory.verify_trajectory` against their paths;
    - free phases start and end at their plan's ends; every `sample_step` within the
      limits of position, velocity and acceleration; every `collision_step` no actual
      contact (the hands may touch the cube only while closing and releasing).

    `checked` holds the verdicts of held phases' trajectories that `verify_trajectory`
    already accepted against the same paths, options and tolerances (the build's own, by
    identity): those are not sampled again (a third of the stage's time).
    """
    phases = phases.phases if isinstance(phases, TaskPlan) else tuple(phases)
    names = [s.phase for s in trajectory.segments]
    if [n for i, n in enumerate(names) if i == 0 or names[i - 1] != n] != [p.name for p in phases]:
        return TrajectoryVerdict(False, "phases", f"segments {names} do not follow the plan")
    by_name = {p.name: p for p in phases}
    worst = {"max_velocity_ratio": 0.0, "max_acceleration_ratio": 0.0, "max_hand_deviation_m": 0.0}
    velocity, acceleration = limits(scene, options)
    previous = None
    for index, segment in enumerate(trajectory.segments):
        name, motion = segment.phase, segment.trajectory
        phase = by_name[name]
        where = f"{name} (segment {index})"
        ends = motion.evaluate(np.array([0.0, motion.duration]))
        if previous is not None:
            jump = np.abs(ends[0][0] - previous).max()
            if jump > tolerances.end_tolerance:
                return TrajectoryVerdict(
                    False, "discontinuous", f"{where} starts {jump:.2g} rad off"
                )
        previous = ends[0][1]
        still = max(np.abs(ends[1]).max(), np.abs(ends[2]).max())
        if still > tolerances.end_tolerance:
            return TrajectoryVerdict(False, "endpoints", f"{where} does not start and end at rest")
        if segment.grip != _grip_of(phase, _is_hold(motion), segment.grip):
            return TrajectoryVerdict(False, "grip", f"{where}: grip {segment.grip}")
        if phase.held:
            verdict = (checked or {}).get(motion) or verify_trajectory(
                scene, motion, phase.path, options, tolerances
            )
            if not verdict.ok:
                return TrajectoryVerdict(
                    False, verdict.reason, f"{name}: {verdict.message}", **worst
                )
            _update(worst, verdict)
            continue
        if _is_hold(motion):
            if np.abs(ends[0][0] - phase.path.q[-1 if name == "close" else 0]).max() > (
                tolerances.end_tolerance
            ):
                return TrajectoryVerdict(False, "endpoints", f"{where}: holds off the grasp")
            continue
        endpoint = np.abs(ends[0] - phase.path.q[[0, -1]]).max()
        if endpoint > tolerances.end_tolerance:
            return TrajectoryVerdict(
                False, "endpoints", f"{where} ends {endpoint:.2g} rad from its plan"
            )
        verdict = _verify_free_motion(
            scene, motion, segment, where, velocity, acceleration, tolerances
        )
        if not verdict.ok:
            return verdict
        _update(worst, verdict)
    return TrajectoryVerdict(
        True,
        "ok",
        f"{trajectory.duration:.2f} s within the limits, hands within "
        f"{worst['max_hand_deviation_m'] * 1e3:.2f} mm of the hooks while holding, collision free",
        **worst,
    )


def _verify_free_motion(scene, motion, segment, where, velocity, acceleration, tolerances):
    times = np.append(np.arange(0.0, motion.duration, tolerances.sample_step), motion.duration)
    q, dq, ddq = motion.evaluate(times)
    ratios = {
        "max_velocity_ratio": float((np.abs(dq) / velocity).max()),
        "max_acceleration_ratio": float((np.abs(ddq) / acceleration).max()),
    }
    outside = ~((q >= scene.lower - 1e-9) & (q <= scene.upper + 1e-9)).all(axis=1)
    if outside.any():
        k = int(np.argmax(outside))
        return TrajectoryVerdict(
            False, "joint_limits", f"{where}: outside the limits at t = {times[k]:.3f} s", **ratios
        )
    slack = 1.0 + LIMIT_SLACK
    if ratios["max_velocity_ratio"] > slack:
        return TrajectoryVerdict(False, "velocity", f"{where}: too fast", **ratios)
    if ratios["max_acceleration_ratio"] > slack:
        return TrajectoryVerdict(False, "acceleration", f"{where}: accelerates too hard", **ratios)
    cube = pin.XYZQUATToSE3(segment.cube)
    hands = None if segment.phase in ("close", "release") else 0.0
    coarse = np.append(np.arange(0.0, motion.duration, tolerances.collision_step), motion.duration)
    for t, configuration in zip(coarse, motion.evaluate(coarse)[0]):
        if scene.collides(configuration, cube, 0.0, hands):
            pairs = format_pairs(scene.collision_pairs(configuration, cube, 0.0, hands))
            return TrajectoryVerdict(
                False,
                "collision",
                f"{where}: collision at t = {t:.3f} s: {pairs}",
                collision_time_s=float(t),
                **ratios,
            )
    return TrajectoryVerdict(True, "ok", f"{where} verified", **ratios)


def _grip_of(phase: Phase, holding_still: bool, grip: tuple[float, float]):
    """The grip a segment must have: squeezing while held, open while moving free; only a
    segment that stands still (in the close or the release) may change it."""
    if phase.held:
        return (1.0, 1.0)
    if holding_still and phase.name in ("close", "release"):
        return grip
    return (0.0, 0.0)


def _is_hold(motion: Trajectory) -> bool:
    points = motion.positions.control_points
    return bool(np.all(points == points[0, 0]))


def _update(worst: dict, verdict: TrajectoryVerdict):
    for key in worst:
        value = getattr(verdict, key)
        if not math.isnan(value):
            worst[key] = max(worst[key], value)
