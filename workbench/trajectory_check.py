"""`verify_trajectory`: a trajectory checked against its path by sampling its public
interface alone (`evaluate`, `cube_placements`), whatever built it; and the hands'
distance to the hooks of the cube, which the fit measures too.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from workbench.path import GraspPath
from workbench.quaternions import rotation_matrices
from workbench.scene import Scene, format_pairs
from workbench.trajectory_motion import Trajectory
from workbench.trajectory_options import (
    LIMIT_SLACK,
    TrajectoryOptions,
    TrajectoryTolerances,
    TrajectoryVerdict,
    limits,
)

_CUBE_END_TOLERANCE = 1e-6
"""How far (m, rad: the largest component of the SE3 log) the trajectory's cube may start
and end from the path's first and last placements."""


def hooks_of(scene: Scene, rotations: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """(k, 2, 3) positions of the left and right hooks of the cube at (k, 3, 3) rotations
    and (k, 3) centres."""
    offsets = np.array([o.translation for o in scene.hook_offsets])  # in the cube's frame
    return centres[:, None, :] + np.einsum("kab,hb->kha", rotations, offsets)


def hand_deviations(scene: Scene, q: np.ndarray, hooks: np.ndarray) -> np.ndarray:
    """(k,) distance (m) of the farther hand from its hook, for each q and (2, 3) hooks."""
    hands = scene.hand_positions(q)
    return np.linalg.norm(hands - hooks, axis=2).max(axis=1).reshape(len(q))


def verify_trajectory(
    scene: Scene,
    trajectory: Trajectory,
    path: GraspPath,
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
    hooks = hooks_of(scene, rotation_matrices(cubes[:, 3:]), cubes[:, :3])
    deviations = hand_deviations(scene, q, hooks)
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
