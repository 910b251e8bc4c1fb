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
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

VECTORISED_FROM = 300
"""Rows from which the vectorised pass is used: for the Nextage's hands it costs about 0.4
ms whatever the rows (a few NumPy calls per joint) and 0.6 us a row, pinocchio 2.3 us a
row (measured): even at about 220 rows."""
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
        self._links = (
            [_Link.of(model, j, motions[j]) for j in self._chain] if self.vectorised else []
        )
        self._ends = [
            (model.frames[f].parentJoint, model.frames[f].placement.translation.copy())
            for f in self.frames
        ]
        self._data: pin.Data | None = None

    def __call__(self, qs: np.ndarray) -> np.ndarray:
        """(k, len(frames), 3) positions of the frames at the k rows of qs."""
        qs = np.atleast_2d(np.asarray(qs, dtype=float))
        if not self.vectorised or len(qs) < VECTORISED_FROM:
            return self._row_by_row(qs)
        k = len(qs)
        # Rotations as (3, 3, k) and translations as (3, k): each entry one contiguous row
        # of the k configurations, so that every product below is a few whole-row operations.
        rotations = {0: np.broadcast_to(np.eye(3)[:, :, None], (3, 3, k))}
        translations = {0: np.zeros((3, k))}
        for link in self._links:
            parent_rotation = rotations[link.parent]
            # oMi = oMparent * jointPlacement * motion(q); rotations by exactly the identity
            # (every joint placement of the Nextage) and zero offsets are left out: the same
            # numbers, without their products.
            rotation = parent_rotation
            if link.rotation_t is not None:
                rotation = np.matmul(link.rotation_t, parent_rotation)  # rows: R[a] P
            translation = translations[link.parent]
            if link.translation is not None:
                translation = translation + _times(parent_rotation, link.translation)
            value = qs[:, link.index]
            if link.revolute:
                rotation = _rotated(rotation, link.axis, value)
            else:
                translation = translation + _times(rotation, link.axis) * value
            rotations[link.joint], translations[link.joint] = rotation, translation
        positions = np.empty((k, len(self.frames), 3))
        for column, (joint, offset) in enumerate(self._ends):
            positions[:, column] = (translations[joint] + _times(rotations[joint], offset)).T
        return positions

    def _row_by_row(self, qs: np.ndarray) -> np.ndarray:
        if self._data is None:
            self._data = self.model.createData()
        model, data, frames = self.model, self._data, self.frames
        forward, place = pin.forwardKinematics, pin.updateFramePlacement
        # Gathered, then one array: writing each position into an array costs more than
        # the kinematics (3.8 against 2.3 us a row for two frames).
        rows = []
        for configuration in qs:
            forward(model, data, self.pin_q(configuration))
            rows += [place(model, data, frame).translation for frame in frames]
        return np.array(rows, dtype=float).reshape(len(qs), len(frames), 3)


@dataclass(frozen=True)
class _Link:
    """One joint of a chain, as the vectorised pass uses it (read from the model once)."""

    joint: int
    parent: int
    rotation_t: np.ndarray | None
    """The transpose of its placement's rotation in its parent; None for the identity."""
    translation: np.ndarray | None
    """Its placement's offset in its parent; None for zero."""
    revolute: bool
    axis: np.ndarray
    index: int
    """Its coordinate in q."""

    @staticmethod
    def of(model: pin.Model, joint: int, motion: tuple[str, np.ndarray]) -> _Link:
        placement = model.jointPlacements[joint]
        rotation, translation = placement.rotation.copy(), placement.translation.copy()
        kind, axis = motion
        return _Link(
            joint=joint,
            parent=model.parents[joint],
            rotation_t=None if np.array_equal(rotation, np.eye(3)) else rotation.T.copy(),
            translation=translation if translation.any() else None,
            revolute=kind == "revolute",
            axis=axis,
            index=model.joints[joint].idx_v,
        )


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
