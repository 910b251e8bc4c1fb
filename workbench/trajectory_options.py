"""What a timed trajectory is built and checked to: the options, the tolerances, the verdict
and the result of `build_trajectory`, the limits in force, and the reasons' vocabulary.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from workbench.options import AT_LEAST_ONE, NON_NEGATIVE, POSITIVE, Range, check_ranges
from workbench.scene import Scene
from workbench.trajectory_motion import Trajectory

LIMIT_SLACK = 1e-6
"""The share by which a trajectory may exceed a velocity or acceleration limit and still
pass its check: the exact time scaling meets the limits to rounding, not below them."""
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
    fit: str = ""
    """Which fit the trajectory is: "fitted" (the first), "refitted N" (the Nth closer or
    finer refit), "through_waypoints" (the last resort); for a failed build, the last fit
    tried."""

    def figures(self) -> dict:
        """The trajectory's duration, its peaks against the limits, the build's time."""
        return {
            "seconds": self.seconds,
            "duration_s": self.duration_s,
            "segments": self.segments,
            "uniform_duration_s": self.uniform_duration_s,
            "fit": self.fit,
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
