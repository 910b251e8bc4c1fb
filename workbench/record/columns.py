"""Rows of a recording sent in columns: rerun's cost is per row and per call, so a 1 kHz run
sends each entity's steps in one call (examples/record_overhead.py measures it)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import rerun as rr

from workbench.events import SimSteps
from workbench.recordings import PATH_TIMELINE, PLAN_TIMELINE, SIM_TIMELINE
from workbench.robot_visuals import RobotTransforms


def indexes(plan=None, path=None, sim=None) -> list[rr.TimeColumn]:
    """Time columns for send_columns: plan iterations, path waypoints, sim seconds."""
    columns = []
    if plan is not None:
        columns.append(rr.TimeColumn(PLAN_TIMELINE, sequence=np.asarray(plan, dtype=np.int64)))
    if path is not None:
        columns.append(rr.TimeColumn(PATH_TIMELINE, sequence=np.asarray(path, dtype=np.int64)))
    if sim is not None:
        # Rounded to whole nanoseconds (a float cast would truncate 0.003 s to 2999999 ns).
        nanoseconds = np.round(np.asarray(sim, dtype=float) * 1e9).astype(np.int64)
        columns.append(rr.TimeColumn(SIM_TIMELINE, duration=nanoseconds.astype("timedelta64[ns]")))
    return columns


def send_scalars(rec: rr.RecordingStream, entity: str, at, values: np.ndarray) -> None:
    """One entity, one row per time of `at`, one instance per column of `values` (k, m)."""
    values = np.ascontiguousarray(values, dtype=np.float64)
    k, m = values.shape
    column = rr.ComponentColumn(
        rr.Scalars.descriptor_scalars(),
        rr.components.ScalarBatch(values.reshape(-1)),
        lengths=np.full(k, m),
    )
    rec.send_columns(entity, indexes=at, columns=[column])


def send_transforms(rec: rr.RecordingStream, entity: str, at, translations, quaternions) -> None:
    # Component columns built directly: a third of Transform3D.columns' time per call.
    columns = [
        rr.ComponentColumn(
            rr.Transform3D.descriptor_translation(),
            rr.components.Translation3DBatch(np.asarray(translations, dtype=np.float32)),
        ),
        rr.ComponentColumn(
            rr.Transform3D.descriptor_quaternion(),
            rr.components.RotationQuatBatch(np.asarray(quaternions, dtype=np.float32)),
        ),
    ]
    rec.send_columns(entity, indexes=at, columns=columns)


def send_cubes(rec: rr.RecordingStream, entity: str, at, placements) -> None:
    """Cube placements as xyzquat rows (k, 7)."""
    placements = np.asarray(placements, dtype=float).reshape(-1, 7)
    send_transforms(rec, entity, at, placements[:, :3], placements[:, 3:])


def send_robot(rec: rr.RecordingStream, robot: RobotTransforms, at, q: np.ndarray) -> None:
    """Each link's placement in its parent link's frame at each row of q, in columns."""
    for entity, translations, quaternions in robot.transforms(q):
        send_transforms(rec, entity, at, translations, quaternions)


def take(steps: SimSteps, rows: np.ndarray) -> SimSteps:
    """The steps at `rows`."""
    return SimSteps(**{name: getattr(steps, name)[rows] for name in SimSteps.__dataclass_fields__})


def transform(placement: pin.SE3) -> rr.Transform3D:
    xyzquat = pin.SE3ToXYZQUAT(placement)
    return rr.Transform3D(translation=xyzquat[:3], quaternion=xyzquat[3:])


def boxes(placement: pin.SE3, half_size, color, solid: bool = True) -> rr.Boxes3D:
    """One box: solid, or a wireframe (the cube's start and goal, its planned ghost)."""
    xyzquat = pin.SE3ToXYZQUAT(placement)
    color = np.asarray(color, dtype=float)
    if color.max() <= 1.0:
        color = color * 255
    return rr.Boxes3D(
        centers=[xyzquat[:3]],
        half_sizes=[np.asarray(half_size, dtype=float)],
        quaternions=[xyzquat[3:]],
        colors=[tuple(int(round(c)) for c in color)],
        fill_mode=rr.components.FillMode.Solid if solid else rr.components.FillMode.MajorWireframe,
        radii=None if solid else [0.002],
    )
