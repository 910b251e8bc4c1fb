"""Timelines to scrub: the robot and the cube at sampled times, whatever they came from.

A planned path, a timed trajectory and a simulated run are all turned into the same
`Timeline` (times, configurations, cube placements) once, when they arrive; the time slider
and the play loop then only look up the sample at or before t.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

PATH_RATE_HZ = 30.0
"""A path has no timing: it is replayed at one waypoint per frame at this rate."""
SAMPLE_RATE_HZ = 60.0
"""Trajectories and simulations are sampled at this rate for display."""


@dataclass(frozen=True)
class Timeline:
    t: np.ndarray
    """(k,) increasing times (s)."""
    q: np.ndarray = field(repr=False)
    """(k, nq) robot configurations."""
    cube: np.ndarray = field(repr=False)
    """(k, 7) cube placements as xyzquat: x, y, z, qx, qy, qz, qw."""

    @property
    def duration(self) -> float:
        return float(self.t[-1]) if len(self.t) else 0.0

    def index(self, t: float) -> int:
        return int(np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 1))

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(q, cube placement) of the sample at or before t."""
        i = self.index(t)
        return self.q[i], self.cube[i]


def from_path(path) -> Timeline:
    count = len(path)
    return Timeline(
        t=np.arange(count) / PATH_RATE_HZ,
        q=np.asarray(path.q, dtype=float),
        cube=np.array([pin.SE3ToXYZQUAT(p) for p in path.placements]).reshape(count, 7),
    )


def from_trajectory(trajectory, resting_cube: np.ndarray) -> Timeline:
    """Sample `trajectory` (duration, evaluate, cube_placements); `resting_cube` when it
    carries none."""
    count = max(2, math.ceil(trajectory.duration * SAMPLE_RATE_HZ) + 1)
    t = np.linspace(0.0, trajectory.duration, count)
    q = np.asarray(trajectory.evaluate(t)[0], dtype=float)
    cube = trajectory.cube_placements(t)
    if cube is None:
        cube = np.tile(resting_cube, (count, 1))
    return Timeline(t=t, q=q, cube=np.asarray(cube, dtype=float))


def from_steps(steps) -> Timeline:
    """Every step of a simulated run at about SAMPLE_RATE_HZ (the simulated cube placement)."""
    if len(steps) == 0:
        raise ValueError("the simulation recorded no steps")
    dt = float(np.median(np.diff(steps.t))) if len(steps) > 1 else 1.0
    stride = max(1, round(1.0 / (SAMPLE_RATE_HZ * dt)))
    rows = np.arange(0, len(steps), stride)
    if rows[-1] != len(steps) - 1:
        rows = np.append(rows, len(steps) - 1)
    return Timeline(
        t=np.asarray(steps.t[rows], dtype=float) - float(steps.t[0]),
        q=np.asarray(steps.q[rows], dtype=float),
        cube=np.asarray(steps.cube[rows], dtype=float),
    )


def downsample(count: int, limit: int) -> np.ndarray:
    """At most `limit` row indices spread over `count` rows, first and last included."""
    if count <= limit:
        return np.arange(count)
    return np.unique(np.linspace(0, count - 1, limit).astype(int))
