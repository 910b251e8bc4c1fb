"""How fast a fitted shape may go along its path: the waypoints' times and the time scales.

Waypoint parameters: the limit-normalised path length L (sum of max_j |dq_j| / v_j over
the waypoint steps), eased in and out the way the spline starts (like t^3: speed growing
as L^(2/3)), normalised to [0, 1] (`eased_times`). The cube's placement is interpolated on
SE3 between the path's placements at the same parameters.

1. Uniform time scaling (the baseline): the shape Q(s) fitted on [0, 1], t = T s with the
   smallest T meeting both limits exactly (dq scales by 1/T, ddq by 1/T^2: `time_scale_for`
   of the shape's exact peaks, `curves.segment_demand`).
2. Profiled (non-uniform) time scaling (`profiled_times`), kept when faster (it always was
   in the tests): a phase-plane speed profile along Q(s) (velocity limits, a share of the
   acceleration limit for turning, the rest for speeding up and slowing down; forward and
   backward passes) gives each waypoint a time; the spline is refitted directly in time
   (knots every 20 ms, penalty searched again), then uniformly scaled so that its exact
   peak demand is the limit. The motion slows only where the path turns. On the test path
   (up 8 cm, 10 cm away, down): 2.6 s against 8.5 s for uniform scaling; on planned paths
   of the default scenario 2.5-3x faster too.
"""

from __future__ import annotations

import math

import numpy as np

from workbench.curves import PiecewiseBezier

_PROFILE_POINTS = 16
"""Grid points per spline segment of the phase-plane time profile (`profiled_times`): its
corners are smoothed by the spline fitted to it, and the exact time scaling after that
restores the limits, so it only needs to follow how the limits' demand varies along a
segment."""


def eased_times(q: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray) -> np.ndarray:
    """Waypoint times at full speed along the limit-normalised length L (seconds at the
    velocity limit), easing in and out as the fitted spline can: it starts at rest with
    zero acceleration (like t^3), so the length covered must grow like t^3 too, i.e. the
    speed like L^(2/3), up to full speed at L_r = v / (2 a) (where a constant-acceleration
    ramp would reach it). Exact integral of dL / speed, mirrored for the end."""
    steps = np.maximum(np.abs(np.diff(q, axis=0) / velocity).max(axis=1), 1e-9)
    length = np.concatenate([[0.0], np.cumsum(steps)])
    ramp = 0.5 / float(np.min(acceleration / velocity))

    def from_rest(covered: np.ndarray) -> np.ndarray:
        easing = 3.0 * ramp ** (2.0 / 3.0) * np.cbrt(np.minimum(covered, ramp))
        return easing + np.maximum(covered - ramp, 0.0)

    total = length[-1]
    half = 2.0 * from_rest(np.array(0.5 * total))
    return np.where(length <= 0.5 * total, from_rest(length), half - from_rest(total - length))


def profiled_times(
    shape: PiecewiseBezier,
    parameters: np.ndarray,
    velocity: np.ndarray,
    acceleration: np.ndarray,
    turning_share: float,
) -> np.ndarray:
    """Waypoint times from a speed profile along the fitted shape Q(s), s in [0, 1].

    With x = (ds/dt)^2, dq = Q' sqrt(x) and ddq = Q'' x + Q' x' / 2. The profile caps x by
    the velocity limits and by the turning term (|Q''| x <= share * a), then bounds its
    slope forwards and backwards by what the acceleration limits leave after turning
    (|Q'| |x'| / 2 <= a - |Q''| x), from rest to rest: the classic phase-plane profile,
    computed on a grid of `_PROFILE_POINTS` per segment. Its corners are not C2; the spline fitted
    to these times smooths them, and the exact time scaling after it restores the limits.
    """
    grid = np.linspace(0.0, 1.0, _PROFILE_POINTS * len(shape.segments) + 1)
    step = grid[1] - grid[0]
    slope = np.abs(shape.derivative(1)(grid))
    turn = np.abs(shape.derivative(2)(grid))
    with np.errstate(divide="ignore"):
        ceiling = np.minimum((velocity / slope) ** 2, turning_share * acceleration / turn).min(
            axis=1
        )
        ceiling[[0, -1]] = 0.0  # from rest, to rest
    x = _phase_plane_passes(ceiling, acceleration, turn, slope, step)
    speed = np.sqrt(x)
    # Constant ds/dt acceleration between grid points: dt = 2 ds / (w_k + w_k+1).
    clock = np.concatenate(
        [[0.0], np.cumsum(2.0 * step / np.maximum(speed[:-1] + speed[1:], 1e-12))]
    )
    return np.interp(parameters, grid, clock)


def _phase_plane_passes(ceiling, acceleration, turn, slope, step) -> np.ndarray:
    """The forward and backward passes of `profiled_times` over the grid:
    x[k+1] = min(x[k+1], x[k] + rise_k(x[k])), then x[k-1] = min(x[k-1], x[k] + rise_k(x[k])),
    with rise_k(x) = 2 step min_j max(a_j - |Q''_kj| x, 0) / |Q'_kj| (NaN, from 0 / 0, as
    np.min gives it: that point then bounds nothing).

    Computed exactly so (the same operations on the same numbers), but where a pass leaves
    x[k] at its bound, x[k] + rise_k(x[k]) comes from one NumPy evaluation for all k at
    once; only the stretches that a pass lowers (speeding up, slowing down) are walked
    point by point, on plain floats (on the default carry: 16 ms against 43)."""

    def rises(x: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.maximum(acceleration - turn * x[:, None], 0.0)
            return 2.0 * step * np.min(room / slope, axis=1)

    # One point: plain floats, three times faster than NumPy on 15 joints.
    bounds, turns, slopes = acceleration.tolist(), turn.tolist(), slope.tolist()

    def rise(k: int, x: float) -> float:
        least = math.inf
        for limit, bend, gradient in zip(bounds, turns[k], slopes[k]):
            room = limit - bend * x
            if room < 0.0:
                room = 0.0
            if gradient == 0.0:  # a joint standing still here: no bound, or 0 / 0
                if room > 0.0:
                    continue
                return math.nan
            value = room / gradient
            if value != value:
                return math.nan
            if value < least:
                least = value
        return 2.0 * step * least

    def one_pass(bound: np.ndarray, order: range, toward: int) -> np.ndarray:
        x = bound.copy()
        reach = bound + rises(bound)  # x[k] + rise_k(x[k]) where x[k] is at its bound
        lowers = np.zeros(len(bound), dtype=bool)
        targets = np.arange(len(bound)) + toward
        inside = (targets >= 0) & (targets < len(bound))
        lowers[inside] = reach[inside] < bound[targets[inside]]
        at_bound = True
        for k in order:
            if at_bound:
                if not lowers[k]:
                    continue
                value = reach[k]
            else:
                value = x[k] + rise(k, float(x[k]))
            at_bound = not value < x[k + toward]
            if not at_bound:
                x[k + toward] = value
        return x

    forward = one_pass(np.asarray(ceiling, dtype=float), range(len(ceiling) - 1), 1)
    return one_pass(forward, range(len(ceiling) - 1, 0, -1), -1)


def time_scale_for(peak_velocity: np.ndarray, peak_acceleration: np.ndarray) -> float:
    """The time scale that brings the peaks (`segment_demand`) of a curve exactly to the limits
    (a hair slower, so that rounding never lands above them)."""
    return (1.0 + 1e-9) * max(float(peak_velocity.max()), math.sqrt(float(peak_acceleration.max())))
