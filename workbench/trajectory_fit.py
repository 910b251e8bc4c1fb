"""The shape of a grasp path's trajectory: a C2 spline fitted as smoothly as the hands allow.

q(t) is a uniform cubic B-spline, stored as a composite of cubic Bezier segments
(`PiecewiseBezier`): C2 everywhere (continuous acceleration for the inverse-dynamics
feed-forward). Its control points are fitted by penalised linear least squares to the
path's waypoints at their parameters (`trajectory_timing`): rows of Bernstein values times
the fixed B-spline-to-Bezier matrix, plus a penalty on the integral of |q''|^2. The first
three and the last three B-spline control points are fixed at the path's end
configurations, which makes q, dq, ddq exactly (q_start, 0, 0) and (q_goal, 0, 0) at the
ends. The curves and the fit are `workbench.curves` (why a spline and why cubic: see there).

Why the penalty is searched: forced through a corner, an unpenalised spline rings; a heavy
penalty rounds the corner too far. `smoothest_fit` takes the largest penalty (decade scan,
then bisection) whose hands stay within `target_deviation` (2 mm) of the hooks of the
interpolated cube, measured by FK at 4 samples per waypoint interval. Rounding the corners
as far as the tolerance allows is what lowers the accelerations there, hence the duration.
The data are the path's joint-space polyline sampled 4 times per waypoint interval (its
hands stay within 0.5 mm of the grasp on planned paths), with two spans per waypoint
interval: with data only at the waypoints, the spline overshoots the planner's sharp
corners by more than 2 mm whatever the penalty.

`fastest_fit` times the fitted shape both ways (`trajectory_timing`) and keeps the faster
that stays within the target deviation.
"""

from __future__ import annotations

import math

import numpy as np

from workbench.curves import SplineFit, segment_demand
from workbench.path import GraspPath
from workbench.scene import Scene
from workbench.trajectory_check import hand_deviations, hooks_of
from workbench.trajectory_motion import CubeMotion, Trajectory
from workbench.trajectory_options import TrajectoryOptions
from workbench.trajectory_timing import profiled_times, time_scale_for


def fastest_fit(
    scene: Scene,
    path: GraspPath,
    parameters: np.ndarray,
    velocity: np.ndarray,
    acceleration: np.ndarray,
    options: TrajectoryOptions,
) -> tuple[Trajectory, float]:
    """The faster of the uniformly and the profiled time-scaled fits that stay within the
    target deviation (else the closer one), and the uniform duration."""
    segments = min(max(4, options.spans_per_waypoint * (len(path) - 1)), options.max_segments)
    unit, shape_deviation = smoothest_fit(scene, parameters, path, segments, options)
    shape = unit.positions
    # Uniform time scaling t = T s: dq scales by 1/T, ddq by 1/T^2.
    uniform_duration = time_scale_for(*segment_demand(shape, velocity, acceleration))
    candidates = [(shape_deviation, unit.time_scaled(uniform_duration))]
    if options.profiled_timing:
        times = profiled_times(shape, parameters, velocity, acceleration, options.turning_share)
        spans = min(
            max(segments, math.ceil(times[-1] / options.knot_spacing)), options.max_segments
        )
        timed, deviation = smoothest_fit(scene, times, path, spans, options)
        scale = time_scale_for(*segment_demand(timed.positions, velocity, acceleration))
        candidates.append((deviation, timed.time_scaled(scale)))
    within = [c for c in candidates if c[0] <= options.target_deviation]
    _, trajectory = (
        min(within, key=lambda c: c[1].duration) if within else min(candidates, key=lambda c: c[0])
    )
    return trajectory, uniform_duration


def smoothest_fit(
    scene: Scene,
    times: np.ndarray,
    path: GraspPath,
    segments: int,
    options: TrajectoryOptions,
) -> tuple[Trajectory, float]:
    """The fit with the largest smoothing (bisection on its logarithm) whose hands stay
    within the target deviation, and that deviation; the least smoothed fit when none does.
    Smoothing rounds the path's corners just as far as the tolerance allows, which lowers
    the accelerations there (hence the duration) and removes the ringing of a spline
    forced through a corner."""

    # Fit to the path's joint-space polyline sampled between waypoints too (its hands stay
    # within a fraction of a millimetre of the grasp): between sparse data a spline forced
    # through a corner overshoots it.
    data_times = _waypoint_samples(times, options.fit_samples)
    data_q = np.stack([np.interp(data_times, times, joint) for joint in path.q.T], axis=1)

    fit = SplineFit(data_times, data_q, segments)
    cube = CubeMotion(times, path.placements)
    samples = _waypoint_samples(times, options.deviation_samples)
    hooks = hooks_of(scene, *cube.frames_at(samples))
    basis = fit.basis(samples)
    coarse = slice(None, None, _COARSE_STRIDE)

    def deviation(control: np.ndarray, rows=slice(None)) -> float:
        q = basis[rows](control)
        return float(hand_deviations(scene, q, hooks[rows]).max())

    def attempt(log_smoothing: float) -> tuple[np.ndarray, float]:
        """The fit's control points and their deviation, or, when too far, a lower bound
        of it: a fit that strays past the target at every `_COARSE_STRIDE`-th sample (most
        of those rounded too far do) is not measured at the others."""
        control = fit.control_points(10.0**log_smoothing, scene.lower, scene.upper)
        bound = deviation(control, coarse)
        if bound > options.target_deviation:
            return control, bound
        return control, deviation(control)

    # The deviation is not monotonic in the smoothing: almost none lets the spline ring
    # between waypoints. So scan the decades from the smoothest down, then bisect below the
    # first that passes.
    tried = []
    for log_smoothing in np.arange(_SMOOTHING_RANGE[1], _SMOOTHING_RANGE[0] - 0.5, -1.0):
        tried.append(attempt(log_smoothing))
        if tried[-1][1] <= options.target_deviation:
            break
    else:  # none within the target: the closest, measured at every sample
        best = min(((c, deviation(c)) for c, _ in tried), key=lambda c: c[1])
        return Trajectory(fit.bezier(best[0]), cube), best[1]
    best = tried[-1]
    low, high = log_smoothing, log_smoothing + 1.0
    for _ in range(options.smoothing_steps if len(tried) > 1 else 0):
        middle = 0.5 * (low + high)
        candidate = attempt(middle)
        if candidate[1] <= options.target_deviation:
            low, best = middle, candidate
        else:
            high = middle
    return Trajectory(fit.bezier(best[0]), cube), best[1]


_COARSE_STRIDE = 8
"""Every how many deviation samples a fit is measured first (`smoothest_fit`)."""
_SMOOTHING_RANGE = (-12.0, 0.0)
"""log10 of the smoothing weights searched: from a bare tie-breaker (interpolation) to a
penalty that dominates any path's residuals (in s on [0, 1] as in seconds)."""


def _waypoint_samples(times: np.ndarray, per_interval: int) -> np.ndarray:
    """`per_interval` evenly spaced times in each waypoint interval, and the last time."""
    fractions = np.arange(per_interval) / per_interval
    inner = times[:-1, None] + fractions * np.diff(times)[:, None]
    return np.concatenate([inner.reshape(-1), times[-1:]])
