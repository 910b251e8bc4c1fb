"""Quaternions in arrays, k at a time: what pinocchio does one at a time.

Poses as arrays follow pinocchio's layout (`pin.SE3ToXYZQUAT`): x, y, z, qx, qy, qz, qw,
so quaternions here are (x, y, z, w). For one placement use pinocchio itself
(`pin.SE3ToXYZQUAT`, `pin.XYZQUATToSE3`, `pin.Quaternion`); the page uses
`viser.transforms.SO3` for viser's (w, x, y, z). NumPy only: the recording's readers
import this without pinocchio.
"""

from __future__ import annotations

import numpy as np


def rotation_matrices(quaternions) -> np.ndarray:
    """(k, 3, 3) rotation matrices of (k, 4) unit quaternions x, y, z, w."""
    x, y, z, w = np.asarray(quaternions, dtype=float).T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def quaternion_product(a, b) -> np.ndarray:
    """Hamilton product a * b of a quaternion (4,) and quaternions (k, 4), all x, y, z, w."""
    ax, ay, az, aw = a
    bx, by, bz, bw = np.asarray(b).T
    return np.column_stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def quaternion_angle(quaternions, reference) -> np.ndarray:
    """Angle (rad) between each quaternion (k, 4) and a reference (4,), both x, y, z, w."""
    quaternions = np.asarray(quaternions, dtype=float)
    reference = np.asarray(reference, dtype=float)
    norms = np.linalg.norm(quaternions, axis=1) * np.linalg.norm(reference)
    cosine = np.abs(quaternions @ reference) / np.where(norms > 0, norms, 1.0)
    return 2.0 * np.arccos(np.clip(cosine, 0.0, 1.0))
