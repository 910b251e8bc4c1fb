"""The timed motion as data: q(t) on [0, duration] and the cube's placement along it.

`Trajectory` is the interface the controller and every check use (`duration`,
`evaluate(t)`, `cube_placements(t)`), whatever built it: the fitted spline of a grasp path
(`workbench.trajectory`), a joint motion (`trajectory_joint`), a hold. `CubeMotion`
interpolates the cube on SE3 between a path's placements at given times.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from workbench.curves import PiecewiseBezier, bernstein
from workbench.quaternions import quaternions_of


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
