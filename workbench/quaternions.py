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


def quaternions_of(rotations) -> np.ndarray:
    """(k, 4) unit quaternions x, y, z, w of (k, 3, 3) rotation matrices, with the signs
    `pin.SE3ToXYZQUAT` gives them (Eigen's conversion: w > 0 when the trace is positive,
    else the component of the largest diagonal entry)."""
    r = np.asarray(rotations, dtype=float)
    trace = r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2]
    out = np.empty((len(r), 4))
    with np.errstate(divide="ignore", invalid="ignore"):  # (the branches not taken)
        root = np.sqrt(trace + 1.0)
        half = 0.5 / root
        candidates = [
            np.stack(
                [
                    (r[:, 2, 1] - r[:, 1, 2]) * half,
                    (r[:, 0, 2] - r[:, 2, 0]) * half,
                    (r[:, 1, 0] - r[:, 0, 1]) * half,
                    0.5 * root,
                ],
                axis=1,
            )
        ]
        for i in range(3):
            j, k = (i + 1) % 3, (i + 2) % 3
            root = np.sqrt(r[:, i, i] - r[:, j, j] - r[:, k, k] + 1.0)
            half = 0.5 / root
            quaternion = np.empty((len(r), 4))
            quaternion[:, i] = 0.5 * root
            quaternion[:, 3] = (r[:, k, j] - r[:, j, k]) * half
            quaternion[:, j] = (r[:, j, i] + r[:, i, j]) * half
            quaternion[:, k] = (r[:, k, i] + r[:, i, k]) * half
            candidates.append(quaternion)
    diagonal = np.einsum("kii->ki", r)
    largest = np.where(diagonal[:, 1] > diagonal[:, 0], 1, 0)
    largest = np.where(diagonal[:, 2] > diagonal[np.arange(len(r)), largest], 2, largest)
    branch = np.where(trace > 0, 0, 1 + largest)
    for index, quaternion in enumerate(candidates):
        out[branch == index] = quaternion[branch == index]
    return out
