"""Timed trajectories: a verified grasp-constrained `GraspPath` -> q(t), dq(t), ddq(t) and cube(t).

`build_trajectory` fits a C2 spline to the path as smoothly as the hands on the hooks
allow (`trajectory_fit`), times it as fast as the joint velocity and acceleration limits
allow, exactly rather than at samples (`trajectory_timing`), and returns it only with
`verify_trajectory`'s verdict (`trajectory_check`). Where the fit's rounding crosses a
joint limit or comes too close to an obstacle, it fits closer, then with twice the knots,
and as a last resort stops at every verified waypoint (`through_waypoints`), so that a
verified path always gets a verified trajectory.

The pieces, one idea each: `trajectory_motion` (the `Trajectory` and `CubeMotion` data),
`trajectory_options` (options, tolerances, verdicts, results, limits), `trajectory_fit`,
`trajectory_timing`, `trajectory_check`, `trajectory_joint` (`joint_motion`, the
approach's and the retreat's straight joint motions). Their public names are imported
from here as before.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pinocchio as pin

from workbench.path import GraspPath
from workbench.scene import Scene
from workbench.trajectory_check import verify_trajectory
from workbench.trajectory_fit import fastest_fit
from workbench.trajectory_joint import joint_motion
from workbench.trajectory_motion import CubeMotion, Trajectory
from workbench.trajectory_options import (
    CONTROL_STEP_S,
    LIMIT_SLACK,
    REASONS,
    TrajectoryOptions,
    TrajectoryResult,
    TrajectoryTolerances,
    TrajectoryVerdict,
    limits,
)
from workbench.trajectory_timing import eased_times, time_scale_for

__all__ = [
    "CONTROL_STEP_S",
    "LIMIT_SLACK",
    "REASONS",
    "CubeMotion",
    "Trajectory",
    "TrajectoryOptions",
    "TrajectoryResult",
    "TrajectoryTolerances",
    "TrajectoryVerdict",
    "build_trajectory",
    "joint_motion",
    "limits",
    "through_waypoints",
    "time_scale_for",
    "verify_trajectory",
]


# ---------------------------------------------------------------------------- building


def build_trajectory(
    scene: Scene,
    path: GraspPath,
    options: TrajectoryOptions = TrajectoryOptions(),
    tolerances: TrajectoryTolerances = TrajectoryTolerances(),
) -> TrajectoryResult:
    """A timed C2 trajectory through the path's waypoints, as fast as the limits allow,
    checked by `verify_trajectory` (see the module's docstring for the method)."""
    started = time.perf_counter()
    problem = _path_problem(scene, path)
    if problem is not None:
        return TrajectoryResult(False, "bad_path", problem, None, seconds=_since(started))
    velocity, acceleration = limits(scene, options)
    q = path.q
    eased = eased_times(q, velocity, acceleration)
    parameters = eased / eased[-1]

    # Where the path runs along a joint limit or close by an obstacle, the rounding that
    # the target deviation allows can cross it: fit closer to the path (then with twice the
    # knots) and check again; as a last resort, stop at every verified waypoint, so that a
    # verified path always gets a verified trajectory.
    for refits, fit_options in enumerate(_refits(options)):
        trajectory, uniform_duration = fastest_fit(
            scene, path, parameters, velocity, acceleration, fit_options
        )
        verdict = verify_trajectory(scene, trajectory, path, options, tolerances)
        fit = f"refitted {refits}" if refits else "fitted"
        if verdict.ok:
            break
    else:
        through = through_waypoints(scene, path, options)
        checked = verify_trajectory(scene, through, path, options, tolerances)
        if checked.ok:
            why = verdict.message
            trajectory = through
            verdict = dataclasses.replace(
                checked, message=f"{checked.message} (stopping at each waypoint: every fit {why})"
            )
            fit = "through_waypoints"
    return TrajectoryResult(
        ok=verdict.ok,
        reason=verdict.reason,
        message=verdict.message,
        trajectory=trajectory,
        duration_s=trajectory.duration,
        max_hand_deviation_m=verdict.max_hand_deviation_m,
        max_velocity_ratio=verdict.max_velocity_ratio,
        max_acceleration_ratio=verdict.max_acceleration_ratio,
        seconds=_since(started),
        segments=len(trajectory.positions.segments),
        uniform_duration_s=uniform_duration,
        fit=fit,
    )


def _refits(options: TrajectoryOptions) -> list[TrajectoryOptions]:
    """The fits tried in turn: as asked, then a third and a ninth of the target deviation,
    then that with twice the knots."""
    closer = [
        dataclasses.replace(options, target_deviation=options.target_deviation / 3**k)
        for k in range(3)
    ]
    doubled = dataclasses.replace(closer[-1], spans_per_waypoint=2 * options.spans_per_waypoint)
    return [*closer, doubled]


def through_waypoints(scene: Scene, path: GraspPath, options: TrajectoryOptions) -> Trajectory:
    """The path's own joint polyline, stopping at every waypoint (`joint_motion`), the cube
    interpolated along each leg as the joints are (the leg's quintic): what the planner
    verified, the motion between waypoints included, at the cost of time."""
    motion = joint_motion(scene, path.q[0], path.q[-1], options, via=path.q[1:-1])
    if len(motion.positions.segments) != len(path) - 1:
        return motion  # a waypoint repeated: no cube motion to time; the check refuses it
    fractions = np.linspace(0.0, 1.0, _THROUGH_CUBE_SAMPLES + 1)[:-1]
    eased = 10 * fractions**3 - 15 * fractions**4 + 6 * fractions**5
    breaks = motion.positions.breakpoints
    times, placements = [], []
    for index, (a, b) in enumerate(zip(path.placements, path.placements[1:])):
        twist = pin.log6(a.actInv(b)).vector
        times.extend(breaks[index] + fractions * (breaks[index + 1] - breaks[index]))
        placements.extend(a * pin.exp6(s * twist) for s in eased)
    times.append(breaks[-1])
    placements.append(path.placements[-1])
    return Trajectory(motion.positions, CubeMotion(np.array(times), tuple(placements)))


_THROUGH_CUBE_SAMPLES = 16
"""Cube placements per leg of `through_waypoints` (linear in time between them, the
quintic's parameter within a fraction of a per cent of the leg)."""


def _path_problem(scene: Scene, path: GraspPath) -> str | None:
    if len(path) < 2:
        return f"a path needs at least two waypoints, got {len(path)}"
    if path.q.shape[1] != scene.model.nv:
        return f"path configurations have {path.q.shape[1]} joints, the robot {scene.model.nv}"
    if not np.all(np.isfinite(path.q)):
        return "the path has non-finite configurations"
    if not np.any(np.abs(path.q[-1] - path.q[0]) > 0) and len(path) == 2:
        return "the path does not move"
    return None


def _since(started: float) -> float:
    return time.perf_counter() - started
