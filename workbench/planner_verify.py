"""`verify_path`: a carry path checked independently of how it was planned."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from workbench.grasp import verify_grasp
from workbench.path import GraspPath
from workbench.placement import Placement
from workbench.planner_types import BETWEEN, PathTolerances, PathVerdict
from workbench.scene import Scene


def verify_path(
    scene: Scene,
    path: GraspPath,
    start: pin.SE3 | Placement,
    goal: pin.SE3 | Placement,
    tolerances: PathTolerances = PathTolerances(),
) -> PathVerdict:
    """Check a path independently of how it was made: it starts at `start` and ends at
    `goal`; every waypoint is a verified grasp (hands on hooks, within limits, collision
    free); consecutive waypoints are close in cube translation, cube rotation and every
    joint, and the motion between them is collision free (at `BETWEEN`)."""
    if len(path) == 0:
        return PathVerdict(False, "empty", "the path has no waypoints")
    for index, target, name in ((0, start, "wrong_start"), (len(path) - 1, goal, "wrong_goal")):
        target = target.se3() if isinstance(target, Placement) else target
        error = pin.log6(target.actInv(path.placements[index])).vector
        if np.max(np.abs(error)) > tolerances.endpoint:
            where = "first" if index == 0 else "last"
            return PathVerdict(
                False,
                name,
                f"the {where} waypoint is {np.linalg.norm(error[:3]):.3g} m from it",
                index,
            )
    for index, (placement, q) in enumerate(zip(path.placements, path.q)):
        verdict = verify_grasp(scene, q, placement, tolerances.grasp)
        if not verdict.ok:
            return PathVerdict(False, "bad_waypoint", f"waypoint {index}: {verdict.message}", index)
    for index in range(1, len(path)):
        before, after = path.placements[index - 1], path.placements[index]
        translation = float(np.linalg.norm(after.translation - before.translation))
        rotation = float(np.linalg.norm(pin.log3(before.rotation.T @ after.rotation)))
        joints = float(np.max(np.abs(path.q[index] - path.q[index - 1])))
        if (
            translation > tolerances.translation_step
            or rotation > tolerances.rotation_step
            or joints > tolerances.joint_step
        ):
            return PathVerdict(
                False,
                "gap",
                f"waypoints {index - 1} and {index} are {translation * 100:.2f} cm, "
                f"{rotation:.4f} rad and up to {joints:.4f} rad per joint apart",
                index,
            )
        twist = pin.log6(before.actInv(after))
        for fraction in BETWEEN:
            q = path.q[index - 1] + fraction * (path.q[index] - path.q[index - 1])
            if scene.collides(q, before * pin.exp6(fraction * twist)):
                return PathVerdict(
                    False,
                    "collision_between",
                    f"the motion from waypoint {index - 1} to {index} collides "
                    f"{fraction:.0%} of the way",
                    index,
                )
    return PathVerdict(True, "ok", f"{len(path)} verified, dense waypoints")
