"""Placements as viser draws them: its (w, x, y, z) quaternions, by viser.transforms.

Pinocchio's placements (`pin.SE3`, or as xyzquat arrays x, y, z, qx, qy, qz, qw:
`pin.SE3ToXYZQUAT`) and the scenario's upright placements (a yaw) go to viser through these,
and a gizmo's yaw comes back.
"""

from __future__ import annotations

import numpy as np
import viser.transforms as vtf


def wxyz(rotation) -> np.ndarray:
    """(w, x, y, z) of a rotation matrix (3, 3), or of each of (k, 3, 3)."""
    return vtf.SO3.from_matrix(np.asarray(rotation, dtype=float)).wxyz


def wxyz_of_xyzw(quaternion) -> np.ndarray:
    """(w, x, y, z) of pinocchio's (x, y, z, w) quaternion (the last four of an xyzquat)."""
    return vtf.SO3.from_quaternion_xyzw(np.asarray(quaternion, dtype=float)).wxyz


def yaw_wxyz(yaw: float) -> np.ndarray:
    """(w, x, y, z) of a turn by `yaw` (rad) about the vertical."""
    return vtf.SO3.from_z_radians(float(yaw)).wxyz


def yaw_of(quaternion_wxyz) -> float:
    """The yaw (rad) of a (w, x, y, z) quaternion (its tilt is dropped)."""
    return float(vtf.SO3(np.asarray(quaternion_wxyz, dtype=float)).compute_yaw_radians())
