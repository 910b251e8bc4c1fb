"""Frame positions of many configurations at once: forward kinematics vectorised over rows.

The trajectory's checks and the delivery's verdict ask where the hands (or the hooks) are
at thousands of configurations; pinocchio's `forwardKinematics` and
`updateFramePlacement`, row by row, spend most of that in the calls (2-3 us a row). Here
each joint of the frames' chains is one set of NumPy operations over all the rows: its
placement in its parent, then its own motion (a rotation about its axis, or a translation
along it), composed down the chain. The same products as pinocchio's, so the positions
agree to rounding (tests/test_frame_positions.py checks it on every robot profile).

Joints of other kinds than revolute (aligned, unaligned or unbounded) and prismatic
(aligned or unaligned) make `FramePositions` fall back to pinocchio, row by row.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import pinocchio as pin

VECTORISED_FROM = 300
"""Rows from which the vectorised pass is used: it costs about 0.3 ms whatever the rows
(a dozen NumPy calls per joint) and 1-2 us a row, pinocchio 2.5-5 us a row (measured)."""
_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def _joint_motion(joint) -> tuple[str, np.ndarray] | None:
    """("revolute" | "prismatic", unit axis) of a one-degree-of-freedom joint, or None."""
    name = joint.shortname()
    for prefix, kind in (("JointModelRUB", "revolute"), ("JointModelR", "revolute")):
        if name.startswith(prefix) and name[len(prefix) :] in _AXES:
            return kind, np.array(_AXES[name[len(prefix) :]])
    if name.startswith("JointModelP") and name[len("JointModelP") :] in _AXES:
        return "prismatic", np.array(_AXES[name[len("JointModelP") :]])
    if name in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
        data = joint.createData()
        joint.calc(data, np.zeros(joint.nq))
        motion = np.asarray(data.S, dtype=float).reshape(6)  # (linear, angular)
        kind = "revolute" if "Revolute" in name else "prismatic"
        axis = motion[3:] if kind == "revolute" else motion[:3]
        return kind, axis / np.linalg.norm(axis)
    return None


class FramePositions:
    """World positions of some frames of `model` at many configurations (k, nv) in the
    workbench's chart (one coordinate per degree of freedom, `Scene.pin_q`).

    An instance holds a pinocchio Data for short calls: one per thread, as a Scene's."""

    def __init__(
        self,
        model: pin.Model,
        frames: Sequence[int],
        pin_q: Callable[[np.ndarray], np.ndarray],
    ):
        self.model = model
        self.frames = tuple(frames)
        self.pin_q = pin_q
        joints: set[int] = set()
        for frame in self.frames:
            joint = model.frames[frame].parentJoint
            while joint > 0:
                joints.add(joint)
                joint = model.parents[joint]
        self._chain = sorted(joints)  # parents come before their children
        motions = {j: _joint_motion(model.joints[j]) for j in self._chain}
        self.vectorised = all(
            motion is not None and model.joints[j].nv == 1 for j, motion in motions.items()
        )
        self._motions = motions
        self._data: pin.Data | None = None

    def __call__(self, qs: np.ndarray) -> np.ndarray:
        """(k, len(frames), 3) positions of the frames at the k rows of qs."""
        qs = np.atleast_2d(np.asarray(qs, dtype=float))
        if not self.vectorised or len(qs) < VECTORISED_FROM:
            return self._row_by_row(qs)
        model, k = self.model, len(qs)
        # Rotations as (3, 3, k) and translations as (3, k): each entry one contiguous row
        # of the k configurations, so that every product below is a few whole-row operations.
        rotations = {0: np.broadcast_to(np.eye(3)[:, :, None], (3, 3, k))}
        translations = {0: np.zeros((3, k))}
        for joint in self._chain:
            parent = model.parents[joint]
            placement = model.jointPlacements[joint]
            parent_rotation = rotations[parent]
            # oMi = oMparent * jointPlacement * motion(q)
            rotation = np.matmul(placement.rotation.T, parent_rotation)  # rows: R[a] P
            translation = translations[parent] + _times(parent_rotation, placement.translation)
            kind, axis = self._motions[joint]
            value = qs[:, model.joints[joint].idx_v]
            if kind == "revolute":
                rotation = _rotated(rotation, axis, value)
            else:
                translation = translation + _times(rotation, axis) * value
            rotations[joint], translations[joint] = rotation, translation
        positions = np.empty((k, len(self.frames), 3))
        for column, frame in enumerate(self.frames):
            joint = model.frames[frame].parentJoint
            offset = model.frames[frame].placement.translation
            positions[:, column] = (translations[joint] + _times(rotations[joint], offset)).T
        return positions

    def _row_by_row(self, qs: np.ndarray) -> np.ndarray:
        if self._data is None:
            self._data = self.model.createData()
        model, data = self.model, self._data
        positions = np.empty((len(qs), len(self.frames), 3))
        for row, configuration in enumerate(qs):
            pin.forwardKinematics(model, data, self.pin_q(configuration))
            for column, frame in enumerate(self.frames):
                positions[row, column] = pin.updateFramePlacement(model, data, frame).translation
        return positions


def _times(rotations: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """(3, k): each of the (3, 3, k) rotations times a fixed 3-vector."""
    x, y, z = vector.tolist()
    return rotations[:, 0] * x + rotations[:, 1] * y + rotations[:, 2] * z


def _rotated(rotations: np.ndarray, axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(3, 3, k) rotations times the rotations by (k,) angles about a unit axis. About a
    coordinate axis (pinocchio's RX, RY, RZ) only two columns change; about another,
    Rodrigues' formula R (cos I + sin [a]x + (1 - cos) a a^T)."""
    cos, sin = np.cos(angles), np.sin(angles)
    nonzero = np.flatnonzero(axis)
    if len(nonzero) == 1:
        i = int(nonzero[0])
        j, m = (i + 1) % 3, (i + 2) % 3
        sin = sin * float(np.sign(axis[i]))
        result = np.empty_like(rotations)
        result[:, i] = rotations[:, i]
        column_j, column_m = rotations[:, j], rotations[:, m]
        result[:, j] = cos * column_j + sin * column_m
        result[:, m] = cos * column_m - sin * column_j
        return result
    x, y, z = axis
    skew = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    turned = np.matmul(skew.T, rotations)
    along = np.matmul(np.outer(axis, axis).T, rotations)
    return cos * rotations + sin * turned + (1.0 - cos) * along
