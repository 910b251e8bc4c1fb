"""Curves: Bezier curves, piecewise Bezier curves and the uniform cubic B-spline fit.

Generic numerics, nothing about robots: `bernstein` evaluates the basis, `Bezier` and
`PiecewiseBezier` evaluate any derivative (vectorised), raise their degree and scale time;
`SplineFit` fits a uniform cubic B-spline (C2, stored as cubic Bezier segments) to
samples by penalised least squares, set up once so that each smoothing weight costs one
banded solve (`solve_banded`), and `SplineBasis` gives its values at fixed times for any
control points; `segment_demand` gives the exact peaks of velocity and acceleration on each
segment of a piecewise cubic. `workbench.trajectory` times robot motions with them.

Why a spline, not one Bezier: the report's single Bezier through duplicated points cannot
follow corners, and a single least-squares Bezier fit is ill-conditioned. Measured on the
test path (54 waypoints, two right-angle corners): degree 10, condition number 1e2 and the
hands 8.9 mm off the hooks; degree 20, 4e5 and 5.4 mm; degree 30, 9e9 and the fit
collapses (0.8 m); degree 40, 2e15. The penalised spline's condition number stays below 15
at 20 to 106 spans (without the penalty it is singular as soon as a span holds no waypoint).

Why cubic: the limits are exact and cheap. ddq is linear on a segment, so its peak is at a
breakpoint; dq is quadratic, so its peak is at a breakpoint or at the root of ddq
(`segment_demand`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


def bernstein(degree: int, s: np.ndarray) -> np.ndarray:
    """(k, degree + 1) Bernstein basis of `degree` at the k parameters s in [0, 1].

    Each value is a product C(n, i) s^i (1 - s)^(n - i) of non-negative factors, so it
    carries a relative error of a few ulps per factor and nothing cancels (the instability
    of Bezier evaluation lives in conversions to the power basis, which this avoids);
    1 - s is exact for s in [0.5, 1] and C(n, i) is an exact integer up to n = 1000.
    """
    s = np.asarray(s, dtype=float).reshape(-1, 1)
    i = np.arange(degree + 1)
    binomial = np.array([math.comb(degree, k) for k in i], dtype=float)
    return binomial * s**i * (1.0 - s) ** (degree - i)


@dataclass(frozen=True, eq=False)
class Bezier:
    """A Bezier curve in R^d on [0, duration]: control points (n + 1, d), degree n."""

    control_points: np.ndarray
    duration: float = 1.0

    def __post_init__(self):
        points = np.asarray(self.control_points, dtype=float)
        if points.ndim == 1:
            points = points.reshape(-1, 1)
        if points.ndim != 2 or len(points) == 0:
            raise ValueError(f"control points must be (n + 1, d), got {points.shape}")
        if not self.duration > 0:
            raise ValueError(f"duration must be positive, got {self.duration}")
        object.__setattr__(self, "control_points", points)
        object.__setattr__(self, "duration", float(self.duration))

    @property
    def degree(self) -> int:
        return len(self.control_points) - 1

    @property
    def dimension(self) -> int:
        return self.control_points.shape[1]

    def __call__(self, t) -> np.ndarray:
        """Values at times t (clipped to [0, duration]): (k, d) for (k,) times, (d,) for a
        scalar."""
        t = np.asarray(t, dtype=float)
        s = np.clip(t.reshape(-1) / self.duration, 0.0, 1.0)
        values = bernstein(self.degree, s) @ self.control_points
        return values[0] if t.ndim == 0 else values

    def derivative(self, order: int = 1) -> Bezier:
        """The derivative in time of the given order: a Bezier of degree n - order (the zero
        curve of degree 0 once the order exceeds the degree)."""
        if order < 0:
            raise ValueError(f"derivative order must be >= 0, got {order}")
        points = self.control_points
        for _ in range(order):
            if len(points) == 1:
                return Bezier(np.zeros_like(points), self.duration)
            points = (len(points) - 1) / self.duration * np.diff(points, axis=0)
        return Bezier(points, self.duration)

    def elevated(self, degree: int) -> Bezier:
        """The same curve written with `degree` >= n (more control points, same values)."""
        return Bezier(_elevate(self.control_points[None], degree)[0], self.duration)


def _elevate(points: np.ndarray, degree: int) -> np.ndarray:
    """Degree elevation of (m, n + 1, d) control points to (m, degree + 1, d)."""
    n = points.shape[1] - 1
    if degree < n:
        raise ValueError(f"cannot lower the degree from {n} to {degree}")
    for r in range(n + 1, degree + 1):
        # From degree r - 1 to r: P'_i = i/r P_{i-1} + (1 - i/r) P_i.
        weight = (np.arange(r + 1) / r)[None, :, None]
        padded_before = np.concatenate([np.zeros_like(points[:, :1]), points], axis=1)
        padded_after = np.concatenate([points, np.zeros_like(points[:, :1])], axis=1)
        points = weight * padded_before + (1.0 - weight) * padded_after
    return points


@dataclass(frozen=True, eq=False)
class PiecewiseBezier:
    """Consecutive Bezier segments of one degree: segment i spans [breakpoints[i],
    breakpoints[i + 1]] with control points control_points[i] ((m, n + 1, d) in all)."""

    breakpoints: np.ndarray
    control_points: np.ndarray

    def __post_init__(self):
        breaks = np.asarray(self.breakpoints, dtype=float).reshape(-1)
        points = np.asarray(self.control_points, dtype=float)
        if points.ndim != 3 or len(breaks) != len(points) + 1:
            raise ValueError(
                f"need (m, n + 1, d) control points and m + 1 breakpoints, "
                f"got {points.shape} and {breaks.shape}"
            )
        if not np.all(np.diff(breaks) > 0):
            raise ValueError("breakpoints must increase strictly")
        object.__setattr__(self, "breakpoints", breaks)
        object.__setattr__(self, "control_points", points)
        object.__setattr__(self, "_spans", np.diff(breaks))

    @staticmethod
    def from_segments(segments: Sequence[Bezier], start: float = 0.0) -> PiecewiseBezier:
        """Segments laid end to end from `start` (raised to their highest degree)."""
        degree = max(s.degree for s in segments)
        points = np.stack([s.elevated(degree).control_points for s in segments])
        breaks = start + np.concatenate([[0.0], np.cumsum([s.duration for s in segments])])
        return PiecewiseBezier(breaks, points)

    @property
    def degree(self) -> int:
        return self.control_points.shape[1] - 1

    @property
    def dimension(self) -> int:
        return self.control_points.shape[2]

    @property
    def start(self) -> float:
        return float(self.breakpoints[0])

    @property
    def end(self) -> float:
        return float(self.breakpoints[-1])

    @property
    def segments(self) -> tuple[Bezier, ...]:
        return tuple(Bezier(p, h) for p, h in zip(self.control_points, self._spans))

    def locate(self, t) -> tuple[np.ndarray, np.ndarray]:
        """Segment index and local parameter in [0, 1] of each time (clipped to the span)."""
        t = np.clip(np.asarray(t, dtype=float).reshape(-1), self.breakpoints[0], self.end)
        index = np.searchsorted(self.breakpoints, t, side="right") - 1
        index = np.minimum(index, len(self._spans) - 1)
        return index, (t - self.breakpoints[index]) / self._spans[index]

    def __call__(self, t) -> np.ndarray:
        """Values at times t: (k, d) for (k,) times, (d,) for a scalar."""
        index, s = self.locate(t)
        basis = bernstein(self.degree, s)
        values = np.einsum("kb,kbd->kd", basis, self.control_points[index])
        return values[0] if np.ndim(t) == 0 else values

    def derivative(self, order: int = 1) -> PiecewiseBezier:
        """The derivative in time of the given order, segment by segment."""
        points = self.control_points
        for _ in range(order):
            if points.shape[1] == 1:
                return PiecewiseBezier(self.breakpoints, np.zeros_like(points))
            degree = points.shape[1] - 1
            points = degree / self._spans[:, None, None] * np.diff(points, axis=1)
        return PiecewiseBezier(self.breakpoints, points)

    def elevated(self, degree: int) -> PiecewiseBezier:
        return PiecewiseBezier(self.breakpoints, _elevate(self.control_points, degree))

    def time_scaled(self, factor: float) -> PiecewiseBezier:
        """The same curve run `factor` times slower (breakpoints scaled about the start)."""
        breaks = self.breakpoints[0] + factor * (self.breakpoints - self.breakpoints[0])
        return PiecewiseBezier(breaks, self.control_points)


# ---------------------------------------------------------------------------- the spline fit


_BSPLINE_TO_BEZIER = (
    np.array(
        [[1.0, 4.0, 1.0, 0.0], [0.0, 4.0, 2.0, 0.0], [0.0, 2.0, 4.0, 0.0], [0.0, 1.0, 4.0, 1.0]]
    )
    / 6.0
)
"""Bezier control points of one span of a uniform cubic B-spline from its four B-spline
control points."""


class SplineFit:
    """The penalised least-squares fit of a uniform cubic B-spline with `segments` spans on
    [0, times[-1]] to samples q(times), set up once so that fits with other smoothing
    weights cost one small linear solve (the normal equations are assembled once: their
    data and penalty parts are kept apart and mixed by the weight).

    Minimises mean_i |q(times[i]) - q[i]|^2 + smoothing * integral |q''(t)|^2 dt (the
    integral as the control points' second differences / span^3), with the first three and
    last three control points fixed at q[0] and q[-1], so that the curve starts and ends
    there at rest."""

    def __init__(self, times: np.ndarray, q: np.ndarray, segments: int):
        times = np.asarray(times, dtype=float)
        q = np.asarray(q, dtype=float)
        m = max(int(segments), 3)
        self.m, self.q, self.times = m, q, times
        self.span = times[-1] / m
        basis = self.basis(times)
        fixed = np.r_[0:3, m : m + 3]
        self.free = slice(3, m)
        """The control points the fit solves for (the first and last three are fixed)."""
        self.control = np.empty((m + 3, q.shape[1]))
        self.control[:3] = q[0]
        self.control[m:] = q[-1]
        # The design matrix has four non-zeros a row and the penalty's second differences
        # three, so both Gram matrices are sums of small outer products: no dense products
        # (1.6 ms at 250 control points, 8x that with BLAS on two threads beside a busy core).
        data = _gram(basis.columns, basis.rows, m + 3) / len(times)
        second_differences = np.arange(m + 1)[:, None] + np.arange(3)
        penalty = (
            _gram(second_differences, np.broadcast_to([1.0, -2.0, 1.0], (m + 1, 3)), m + 3)
            / self.span**3
        )
        d = q.shape[1]
        flat = (basis.columns[:, :, None] * d + np.arange(d)).ravel()
        data_q = np.bincount(flat, (basis.rows[:, :, None] * q[:, None, :]).ravel(), (m + 3) * d)
        free, fixed_control = self.free, self.control[fixed]
        self.data_normal = data[free, free]
        self.penalty_normal = penalty[free, free]
        self.data_rhs = (
            data_q.reshape(m + 3, d)[free] / len(times) - data[free][:, fixed] @ fixed_control
        )
        self.penalty_rhs = -penalty[free][:, fixed] @ fixed_control

    def basis(self, times: np.ndarray) -> SplineBasis:
        """The spline's basis at `times` in [0, times[-1]]: its values there for any
        control points, without building the curve."""
        u = np.asarray(times, dtype=float) / self.span
        index = np.minimum(u.astype(int), self.m - 1)
        rows = bernstein(3, u - index) @ _BSPLINE_TO_BEZIER
        return SplineBasis(index[:, None] + np.arange(4), rows)

    def control_points(self, smoothing: float = 1e-12, lower=None, upper=None) -> np.ndarray:
        """(segments + 3, d) B-spline control points of the fit for this smoothing weight.
        With `lower` and `upper`, clamped to them, which keeps the whole curve within them
        (a B-spline lies in the convex hull of its control points) where a fit to a path
        that runs along a limit would overshoot it."""
        control = self.control.copy()
        if self.m > 3:
            # Normal equations: the B-spline basis is well conditioned (banded, a partition
            # of unity) and the penalty keeps empty spans determined.
            control[self.free] = solve_banded(
                self.data_normal + smoothing * self.penalty_normal,
                self.data_rhs + smoothing * self.penalty_rhs,
                _HALF_BANDWIDTH,
            )
        if lower is not None:
            control = np.minimum(np.maximum(control, lower), upper)
        return control

    def bezier(self, control: np.ndarray) -> PiecewiseBezier:
        """The spline with these control points (`control_points`) as cubic Bezier
        segments."""
        windows = np.lib.stride_tricks.sliding_window_view(control, 4, axis=0)  # (m, nq, 4)
        points = np.einsum("bc,mjc->mbj", _BSPLINE_TO_BEZIER, windows)
        # Equal in exact arithmetic; set exactly so that dq and ddq are exactly zero at the ends.
        points[0, :3] = self.q[0]
        points[-1, 1:] = self.q[-1]
        return PiecewiseBezier(np.linspace(0.0, self.times[-1], self.m + 1), points)

    def curve(self, smoothing: float = 1e-12, lower=None, upper=None) -> PiecewiseBezier:
        """The fitted spline for this smoothing weight, as cubic Bezier segments, clamped
        to `lower` and `upper` when given (`control_points`)."""
        return self.bezier(self.control_points(smoothing, lower, upper))


@dataclass(frozen=True)
class SplineBasis:
    """A uniform cubic B-spline's basis at k fixed times: the four control points that
    each time's span weighs and their weights. The same values as the curve's, in a
    quarter of the operations (a fit's search measures many control points at the same
    times)."""

    columns: np.ndarray
    """(k, 4) indices of the control points weighed at each time."""
    rows: np.ndarray
    """(k, 4) their weights (non-negative, summing to 1)."""

    def __call__(self, control: np.ndarray) -> np.ndarray:
        """(k, d) values at the times of the spline with these (segments + 3, d) control
        points."""
        return np.einsum("kc,kcd->kd", self.rows, control[self.columns])

    def __getitem__(self, times) -> SplineBasis:
        """The basis at some of the times (a slice or an index array)."""
        return SplineBasis(self.columns[times], self.rows[times])


def _gram(columns: np.ndarray, weights: np.ndarray, size: int) -> np.ndarray:
    """(size, size) A^T A of the matrix A whose row i holds `weights[i]` at `columns[i]`
    ((k, w) each) and zeros elsewhere."""
    flat = columns[:, :, None] * size + columns[:, None, :]
    products = weights[:, :, None] * weights[:, None, :]
    return np.bincount(flat.ravel(), products.ravel(), size * size).reshape(size, size)


_HALF_BANDWIDTH = 3
"""Non-zero diagonals on each side of the main one in the fit's normal equations: a cubic
B-spline's basis functions overlap their three neighbours (the penalty's second
differences, two)."""


def solve_banded(
    matrix: np.ndarray, rhs: np.ndarray, half_bandwidth: int, block: int = 48
) -> np.ndarray:
    """matrix^-1 rhs ((n,) or (n, k)) for a symmetric positive definite matrix whose
    non-zeros lie within `half_bandwidth` of the diagonal: block elimination over diagonal
    blocks of `block` rows, each coupled to the next only through a half_bandwidth-square
    corner, so a few small dense solves instead of one of the whole (n^3). Without
    pivoting between the blocks, which a positive definite matrix does not need. On two
    cores: 0.28 ms against 0.68 ms for 244 unknowns and 15 right-hand sides, 0.09 against
    0.15 ms for 143. Dense for one block: no dense solve is of more than 50 rows, where
    BLAS on two threads beside a busy core is no slower than on one."""
    if np.ndim(rhs) == 1:
        return solve_banded(matrix, np.reshape(rhs, (-1, 1)), half_bandwidth, block)[:, 0]
    n, half = len(matrix), half_bandwidth
    cuts = [*range(0, n, block), n]
    if cuts[-1] - cuts[-2] < half:  # a last block too thin for its corner: merged
        del cuts[-2]
    if len(cuts) < 3:
        return np.linalg.solve(matrix, rhs)
    width = rhs.shape[1]
    eliminated = []
    schur, reduced = matrix[: cuts[1], : cuts[1]], rhs[: cuts[1]]
    for low, cut, high in zip(cuts, cuts[1:], cuts[2:]):
        # The block [low, cut) in terms of the next: x_low = solved_rhs - solved_corner x_cut.
        right = np.zeros((cut - low, half + width))
        right[-half:, :half] = matrix[cut - half : cut, cut : cut + half]
        right[:, half:] = reduced
        solved = np.linalg.solve(schur, right)
        eliminated.append(solved)
        below = matrix[cut : cut + half, cut - half : cut]
        schur = matrix[cut:high, cut:high].copy()
        schur[:half, :half] -= below @ solved[-half:, :half]
        reduced = rhs[cut:high].copy()
        reduced[:half] -= below @ solved[-half:, half:]
    x = np.linalg.solve(schur, reduced)
    parts = [x]
    for solved in reversed(eliminated):
        x = solved[:, half:] - solved[:, :half] @ x[:half]
        parts.append(x)
    return np.concatenate(parts[::-1])


def fit_spline(
    times: np.ndarray,
    q: np.ndarray,
    segments: int,
    smoothing: float = 1e-12,
) -> PiecewiseBezier:
    """The uniform cubic B-spline with `segments` spans fitted to q(times) (`SplineFit`)."""
    return SplineFit(times, q, segments).curve(smoothing)


def segment_demand(
    curve: PiecewiseBezier, velocity: np.ndarray, acceleration: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Exact peaks, on each segment of a piecewise cubic, of max_j |dq_j| / v_j and
    max_j |ddq_j| / a_j: ddq is linear (peak at an end), dq quadratic (peak at an end or
    where ddq vanishes)."""
    if curve.degree != 3:
        raise ValueError("exact peaks need a piecewise cubic")
    dq = curve.derivative(1)
    vel = dq.control_points  # (m, 3, nq)
    acc = dq.derivative(1).control_points  # (m, 2, nq): the end values
    c0, c1, c2 = vel[:, 0], vel[:, 1], vel[:, 2]
    curvature = c0 - 2.0 * c1 + c2
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(curvature != 0, (c0 - c1) / curvature, -1.0)
    s = np.where((s > 0) & (s < 1), s, 0.0)
    inner = c0 * (1 - s) ** 2 + 2 * c1 * s * (1 - s) + c2 * s**2
    peak_velocity = np.maximum(np.maximum(np.abs(c0), np.abs(c2)), np.abs(inner))
    peak_acceleration = np.abs(acc).max(axis=1)
    return (peak_velocity / velocity).max(axis=1), (peak_acceleration / acceleration).max(axis=1)
