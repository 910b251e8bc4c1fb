"""Timed trajectories: a verified grasp-constrained `Path` -> q(t), dq(t), ddq(t) and cube(t).

The curve
---------
q(t) is a uniform cubic B-spline, stored as a composite of cubic Bezier segments
(`PiecewiseBezier`): C2 everywhere (continuous acceleration for the inverse-dynamics
feed-forward). Its control points are fitted by penalised linear least squares to the
path's waypoints at their parameters (below): rows of Bernstein values times the fixed
B-spline-to-Bezier matrix, plus a penalty on the integral of |q''|^2. The first three and
the last three B-spline control points are fixed at the path's end configurations, which
makes q, dq, ddq exactly (q_start, 0, 0) and (q_goal, 0, 0) at the ends.

The curves and the fit are `workbench.curves` (why a spline and why cubic: see there).

Why the penalty is searched: forced through a corner, an unpenalised spline rings; a heavy
penalty rounds the corner too far. The builder takes the largest penalty (decade scan, then
bisection) whose hands stay within `target_deviation` (2 mm) of the hooks of the
interpolated cube, measured by FK at 4 samples per waypoint interval. Rounding the corners
as far as the tolerance allows is what lowers the accelerations there, hence the duration.
The data are the path's joint-space polyline sampled 4 times per waypoint interval (its
hands stay within 0.5 mm of the grasp on planned paths), with two spans per waypoint
interval: with data only at the waypoints, the spline overshoots the planner's sharp
corners by more than 2 mm whatever the penalty.

The builder meets the limits exactly, not at samples (`curves.segment_demand`).

The timing
----------
Waypoint parameters: the limit-normalised path length L (sum of max_j |dq_j| / v_j over
the waypoint steps), eased in and out the way the spline starts (like t^3: speed growing
as L^(2/3)), normalised to [0, 1]. The cube's placement is interpolated on SE3 between the
path's placements at the same parameters.

1. Uniform time scaling (the baseline): the shape Q(s) fitted on [0, 1], t = T s with the
   smallest T meeting both limits exactly (dq scales by 1/T, ddq by 1/T^2).
2. Profiled (non-uniform) time scaling, kept when faster (it always was in the tests):
   a phase-plane speed profile along Q(s) (velocity limits, a share of the acceleration
   limit for turning, the rest for speeding up and slowing down; forward and backward
   passes) gives each waypoint a time; the spline is refitted directly in time (knots every
   20 ms, penalty searched again), then uniformly scaled so that its exact peak demand is
   the limit. The motion slows only where the path turns. On the test path (up 8 cm, 10 cm
   away, down): 2.6 s against 8.5 s for uniform scaling; on planned paths of the default
   scenario 2.5-3x faster too.

`joint_motion` builds the approach/retreat motions in joint space: rest-to-rest quintic
Bezier legs (triple end control points) whose durations follow from the limits in closed
form. `verify_trajectory` checks any `Trajectory` against a path by sampling alone.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from threadpoolctl import threadpool_limits

from workbench.curves import Bezier, PiecewiseBezier, SplineFit, bernstein, segment_demand
from workbench.frame_positions import FramePositions
from workbench.options import AT_LEAST_ONE, NON_NEGATIVE, POSITIVE, Range, check_ranges
from workbench.path import Path
from workbench.quaternions import quaternions_of, rotation_matrices
from workbench.scene import Scene, format_pairs

LIMIT_SLACK = 1e-6
"""The share by which a trajectory may exceed a velocity or acceleration limit and still
pass its check: the exact time scaling meets the limits to rounding, not below them."""
_CUBE_END_TOLERANCE = 1e-6
"""How far (m, rad: the largest component of the SE3 log) the trajectory's cube may start
and end from the path's first and last placements."""
_PROFILE_POINTS = 16
"""Grid points per spline segment of the phase-plane time profile (`_profiled_times`): its
corners are smoothed by the spline fitted to it, and the exact time scaling after that
restores the limits, so it only needs to follow how the limits' demand varies along a
segment."""
CONTROL_STEP_S = 1e-3
"""The controller's time step (s): where the trajectory is sampled, and how long a motion
that does not move holds still."""

REASONS = (
    "ok",
    "bad_path",
    "endpoints",
    "joint_limits",
    "velocity",
    "acceleration",
    "off_grasp",
    "off_path",
    "collision",
)


# ---------------------------------------------------------------------------- cube and trajectory


@dataclass(frozen=True, eq=False)
class CubeMotion:
    """The cube's placement in time: the path's placements at strictly increasing times,
    interpolated on SE3 between consecutive ones (pinocchio's exp6 of the log6 twist)."""

    times: np.ndarray
    placements: tuple[pin.SE3, ...]

    def __post_init__(self):
        times = np.asarray(self.times, dtype=float).reshape(-1)
        if len(times) != len(self.placements) or len(times) < 2:
            raise ValueError("need at least two placements, one time each")
        if not np.all(np.diff(times) > 0):
            raise ValueError("placement times must increase strictly")
        twists = np.array(
            [pin.log6(a.actInv(b)).vector for a, b in zip(self.placements, self.placements[1:])]
        )
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "placements", tuple(p.copy() for p in self.placements))
        object.__setattr__(self, "_twists", twists)
        object.__setattr__(self, "_rotations", np.array([p.rotation for p in self.placements]))
        object.__setattr__(
            self, "_translations", np.array([p.translation for p in self.placements])
        )

    def frames_at(self, t) -> tuple[np.ndarray, np.ndarray]:
        """(k, 3, 3) rotations and (k, 3) positions of the cube at (k,) times t (clipped to
        the first and last times): `placements_at`, all at once (`_exp6`)."""
        times = self.times
        t = np.clip(np.asarray(t, dtype=float).reshape(-1), times[0], times[-1])
        index = np.minimum(np.searchsorted(times, t, side="right") - 1, len(times) - 2)
        alpha = (t - times[index]) / (times[index + 1] - times[index])
        rotation, translation = _exp6(alpha[:, None] * self._twists[index])
        start = self._rotations[index]
        return start @ rotation, self._translations[index] + np.einsum(
            "kab,kb->ka", start, translation
        )

    def placements_at(self, t) -> list[pin.SE3]:
        """The cube's placements at times t (clipped to the first and last times):
        pinocchio's interpolation ``placements[i] * exp6(alpha * log6(...))``."""
        return [pin.SE3(r, p) for r, p in zip(*self.frames_at(t))]

    def xyzquat(self, t) -> np.ndarray:
        """(k, 7) x, y, z, qx, qy, qz, qw at (k,) times; (7,) for a scalar time."""
        rotations, positions = self.frames_at(t)
        rows = np.concatenate([positions, quaternions_of(rotations)], axis=1)
        return rows[0] if np.ndim(t) == 0 else rows

    def time_scaled(self, factor: float) -> CubeMotion:
        return CubeMotion(self.times[0] + factor * (self.times - self.times[0]), self.placements)


def _exp6(twists: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(k, 3, 3) rotations and (k, 3) translations of pinocchio's `exp6` of (k, 6) twists
    (linear, angular): R = I + A K + B K^2, t = (I + B K + C K^2) v with K = [w]x,
    A = sin(th) / th, B = (1 - cos(th)) / th^2, C = (th - sin(th)) / th^3 (their series
    below 1e-4 rad, where the last terms are below 1e-18). Checked against pinocchio in
    tests/test_trajectory.py."""
    linear, angular = twists[:, :3], twists[:, 3:]
    theta = np.linalg.norm(angular, axis=1)
    small = theta < 1e-4
    safe = np.where(small, 1.0, theta)
    square = theta**2
    a = np.where(small, 1.0 - square / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - square / 24.0, (1.0 - np.cos(safe)) / safe**2)
    c = np.where(small, 1.0 / 6.0 - square / 120.0, (safe - np.sin(safe)) / safe**3)
    x, y, z = angular.T
    zero = np.zeros_like(x)
    k = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], axis=1).reshape(-1, 3, 3)
    k2 = k @ k
    eye = np.eye(3)
    rotation = eye + a[:, None, None] * k + b[:, None, None] * k2
    v = eye + b[:, None, None] * k + c[:, None, None] * k2
    return rotation, np.einsum("kab,kb->ka", v, linear)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """q(t) on [0, duration] (a piecewise Bezier starting at t = 0), and the cube's motion
    along it when it carries the cube (None for free motions of the arms).

    The interface the controller uses: `duration`, `evaluate(t)`, `cube_placements(t)`.
    """

    positions: PiecewiseBezier
    cube: CubeMotion | None = None

    def __post_init__(self):
        if abs(self.positions.start) > 0:
            raise ValueError("a trajectory starts at t = 0")
        degree = self.positions.degree
        object.__setattr__(self, "_breaks", self.positions.breakpoints)
        object.__setattr__(self, "_spans", np.diff(self.positions.breakpoints))
        # Plain-float copies for the scalar path (bisect and float arithmetic beat numpy's
        # per-call overhead on a single time: 6 us against 19 us per call, measured).
        object.__setattr__(self, "_break_list", self.positions.breakpoints.tolist())
        object.__setattr__(self, "_binomial", [math.comb(degree, i) for i in range(degree + 1)])

    @property
    def _stacked(self) -> np.ndarray:
        """q, dq and ddq raised to one degree and stacked: one basis and one product per
        `evaluate`. Made on first use (the fit's attempts only ever ask for q)."""
        stacked = self.__dict__.get("_stacked_points")
        if stacked is None:
            degree = self.positions.degree
            parts = [self.positions.derivative(order).elevated(degree) for order in range(3)]
            stacked = np.concatenate([p.control_points for p in parts], axis=2)
            object.__setattr__(self, "_stacked_points", stacked)
        return stacked

    @property
    def duration(self) -> float:
        return self.positions.end

    @property
    def nq(self) -> int:
        return self.positions.dimension

    def evaluate(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, dq, ddq) at times t clipped to [0, duration]: each (k, nq) for (k,) times,
        (nq,) for a scalar."""
        if np.ndim(t) == 0:
            breaks = self._break_list
            t = min(max(float(t), 0.0), breaks[-1])
            i = min(bisect.bisect_right(breaks, t) - 1, len(breaks) - 2)
            s = (t - breaks[i]) / (breaks[i + 1] - breaks[i])
            r = 1.0 - s
            n = len(self._binomial) - 1
            basis = [c * s**k * r ** (n - k) for k, c in enumerate(self._binomial)]
            values = np.dot(basis, self._stacked[i])
        else:
            breaks, spans = self._breaks, self._spans
            t = np.clip(np.asarray(t, dtype=float).reshape(-1), 0.0, breaks[-1])
            index = np.minimum(np.searchsorted(breaks, t, side="right") - 1, len(spans) - 1)
            s = (t - breaks[index]) / spans[index]
            basis = bernstein(self._stacked.shape[1] - 1, s)
            values = np.einsum("kb,kbd->kd", basis, self._stacked[index])
        nq = self.nq
        return values[..., :nq], values[..., nq : 2 * nq], values[..., 2 * nq :]

    def cube_placements(self, t) -> np.ndarray | None:
        """(k, 7) cube placements (x, y, z, qx, qy, qz, qw) at (k,) times, (7,) for a
        scalar; None when the trajectory carries no cube."""
        return None if self.cube is None else self.cube.xyzquat(t)

    def time_scaled(self, factor: float) -> Trajectory:
        """The same motion `factor` times slower (factor > 1) or faster (factor < 1)."""
        if not factor > 0:
            raise ValueError(f"time scale must be positive, got {factor}")
        cube = None if self.cube is None else self.cube.time_scaled(factor)
        return Trajectory(self.positions.time_scaled(factor), cube)


# ---------------------------------------------------------------------------- options, results


@dataclass(frozen=True)
class TrajectoryOptions:
    """How the timed trajectory is built: the limits it is timed to, and the fit.

    Like every options class, its fields carry no unit in their names (``--set`` names
    them); each one's docstring says its unit. Results and reports, which travel as JSON
    without docstrings, say theirs in the name (`TrajectoryResult.duration_s`)."""

    velocity_scale: float = 1.0
    """Fraction of the URDF joint velocity limits to use: < 1 slows the motion down."""
    acceleration_scale: float = 1.0
    """Fraction of the robot profile's joint acceleration limits to use (URDFs give none)."""
    target_deviation: float = 0.002
    """The builder adds segments until the hands stay this close to the hooks (m)."""
    max_segments: int = 2000
    """Most segments the builder may add."""
    profiled_timing: bool = True
    """Try the non-uniform time scaling (speed profile along the path) and keep it when it
    is faster than uniform time scaling and as close to the path; False: uniform only."""
    turning_share: float = 0.7
    """Share of the acceleration limit the speed profile gives to following the path's
    turns; the rest is left for speeding up and slowing down along it."""
    knot_spacing: float = 0.02
    """Time between knots of the profiled fit (s): fine enough to follow the profile."""
    smoothing_steps: int = 4
    """Bisection steps on the smoothing weight within a decade (each a fit and a deviation
    measurement)."""
    spans_per_waypoint: int = 2
    """Spline spans per waypoint interval of the shape Q(s)."""
    fit_samples: int = 4
    """Points per waypoint interval of the path's joint-space polyline that the spline fits."""
    deviation_samples: int = 4
    """Samples per waypoint interval where the builder measures the hands."""
    grip_ramp: float = 0.3
    """Time (s) for the grip to ramp up (after closing) or down (before releasing) in a task."""
    settle: float = 0.2
    """Hold (s), squeezing, before lifting and before releasing, for the contacts to settle."""

    def __post_init__(self) -> None:
        check_ranges(
            self,
            acceleration_scale=Range(0.0, 1.0, low_open=True),
            velocity_scale=Range(0.0, 1.0, low_open=True),
            target_deviation=POSITIVE,
            max_segments=Range(4),
            turning_share=Range(0.0, 1.0, low_open=True, high_open=True),
            knot_spacing=POSITIVE,
            smoothing_steps=NON_NEGATIVE,
            spans_per_waypoint=AT_LEAST_ONE,
            fit_samples=AT_LEAST_ONE,
            deviation_samples=AT_LEAST_ONE,
            grip_ramp=POSITIVE,
            settle=POSITIVE,
        )


@dataclass(frozen=True)
class TrajectoryTolerances:
    """What `verify_trajectory` accepts, and how finely it looks."""

    max_deviation: float = 0.005
    """Largest distance (m) of a hand from its hook while the cube is held."""
    sample_step: float = CONTROL_STEP_S
    """Time step (s) at which limits and hands are sampled (the controller's)."""
    collision_step: float = 0.01
    """Time step (s) of the collision checks."""
    check_collisions: bool = True
    """Check the trajectory against the table, the obstacles and the robot itself."""
    clearance: float = 0.001
    """Clearance (m) the trajectory keeps from the table and obstacles: half the planner's
    (the fit's rounding may take the rest), and room for the controller's tracking error
    (~2 mrad, a millimetre at the hands), which pybullet would count as a touch."""
    path_tolerance: float = 1e-3
    """How far the cube's interpolated centre may stray from the path's polyline (m)."""
    end_tolerance: float = 1e-8
    """Endpoint position (rad), velocity and acceleration tolerance."""

    def __post_init__(self) -> None:
        check_ranges(
            self,
            max_deviation=POSITIVE,
            sample_step=POSITIVE,
            collision_step=POSITIVE,
            clearance=NON_NEGATIVE,
            path_tolerance=POSITIVE,
            end_tolerance=POSITIVE,
        )


@dataclass(frozen=True)
class TrajectoryVerdict:
    """The independent check of a trajectory against its path."""

    ok: bool
    reason: str
    message: str
    max_hand_deviation_m: float = math.nan
    max_velocity_ratio: float = math.nan
    max_acceleration_ratio: float = math.nan
    collision_time_s: float | None = None


@dataclass(frozen=True)
class TrajectoryResult:
    """The outcome of `build_trajectory`: `ok` only when `verify_trajectory` accepted it.
    The ratios are peaks of |dq_j| / v_j and |ddq_j| / a_j over time and joints, against
    the limits in force (URDF velocity limits times `velocity_scale`)."""

    ok: bool
    reason: str
    """One of REASONS."""
    message: str
    trajectory: Trajectory | None = field(repr=False)
    duration_s: float = math.nan
    max_hand_deviation_m: float = math.nan
    max_velocity_ratio: float = math.nan
    max_acceleration_ratio: float = math.nan
    seconds: float = 0.0
    segments: int = 0
    uniform_duration_s: float = math.nan
    """The duration that uniform time scaling of the first timing would have needed."""

    def figures(self) -> dict:
        """The trajectory's duration, its peaks against the limits, the build's time."""
        return {
            "seconds": self.seconds,
            "duration_s": self.duration_s,
            "segments": self.segments,
            "uniform_duration_s": self.uniform_duration_s,
            "max_hand_deviation_m": self.max_hand_deviation_m,
            "max_velocity_ratio": self.max_velocity_ratio,
            "max_acceleration_ratio": self.max_acceleration_ratio,
        }


def limits(scene: Scene, options: TrajectoryOptions) -> tuple[np.ndarray, np.ndarray]:
    """The joint velocity and acceleration limits in force (rad/s, rad/s^2)."""
    velocity = np.asarray(scene.model.velocityLimit, dtype=float) * options.velocity_scale
    acceleration = scene.acceleration_limit * options.acceleration_scale
    if not (np.all(velocity > 0) and np.all(acceleration > 0)):
        raise ValueError("velocity and acceleration limits must be positive")
    return velocity, acceleration


# ---------------------------------------------------------------------------- fitting


def _smoothest_fit(
    scene: Scene,
    times: np.ndarray,
    path: Path,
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
    hooks = _hooks(scene, *cube.frames_at(samples))
    hands = _hand_positions(scene)

    def deviation(trajectory: Trajectory, rows=slice(None)) -> float:
        q = trajectory.positions(samples[rows])
        return float(_hand_deviations(hands, q, hooks[rows]).max())

    def attempt(log_smoothing: float) -> tuple[Trajectory, float]:
        """The fit and its deviation, or, when too far, a lower bound of it: a fit that
        strays past the target at every `_COARSE_STRIDE`-th sample (most of those rounded
        too far do) is not measured at the others."""
        trajectory = Trajectory(fit.curve(10.0**log_smoothing, scene.lower, scene.upper), cube)
        bound = deviation(trajectory, slice(None, None, _COARSE_STRIDE))
        if bound > options.target_deviation:
            return trajectory, bound
        return trajectory, deviation(trajectory)

    # The deviation is not monotonic in the smoothing: almost none lets the spline ring
    # between waypoints. So scan the decades from the smoothest down, then bisect below the
    # first that passes.
    tried = []
    for log_smoothing in np.arange(_SMOOTHING_RANGE[1], _SMOOTHING_RANGE[0] - 0.5, -1.0):
        tried.append(attempt(log_smoothing))
        if tried[-1][1] <= options.target_deviation:
            break
    else:  # none within the target: the closest, measured at every sample
        return min(((t, deviation(t)) for t, _ in tried), key=lambda t: t[1])
    best = tried[-1]
    low, high = log_smoothing, log_smoothing + 1.0
    for _ in range(options.smoothing_steps if len(tried) > 1 else 0):
        middle = 0.5 * (low + high)
        candidate = attempt(middle)
        if candidate[1] <= options.target_deviation:
            low, best = middle, candidate
        else:
            high = middle
    return best


_COARSE_STRIDE = 8
"""Every how many deviation samples a fit is measured first (`_smoothest_fit`)."""
_SMOOTHING_RANGE = (-12.0, 0.0)
"""log10 of the smoothing weights searched: from a bare tie-breaker (interpolation) to a
penalty that dominates any path's residuals (in s on [0, 1] as in seconds)."""


def _eased_times(q: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray) -> np.ndarray:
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


def _profiled_times(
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
    """The forward and backward passes of `_profiled_times` over the grid:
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


# ---------------------------------------------------------------------------- hands and checks


def _hooks(scene: Scene, rotations: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """(k, 2, 3) positions of the left and right hooks of the cube at (k, 3, 3) rotations
    and (k, 3) centres."""
    offsets = np.array([o.translation for o in scene.hook_offsets])  # in the cube's frame
    return centres[:, None, :] + np.einsum("kab,hb->kha", rotations, offsets)


def _hand_positions(scene: Scene) -> FramePositions:
    """The hand frames' positions at many configurations at once (`frame_positions`)."""
    return FramePositions(scene.model, scene.hand_ids, scene.pin_q)


def _hand_deviations(hand_positions: FramePositions, q: np.ndarray, hooks: np.ndarray):
    """(k,) distance (m) of the farther hand from its hook, for each q and (2, 3) hooks."""
    hands = hand_positions(q)
    return np.linalg.norm(hands - hooks, axis=2).max(axis=1).reshape(len(q))


def _waypoint_samples(times: np.ndarray, per_interval: int) -> np.ndarray:
    """`per_interval` evenly spaced times in each waypoint interval, and the last time."""
    fractions = np.arange(per_interval) / per_interval
    inner = times[:-1, None] + fractions * np.diff(times)[:, None]
    return np.concatenate([inner.reshape(-1), times[-1:]])


def _path_problem(scene: Scene, path: Path) -> str | None:
    if len(path) < 2:
        return f"a path needs at least two waypoints, got {len(path)}"
    if path.q.shape[1] != scene.model.nv:
        return f"path configurations have {path.q.shape[1]} joints, the robot {scene.model.nv}"
    if not np.all(np.isfinite(path.q)):
        return "the path has non-finite configurations"
    if not np.any(np.abs(path.q[-1] - path.q[0]) > 0) and len(path) == 2:
        return "the path does not move"
    return None


# ---------------------------------------------------------------------------- building


def build_trajectory(
    scene: Scene,
    path: Path,
    options: TrajectoryOptions = TrajectoryOptions(),
    tolerances: TrajectoryTolerances = TrajectoryTolerances(),
    *,
    one_blas_thread_already: bool = False,
) -> TrajectoryResult:
    """A timed C2 trajectory through the path's waypoints, as fast as the limits allow,
    checked by `verify_trajectory` (see the module's docstring for the method).

    `one_blas_thread_already`: the caller already runs under ``threadpool_limits(1,
    "blas")`` (`build_task_trajectory` does, around all its phases): entering it again costs
    threadpoolctl's scan of the loaded libraries, 1-4 ms each time."""
    if one_blas_thread_already:
        return _build_trajectory(scene, path, options, tolerances)
    # One BLAS thread: on two cores OpenBLAS's threads make these few-hundred-unknown
    # solves 10x slower (measured: a 300x300 Cholesky 115 ms with 2 threads, 1.2 ms with 1).
    with threadpool_limits(1, "blas"):
        return _build_trajectory(scene, path, options, tolerances)


def _build_trajectory(
    scene: Scene, path: Path, options: TrajectoryOptions, tolerances: TrajectoryTolerances
) -> TrajectoryResult:
    started = time.perf_counter()
    problem = _path_problem(scene, path)
    if problem is not None:
        return TrajectoryResult(False, "bad_path", problem, None, seconds=_since(started))
    velocity, acceleration = limits(scene, options)
    q = path.q
    eased = _eased_times(q, velocity, acceleration)
    parameters = eased / eased[-1]

    # Where the path runs along a joint limit or close by an obstacle, the rounding that
    # the target deviation allows can cross it: fit closer to the path (then with twice the
    # knots) and check again; as a last resort, stop at every verified waypoint, so that a
    # verified path always gets a verified trajectory.
    for fit_options in _refits(options):
        trajectory, uniform_duration = _fastest_fit(
            scene, path, parameters, velocity, acceleration, fit_options
        )
        verdict = verify_trajectory(scene, trajectory, path, options, tolerances)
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


def through_waypoints(scene: Scene, path: Path, options: TrajectoryOptions) -> Trajectory:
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


def _fastest_fit(
    scene: Scene,
    path: Path,
    parameters: np.ndarray,
    velocity: np.ndarray,
    acceleration: np.ndarray,
    options: TrajectoryOptions,
) -> tuple[Trajectory, float]:
    """The faster of the uniformly and the profiled time-scaled fits that stay within the
    target deviation (else the closer one), and the uniform duration."""
    segments = min(max(4, options.spans_per_waypoint * (len(path) - 1)), options.max_segments)
    unit, shape_deviation = _smoothest_fit(scene, parameters, path, segments, options)
    shape = unit.positions
    # Uniform time scaling t = T s: dq scales by 1/T, ddq by 1/T^2.
    uniform_duration = time_scale_for(*segment_demand(shape, velocity, acceleration))
    candidates = [(shape_deviation, unit.time_scaled(uniform_duration))]
    if options.profiled_timing:
        times = _profiled_times(shape, parameters, velocity, acceleration, options.turning_share)
        spans = min(
            max(segments, math.ceil(times[-1] / options.knot_spacing)), options.max_segments
        )
        timed, deviation = _smoothest_fit(scene, times, path, spans, options)
        scale = time_scale_for(*segment_demand(timed.positions, velocity, acceleration))
        candidates.append((deviation, timed.time_scaled(scale)))
    within = [c for c in candidates if c[0] <= options.target_deviation]
    _, trajectory = (
        min(within, key=lambda c: c[1].duration) if within else min(candidates, key=lambda c: c[0])
    )
    return trajectory, uniform_duration


def time_scale_for(peak_velocity: np.ndarray, peak_acceleration: np.ndarray) -> float:
    """The time scale that brings the peaks (`segment_demand`) of a curve exactly to the limits
    (a hair slower, so that rounding never lands above them)."""
    return (1.0 + 1e-9) * max(float(peak_velocity.max()), math.sqrt(float(peak_acceleration.max())))


def _since(started: float) -> float:
    return time.perf_counter() - started


# ---------------------------------------------------------------------------- joint motions


_QUINTIC_PEAK_VELOCITY = 15.0 / 8.0
"""Peak of d/ds of 10 s^3 - 15 s^4 + 6 s^5 (the rest-to-rest quintic Bezier), at s = 1/2."""
_QUINTIC_PEAK_ACCELERATION = 10.0 / math.sqrt(3.0)
"""Peak of its second derivative, at s = 1/2 -+ sqrt(3)/6."""


def joint_motion(
    scene: Scene,
    q_from: np.ndarray,
    q_to: np.ndarray,
    options: TrajectoryOptions = TrajectoryOptions(),
    via: Sequence[np.ndarray] = (),
) -> Trajectory:
    """A straight joint-space motion from q_from to q_to (through the `via` configurations,
    stopping at each), carrying no cube: one rest-to-rest quintic Bezier leg per pair, its
    control points tripled at both ends (zero velocity and acceleration there), its
    duration the shortest within the limits: T = max_j max(15/8 |dq_j| / v_j,
    sqrt(10/sqrt(3) |dq_j| / a_j)). Legs that do not move are dropped; a motion that does
    not move at all holds q_from for one controller step (`CONTROL_STEP_S`)."""
    velocity, acceleration = limits(scene, options)
    stops = [np.asarray(c, dtype=float).reshape(-1) for c in (q_from, *via, q_to)]
    legs = []
    for start, end in zip(stops, stops[1:]):
        distance = np.abs(end - start)
        if not np.any(distance > 0):
            continue
        duration = (1.0 + 1e-9) * max(
            float(np.max(_QUINTIC_PEAK_VELOCITY * distance / velocity)),
            math.sqrt(float(np.max(_QUINTIC_PEAK_ACCELERATION * distance / acceleration))),
        )
        legs.append(Bezier(np.array([start] * 3 + [end] * 3), duration))
    if not legs:
        legs = [Bezier(np.array([stops[0]] * 6), CONTROL_STEP_S)]
    return Trajectory(PiecewiseBezier.from_segments(legs))


# ---------------------------------------------------------------------------- verification


def verify_trajectory(
    scene: Scene,
    trajectory: Trajectory,
    path: Path,
    options: TrajectoryOptions = TrajectoryOptions(),
    tolerances: TrajectoryTolerances = TrajectoryTolerances(),
) -> TrajectoryVerdict:
    """Check a trajectory against its path by sampling only its public interface
    (`evaluate`, `cube_placements`), whatever built it, with the limits of `options` and the
    `tolerances`:

    - it starts and ends at the path's end configurations, at rest (|dq|, |ddq| within
      `end_tolerance`), and carries the cube from the path's first placement to its last;
    - every `sample_step`: joints within their limits, |dq_j| <= v_j and |ddq_j| <= a_j
      (URDF velocity limits times `velocity_scale`, `acceleration_limit`), both hands within
      `max_deviation` of the hooks of the trajectory's cube;
    - every `collision_step`: the cube within `path_tolerance` of the path's polyline of
      cube positions, and nothing within `clearance` (`scene.collides(q(t), cube(t),
      clearance)`: the rest of the planner's clearance is the room the fit's rounding may use).

    `reason` is one of "ok", "endpoints", "joint_limits", "velocity", "acceleration",
    "off_path", "off_grasp", "collision".
    """
    velocity, acceleration = limits(scene, options)
    duration = trajectory.duration
    tolerance = tolerances.end_tolerance
    ends = trajectory.evaluate(np.array([0.0, duration]))
    end_position = np.abs(ends[0] - path.q[[0, -1]]).max()
    end_motion = max(np.abs(ends[1]).max(), np.abs(ends[2]).max())
    if end_position > tolerance or end_motion > tolerance:
        return TrajectoryVerdict(
            False,
            "endpoints",
            f"ends {end_position:.2g} rad from the path's ends, moving at up to "
            f"{end_motion:.2g} rad/s or rad/s^2",
        )
    cube_ends = trajectory.cube_placements(np.array([0.0, duration]))
    if cube_ends is None:
        return TrajectoryVerdict(False, "endpoints", "the trajectory carries no cube")
    for end, placement in zip(cube_ends, (path.placements[0], path.placements[-1])):
        error = pin.log6(pin.XYZQUATToSE3(end).actInv(placement)).vector
        if np.abs(error).max() > _CUBE_END_TOLERANCE:
            return TrajectoryVerdict(
                False, "endpoints", "the cube does not start and end at the path's placements"
            )

    times = np.append(np.arange(0.0, duration, tolerances.sample_step), duration)
    q, dq, ddq = trajectory.evaluate(times)
    velocity_ratio = float((np.abs(dq) / velocity).max())
    acceleration_ratio = float((np.abs(ddq) / acceleration).max())
    ratios = {"max_velocity_ratio": velocity_ratio, "max_acceleration_ratio": acceleration_ratio}
    outside = (q < scene.lower - 1e-9) | (q > scene.upper + 1e-9)
    if outside.any():
        k = int(np.argmax(outside.any(axis=1)))
        names = [n for n, bad in zip(scene.joint_names, outside[k]) if bad]
        return TrajectoryVerdict(
            False,
            "joint_limits",
            f"outside the limits of {', '.join(names)} at t = {times[k]:.3f} s",
            **ratios,
        )
    slack = 1.0 + LIMIT_SLACK
    if velocity_ratio > slack:
        return TrajectoryVerdict(
            False, "velocity", f"joint velocity at {velocity_ratio:.3f} x its limit", **ratios
        )
    if acceleration_ratio > slack:
        return TrajectoryVerdict(
            False,
            "acceleration",
            f"joint acceleration at {acceleration_ratio:.3f} x its limit",
            **ratios,
        )

    coarse = np.append(np.arange(0.0, duration, tolerances.collision_step), duration)
    cube_coarse = trajectory.cube_placements(coarse)
    stray = _distance_to_polyline(cube_coarse[:, :3], path.cube_positions).max()
    if stray > tolerances.path_tolerance:
        return TrajectoryVerdict(
            False,
            "off_path",
            f"the cube strays {stray * 1e3:.2f} mm from the path",
            **ratios,
        )
    cubes = trajectory.cube_placements(times)
    hooks = _hooks(scene, rotation_matrices(cubes[:, 3:]), cubes[:, :3])
    deviations = _hand_deviations(_hand_positions(scene), q, hooks)
    deviation = float(deviations.max())
    figures = dict(ratios, max_hand_deviation_m=deviation)
    if deviation > tolerances.max_deviation:
        return TrajectoryVerdict(
            False,
            "off_grasp",
            f"a hand {deviation * 1e3:.2f} mm from its hook at "
            f"t = {times[int(np.argmax(deviations))]:.3f} s",
            **figures,
        )
    if tolerances.check_collisions:
        q_coarse = trajectory.evaluate(coarse)[0]
        for t, configuration, row in zip(coarse, q_coarse, cube_coarse):
            cube = pin.XYZQUATToSE3(row)
            if scene.collides(configuration, cube, tolerances.clearance):
                pairs = scene.collision_pairs(configuration, cube, tolerances.clearance)
                pairs = format_pairs(pairs)
                return TrajectoryVerdict(
                    False,
                    "collision",
                    f"collision at t = {t:.3f} s: {pairs}",
                    collision_time_s=float(t),
                    **figures,
                )
    return TrajectoryVerdict(
        True,
        "ok",
        f"{duration:.2f} s within the limits, hands within {deviation * 1e3:.2f} mm of the "
        "hooks, collision free",
        **figures,
    )


def _distance_to_polyline(points: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """(k,) distance from each point to the nearest segment of the polyline."""
    start, direction = vertices[:-1], np.diff(vertices, axis=0)
    length2 = np.maximum((direction**2).sum(axis=1), 1e-30)
    offset = points[:, None, :] - start[None]
    along = np.clip((offset * direction[None]).sum(axis=2) / length2, 0.0, 1.0)
    nearest = start[None] + along[..., None] * direction[None]
    return np.linalg.norm(points[:, None, :] - nearest, axis=2).min(axis=1)
