"""A recording read back: the series, phases, paths and boxes of one run's .rrd file.

The recorder (workbench/record/) writes everything a run did to a rerun file; this reads
the part that figures need back into numpy arrays, with rerun's own reader
(`rerun.chunk.RrdReader`), so that plots are drawn from the file a run left behind and
never from the stages themselves. Nothing here knows the phase names or the joint groups:
they are whatever the file holds (``sim/phase`` texts, ``sim/joints/<group>/...``).

    run = read_recording("recordings/default-20260131T120000Z-0.rrd")
    run.series["sim/joints/left_arm/q"].values   # (k, 6), rad, at run.series[...].t (s)
    run.phases                                   # (("approach", 0.0, 3.74), ...)
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

from workbench.quaternions import rotation_matrices
from workbench.record import entities as e
from workbench.recordings import PLAN_TIMELINE, SIM_TIMELINE

_CONTENTS = [
    f"/{e.SIM}/**",
    f"/{e.TRAJECTORY_JOINTS}/**",
    f"/{e.LIMITS}/**",
    f"/{e.PATH}",
    f"/{e.TRAJECTORY_CUBE}",
    f"/{e.CUBE}",
    f"/{e.TABLE}",
    f"/{e.OBSTACLES}/**",
    f"/{e.CUBE_START}",
    f"/{e.CUBE_GOAL}",
    "/__properties/run",
]
"""The entities read back (the robot's links and the planner's trees are left out)."""
_RUN = ("scenario", "seed", "utc_time")
_PATHS = (e.PATH, e.TRAJECTORY_CUBE)


class RecordingError(ValueError):
    """The file is not a recording this workbench can read back (names the file)."""


@dataclass(frozen=True)
class Series:
    """Scalars of one entity against sim time: `values[i, j]` is instance `names[j]` at
    `t[i]` (s), sorted by time."""

    t: np.ndarray
    values: np.ndarray
    names: tuple[str, ...]


@dataclass(frozen=True)
class Box:
    """A box of the scene: centre (m), half sizes (m), orientation (quaternion x, y, z, w)."""

    center: np.ndarray
    half_size: np.ndarray
    quaternion: np.ndarray

    def corners(self) -> np.ndarray:
        """(8, 3) corners in the world frame, bottom face first (counter-clockwise)."""
        signs = np.array(
            [[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1]]
            + [[-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]],
            dtype=float,
        )
        return (
            self.center
            + (signs * self.half_size)
            @ rotation_matrices(self.quaternion / np.linalg.norm(self.quaternion)).T
        )


@dataclass(frozen=True)
class JointLimits:
    """One joint group's limits from the model: rad, rad/s, N m."""

    joints: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


@dataclass(frozen=True)
class RecordedRun:
    """What a recording says about its run (empty fields: the run never got there)."""

    path: Path
    scenario: str
    seed: int | None
    utc_time: str | None
    series: Mapping[str, Series] = field(default_factory=dict)
    """Entity path (``sim/joints/left_arm/q``, ``trajectory/joints/torso/ddq``...) -> Series."""
    phases: tuple[tuple[str, float, float], ...] = ()
    """(name, start s, end s) of each phase of the simulated run, in order."""
    plan_path: np.ndarray | None = None
    """(n, 3) cube centres along the planner's final path."""
    trajectory_path: np.ndarray | None = None
    """(n, 3) cube centres along the timed trajectory."""
    cube_path: np.ndarray | None = None
    """(k, 4) t, x, y, z of the simulated cube (None when nothing was simulated)."""
    boxes: Mapping[str, Box] = field(default_factory=dict)
    """``table``, ``obstacles/<name>``, ``cube_start``, ``cube_goal``."""
    limits: Mapping[str, JointLimits] = field(default_factory=dict)
    """Joint group -> its limits (recordings made before the limits were logged: empty)."""

    def groups(self, prefix: str = e.SIM_JOINTS) -> tuple[str, ...]:
        """The joint groups that have series under `prefix`, in the order first logged."""
        names = []
        for entity in self.series:
            if entity.startswith(prefix + "/"):
                group = entity[len(prefix) + 1 :].split("/")[0]
                if group not in names:
                    names.append(group)
        return tuple(names)

    @property
    def duration(self) -> float | None:
        """The last simulated time (s), or None when nothing was simulated."""
        ends = [
            s.t[-1] for name, s in self.series.items() if name.startswith(f"{e.SIM}/") and len(s.t)
        ]
        return float(max(ends)) if ends else None


def read_recording(path: str | Path) -> RecordedRun:
    """Read a run's .rrd file back (see the module docstring); `RecordingError` when it
    cannot be read."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"{path}: no such recording")
    try:
        chunks = RrdReader(path).stream().filter(content=_CONTENTS).to_chunks()
    except Exception as error:  # rerun's reader says what is wrong; we add the file's name
        raise RecordingError(f"{path}: not a readable rerun recording ({error})") from None

    scalars: dict[str, list[tuple[np.ndarray, np.ndarray]]] = defaultdict(list)
    names: dict[str, tuple[str, ...]] = {}
    phase_rows: list[tuple[float, str]] = []
    paths: dict[str, tuple[int, np.ndarray]] = {}
    cube_rows: list[np.ndarray] = []
    boxes: dict[str, Box] = {}
    limits: dict[str, JointLimits] = {}
    run_properties: dict[str, object] = {}
    for chunk in chunks:
        entity = chunk.entity_path.lstrip("/")
        batch = chunk.to_record_batch()
        columns = set(batch.schema.names)
        if chunk.is_static:
            if "SeriesLines:names" in columns:
                names[entity] = tuple(_instances(batch, "SeriesLines:names"))
            if "Boxes3D:half_sizes" in columns and entity != e.CUBE:  # its own frame
                boxes[entity.removeprefix(f"{e.WORLD}/")] = _box(batch)
            if entity.startswith(f"{e.LIMITS}/") and "joint" in columns:
                limits[entity.removeprefix(f"{e.LIMITS}/")] = _limits(batch)
            if entity == "__properties/run":
                run_properties.update({n: _first(batch, n) for n in _RUN})
            continue
        if "Scalars:scalars" in columns and SIM_TIMELINE in columns:
            scalars[entity].append(_scalar_rows(batch))
        elif entity == e.SIM_PHASE and "TextLog:text" in columns:
            times = _seconds(batch.column(SIM_TIMELINE))
            texts = batch.column("TextLog:text").to_pylist()
            phase_rows += [(t, text[0]) for t, text in zip(times, texts) if text]
        elif "LineStrips3D:strips" in columns and entity in _PATHS:
            _keep_latest_strip(paths, entity, batch)
        elif entity == e.CUBE and {"Transform3D:translation", SIM_TIMELINE} <= columns:
            cube_rows.append(_translation_rows(batch))

    series = {}
    for entity, parts in scalars.items():
        t = np.concatenate([p[0] for p in parts])
        values = np.concatenate([p[1] for p in parts])
        order = np.argsort(t, kind="stable")
        count = values.shape[1]
        labels = names.get(entity) or tuple(f"{i}" for i in range(count))
        series[entity] = Series(t[order], values[order], tuple(labels[:count]))
    seed = run_properties.get("seed")
    ends = [s.t[-1] for name, s in series.items() if name.startswith(f"{e.SIM}/") and len(s.t)]
    cube = None
    if cube_rows and ends:  # without a simulation, only the start placement at time 0
        rows = np.concatenate(cube_rows)
        cube = rows[np.argsort(rows[:, 0], kind="stable")]
    return RecordedRun(
        path=path,
        scenario=str(run_properties.get("scenario") or path.stem),
        seed=None if seed is None else int(seed),
        utc_time=run_properties.get("utc_time"),
        series=series,
        phases=_phase_spans(phase_rows, max(ends) if ends else None),
        plan_path=paths[e.PATH][1] if e.PATH in paths else None,
        trajectory_path=(paths[e.TRAJECTORY_CUBE][1] if e.TRAJECTORY_CUBE in paths else None),
        cube_path=cube,
        boxes=boxes,
        limits=limits,
    )


def _instances(batch: pa.RecordBatch, name: str) -> list:
    """The instances in the first non-null row of a column ([] when there is none)."""
    if name not in batch.schema.names:
        return []
    return next((row for row in batch.column(name).to_pylist() if row), [])


def _first(batch: pa.RecordBatch, name: str, default=None):
    """The first instance of a column's first row, or `default`."""
    instances = _instances(batch, name)
    return instances[0] if instances else default


def _seconds(column: pa.Array) -> np.ndarray:
    """A duration (or integer nanosecond) time column, in seconds."""
    return column.cast(pa.int64()).to_numpy(zero_copy_only=False).astype(float) * 1e-9


def _scalar_rows(batch: pa.RecordBatch) -> tuple[np.ndarray, np.ndarray]:
    column = batch.column("Scalars:scalars")
    valid = column.is_valid().to_numpy(zero_copy_only=False)
    t = _seconds(batch.column(SIM_TIMELINE))[valid]
    rows = column.filter(pa.array(valid))
    lengths = rows.value_lengths().to_numpy(zero_copy_only=False)
    flat = rows.flatten().to_numpy(zero_copy_only=False).astype(float)
    if len(lengths) and np.all(lengths == lengths[0]):
        return t, flat.reshape(len(lengths), int(lengths[0]))
    # Rows of different widths (never written by the recorder): pad with NaN.
    width = int(lengths.max()) if len(lengths) else 0
    values = np.full((len(lengths), width), np.nan)
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    for i, (start, end) in enumerate(zip(offsets[:-1], offsets[1:])):
        values[i, : end - start] = flat[start:end]
    return t, values


def _keep_latest_strip(paths: dict, entity: str, batch: pa.RecordBatch) -> None:
    """The strip logged at the highest plan iteration (or the last row) wins."""
    strips = batch.column("LineStrips3D:strips").to_pylist()
    order = (
        batch.column(PLAN_TIMELINE).to_pylist()
        if PLAN_TIMELINE in batch.schema.names
        else [0] * len(strips)
    )
    for key, strip in zip(order, strips):
        if not strip:
            continue
        key = -1 if key is None else int(key)
        if entity not in paths or key >= paths[entity][0]:
            paths[entity] = (key, np.asarray(strip[0], dtype=float).reshape(-1, 3))


def _translation_rows(batch: pa.RecordBatch) -> np.ndarray:
    t = _seconds(batch.column(SIM_TIMELINE))
    rows = batch.column("Transform3D:translation").to_pylist()
    keep = [i for i, row in enumerate(rows) if row]
    xyz = np.array([rows[i][0] for i in keep], dtype=float).reshape(-1, 3)
    return np.column_stack([t[keep], xyz])


def _box(batch: pa.RecordBatch) -> Box:
    return Box(
        center=np.asarray(_first(batch, "Boxes3D:centers", (0.0, 0.0, 0.0)), dtype=float),
        half_size=np.asarray(_first(batch, "Boxes3D:half_sizes"), dtype=float),
        quaternion=np.asarray(_first(batch, "Boxes3D:quaternions", (0, 0, 0, 1)), dtype=float),
    )


def _limits(batch: pa.RecordBatch) -> JointLimits:
    values = {name: _instances(batch, name) for name in ("lower", "upper", "velocity", "effort")}
    return JointLimits(
        joints=tuple(_instances(batch, "joint")),
        **{name: np.asarray(v, dtype=float) for name, v in values.items()},
    )


def _phase_spans(rows: list[tuple[float, str]], end: float | None):
    """Phase changes -> (name, start, end); the last phase ends with the simulated run."""
    rows = sorted(rows)
    if end is None:
        end = rows[-1][0] if rows else 0.0
    spans = []
    for i, (start, name) in enumerate(rows):
        stop = rows[i + 1][0] if i + 1 < len(rows) else end
        spans.append((name, float(start), float(max(stop, start))))
    return tuple(spans)
