"""Straight joint-space motions from rest to rest: the approach, the retreat, and a path
stopped at every waypoint.

`joint_motion` lays one rest-to-rest quintic Bezier leg (its end control points tripled)
between each pair of configurations, each as short as the limits allow, in closed form.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from workbench.curves import Bezier, PiecewiseBezier
from workbench.scene import Scene
from workbench.trajectory_motion import Trajectory
from workbench.trajectory_options import CONTROL_STEP_S, TrajectoryOptions, limits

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
