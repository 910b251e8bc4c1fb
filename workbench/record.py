"""Rerun recordings of runs: one `.rrd` file per run and its JSON sidecar.

A `Recorder` is an event sink (`recorder(event)`, called from the pipeline's worker thread).
It writes everything a run emits to its own `rr.RecordingStream` (never rerun's global
recording, so UI runs and tests can record at once), to a file and/or to a live viewer,
and opens on a blueprint with the 3D scene, joint positions against references, torques
and errors.

Files: ``<dir>/<scenario>-<UTC time>-<seed>.rrd`` (``_2``, ``_3``... appended when that name
is taken), written as ``<name>.rrd.part`` and renamed when the recording is closed, then
``<name>.json`` beside it (written to ``.json.part`` and renamed too), so that a crash never
leaves a file that looks whole. A run that did not get to its end (interrupted, cancelled,
closed early) is kept as ``<name>.incomplete.rrd`` with ``<name>.incomplete.json``: what it
recorded can still be opened, and its name says it is not the whole run.
workbench/recordings.py names, reserves and lists them (without rerun); the robot's meshes
and link transforms come from workbench/robot_visuals.py.

Timelines:

- ``plan_iteration`` (sequence): the planner's trees and paths as the planner grows them;
- ``path_waypoint`` (sequence): the robot and the cube along the whole task plan, phase
  after phase (approach, close, lift, carry, set down, release, retreat), q per waypoint;
- ``sim_time`` (duration, s): the task's trajectory and the simulated run (the controller
  tracks the trajectory from its time 0).

The robot and the cube are posed at index 0 of every timeline from the start (the rest
posture, the cube on its start placement), so no timeline shows an empty scene.

Entity tree (all lengths m, angles rad, torques N m, forces N):

``world``                                   view coordinates, Z up (static)
``world/robot/<link>/.../<link>``           the robot's links, nested as its kinematic tree
                                            (e.g. ``world/robot/CHEST_JOINT0_Link/
                                            LARM_JOINT0_Link/.../LARM_JOINT5_Link``): each
                                            holds its joint's transform in its parent link's
                                            frame (Transform3D), animated from q on every
                                            timeline; fixed links (``world/robot/WAIST``...)
                                            hold none
``world/robot/.../<link>/<visual>``         the link's meshes (Mesh3D, from the scene's
                                            visual model) at their placements (static)
``world/table``, ``world/obstacles/<name>`` boxes (static)
``world/cube_start``, ``world/cube_goal``   the cube's start and goal (wire boxes, static)
``world/cube``                              the cube: Transform3D (start, path, simulated
                                            placement) and its box
``world/cube_ref``                          the cube where the plan puts it (ghost, sim_time)
``world/plan/trees/<k>``                    planner tree k (0 grows from the start, 1 from
                                            the goal): LineStrips3D of its edges, plan_iteration
``world/plan/path_found``                   the first path found (cube centres)
``world/plan/path``                         the final carry path (cube centres), on every timeline
``world/plan/hands/<phase>``                the hands' paths (left, right) of the task's
                                            other phases, on every timeline
``world/trajectory/cube``                   the cube centre along the trajectory (sim_time)
``plan/tree_nodes``                         nodes per tree (plan_iteration)
``plan/path/joints/<group>/q``              q per waypoint (path_waypoint)
``plan/phase``                              TextLog at each phase's first waypoint (path_waypoint)
``trajectory/joints/<group>/{q,dq,ddq}``    the timed trajectory (sim_time)
``sim/joints/<group>/{q,q_ref,dq,dq_ref,tau,tracking_error}``
                                            measured, reference, velocities, commanded
                                            torque, q_ref - q (sim_time)
``sim/hands/{position_error,rotation_error}``  hand-to-hook errors, left and right
``sim/cube/{goal_position_error,goal_rotation_error,ref_position_error}``
                                            simulated cube vs goal and vs the planned cube
``sim/grasp/force``                         squeezing force commanded
``sim/contacts``                            contact counts: robot-obstacle, robot-table,
                                            cube-hands
``sim/phase``                               TextLog at each phase change
``robot/limits/<group>``                    the model's joint limits (AnyValues, static):
                                            joint names, lower, upper (rad), velocity
                                            (rad/s), effort (N m), for plots read back
                                            from the file (workbench/readback.py)
``log``                                     TextLog: stage starts, verdicts, recorder problems
``report``                                  the run's report (markdown TextDocument, static)

Joint groups (``<group>``): ``torso`` (the joints of neither arm alone: the Nextage's chest
and head), ``left_arm``, ``right_arm`` (`Scene.joint_groups`); each scalar
entity holds one instance per joint of its group, named after the joint (a joint keeps its
color in every plot). Per-joint scalars are grouped so that a 1 kHz run costs few rows:
rerun's cost is per row and per call (examples/record_overhead.py measures it). Every
simulated step's scalars are kept; the 3D placements are kept at `RecorderOptions.transform_rate`.

Simulation data is logged incrementally from the `SimSteps` batches, buffered and sent in
columns every `RecorderOptions.flush_every` of wall time, so that a live viewer follows
the run and a run that dies mid-simulation still has what it simulated; the control
stage's final result only fills in steps that no batch carried (none, when the batches
were all sent), so nothing is logged twice.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import shutil
import socket
import sys
import threading
import time
import urllib.parse
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
import rerun as rr
import rerun.blueprint as rrb

from workbench.events import (
    PathFound,
    PathImproved,
    SimSteps,
    StageFinished,
    StageStarted,
    TreeExtended,
)
from workbench.files import strict_json, write_text_atomically
from workbench.palette import CARRIED, GOAL, START
from workbench.palette import PHASES as PHASE_COLORS
from workbench.palette import TREES as TREE_COLORS
from workbench.quaternions import quaternion_angle
from workbench.recordings import (
    INCOMPLETE,
    PATH_TIMELINE,
    PLAN_TIMELINE,
    SIDECAR_FORMAT,
    SIM_TIMELINE,
    StageVerdict,
    default_recordings_dir,
    incomplete_path,
    recording_name,
    reserve_path,
)
from workbench.results import STAGES
from workbench.robot_visuals import LinkVisual, RobotTransforms, load_robot_visuals
from workbench.scene import Scene, scene_box
from workbench.task import PHASES
from workbench.tree_edges import TreeEdges

if TYPE_CHECKING:
    from workbench.control import ControlResult
    from workbench.pipeline import GraspStageResult
    from workbench.task import TaskPlan
    from workbench.task_trajectory import TaskTrajectoryResult

APPLICATION_ID = "nextage_workbench"
DEFAULT_VIEWER_PORT = 9876


_PALETTE = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
    (57, 59, 121),
    (99, 121, 57),
    (140, 109, 49),
    (132, 60, 57),
    (123, 65, 115),
)
"""One color per joint (in the model's order), so a joint keeps its color in every plot."""


# ---------------------------------------------------------------------------- options


@dataclass(frozen=True)
class RecorderOptions:
    """Where a recording goes and how much of a run it keeps."""

    directory: Path | None = None
    """Folder of the .rrd and its sidecar; None: `default_recordings_dir()`."""
    path: Path | None = None
    """Exact .rrd path (the sidecar goes beside it); overrides `directory` and the name
    (``<stem>.incomplete.rrd`` when the run does not get to its end)."""
    save: bool = True
    """Write a file. False with `connect` or `spawn`: stream to the viewer only."""
    connect: str | None = None
    """Stream to a running viewer at this gRPC address, e.g. rerun+http://127.0.0.1:9876/proxy."""
    spawn: bool = False
    """Start a viewer (the `rerun` executable, on a machine with a display) and stream to it."""
    spawn_port: int = DEFAULT_VIEWER_PORT
    application_id: str = APPLICATION_ID
    tree_every: int = 10
    """Log each planner tree whole every this many planner iterations, or every tenth of the
    iterations so far once that is longer (a long search costs ~10 snapshots per tenfold
    growth, not thousands), and at the end."""
    transform_rate: float = 50.0
    """Rate (Hz) of the robot's and the cube's placements in the 3D view (the scalars keep every
    step)."""
    trajectory_rate: float = 100.0
    """Rate (Hz) at which the timed trajectory is sampled."""
    flush_every: float = 1.0
    """Send the buffered simulation steps at most this often (s of wall clock), and at the end:
    a live viewer follows the run, and the calls stay few (a send costs ~0.25 ms of CPU per
    entity whatever its rows, ~45 entities: ~12 ms a flush, measured)."""
    viewer_timeout: float = 0.5
    """How long (s) to wait for a viewer to accept a connection before streaming without it."""


# ---------------------------------------------------------------------------- blueprint


def build_blueprint(groups: Sequence[str], look_target=(0.4, 0.0, 1.0)) -> rrb.Blueprint:
    """The layout a recording opens on: the 3D scene and the report on the left; tabs of
    joint positions vs references, torques, errors, grasp and planning on the right."""

    def series(name: str, contents) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(name=name, contents=contents)

    target = np.asarray(look_target, dtype=float)
    scene = rrb.Spatial3DView(
        name="Scene",
        origin="world",
        eye_controls=rrb.EyeControls3D(
            position=target + np.array([1.0, -0.9, 0.55]), look_target=target, eye_up=[0, 0, 1]
        ),
    )
    positions = rrb.Vertical(
        *[
            series(f"{g}: q vs q_ref (rad)", [f"sim/joints/{g}/q", f"sim/joints/{g}/q_ref"])
            for g in groups
        ],
        name="Joint positions",
    )
    torques = rrb.Vertical(
        *[series(f"{g}: torque (N m)", f"sim/joints/{g}/tau") for g in groups], name="Torques"
    )
    errors = rrb.Vertical(
        series(
            "Tracking error q_ref - q (rad)", [f"sim/joints/{g}/tracking_error" for g in groups]
        ),
        series("Hand-to-hook position error (m)", "sim/hands/position_error"),
        series("Hand-to-hook rotation error (rad)", "sim/hands/rotation_error"),
        series("Cube error to goal (m)", "sim/cube/goal_position_error"),
        series("Cube error to goal (rad)", "sim/cube/goal_rotation_error"),
        series("Cube error to planned cube (m)", "sim/cube/ref_position_error"),
        name="Errors",
    )
    grasp = rrb.Vertical(
        series("Grasp force (N)", "sim/grasp/force"),
        series("Contacts", "sim/contacts"),
        rrb.TextLogView(name="Phases", origin="sim/phase"),
        name="Grasp & contacts",
    )
    planning = rrb.Vertical(
        series("Path q (timeline path_waypoint)", "plan/path/**"),
        series("Tree nodes (timeline plan_iteration)", "plan/tree_nodes"),
        name="Planning",
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                scene,
                rrb.Tabs(
                    rrb.TextDocumentView(name="Report", origin="report"),
                    rrb.TextLogView(name="Events", origin="log"),
                ),
                row_shares=[3, 1],
            ),
            rrb.Tabs(positions, torques, errors, grasp, planning),
            column_shares=[1, 1],
        ),
        rrb.TimePanel(timeline=SIM_TIMELINE, state="collapsed"),  # a slim scrubber: room for views
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )


# ---------------------------------------------------------------------------- recorder


@dataclass(frozen=True)
class _Group:
    name: str
    joints: tuple[str, ...]
    iq: np.ndarray
    iv: np.ndarray


class Recorder:
    """An event sink that records one run (see the module docstring for what and where).

    Closes itself (renames the file, writes the sidecar) when the last pipeline stage
    finishes or a stage fails (the pipeline stops there); otherwise `close()` or the
    context manager does. Events after closing are ignored. A problem while recording is
    kept in `errors` and logged, never raised into the run it records.
    """

    def __init__(
        self,
        scene: Scene,
        *,
        seed: int | None = None,
        options: RecorderOptions = RecorderOptions(),
        visuals: Sequence[LinkVisual] | None = None,
        started: datetime | None = None,
        stages: Sequence[str] = STAGES,
    ):
        self.scene = scene
        self.options = options
        self.stages = tuple(stages)
        """The stages the run will run: the recording closes itself after the last."""
        self.seed = int(scene.scenario.seed if seed is None else seed)
        self.started = (started or datetime.now(timezone.utc)).astimezone(timezone.utc)
        self.recording_id = str(uuid.uuid4())
        self._lock = threading.RLock()
        self._warnings: list[str] = []
        self._errors: list[str] = []
        self._failure: str | None = None
        self._verdicts: dict[str, StageVerdict] = {}
        self._metrics: dict[str, object] = {}
        self._closed = False
        self._created_at = time.monotonic()
        self._first_event_at: float | None = None
        self._finished_at: float | None = None

        self.path: Path | None = None
        """The finished .rrd (None while recording, or when nothing is saved)."""
        self._partial: Path | None = None
        self._final: Path | None = None
        self._rec = rr.RecordingStream(options.application_id, recording_id=self.recording_id)
        sinks = []
        if not self._rec.is_enabled():
            self._warnings.append("rerun is disabled (RERUN=off): nothing is recorded")
        elif options.save:
            self._final = reserve_path(self._target_path())
            self._partial = self._final.with_name(self._final.name + ".part")
            sinks.append(rr.FileSink(self._partial))
        viewer = self._viewer_url() if self._rec.is_enabled() else None
        if viewer:
            sinks.append(rr.GrpcSink(viewer))
        self.enabled = bool(sinks)
        self.streaming_to = viewer
        """The viewer address the run streams to, or None."""

        self._groups = _joint_groups(scene)
        self._robot = RobotTransforms(scene.model)
        self._trees: dict[int, TreeEdges] = {}
        self._plan_iteration = 0
        self._last_snapshot = 0
        self._pending: list[SimSteps] = []
        self._flushed_at: float | None = None
        self._sim_last_t = -math.inf
        self._sim_last_step: SimSteps | None = None
        self._frame_last = -1
        self._phase_last = -1
        self._sim_stats = _SimStats()
        self._trajectory_result = None
        self._sim_frame_logged_t: float | None = None

        if not self.enabled:
            return
        scenario = scene.scenario
        cube_middle = (np.array(scenario.cube_start.xyz) + scenario.cube_goal.xyz) / 2
        # The camera looks halfway between the robot's base and the cube, a little higher.
        target = (cube_middle + scenario.robot_base.xyz) / 2 + np.array([0.0, 0.0, 0.05])
        blueprint = build_blueprint([g.name for g in self._groups], look_target=target)
        self._rec.set_sinks(*sinks, default_blueprint=blueprint)
        self._rec.send_recording_name(self.name)
        self._rec.send_property(
            "run",
            rr.AnyValues(scenario=scene.scenario.name, seed=self.seed, utc_time=self.utc_time_iso),
        )
        self._guarded(self._log_scene, visuals)
        for warning in self._warnings:
            self._log_text(warning, "WARN")

    # ------------------------------------------------------------------ public

    @property
    def name(self) -> str:
        """`<scenario>-<UTC time>-<seed>`: the file's name without its extension."""
        return recording_name(self.scene.scenario.name, self.started, self.seed)

    @property
    def utc_time_iso(self) -> str:
        return self.started.strftime("%Y-%m-%dT%H:%M:%SZ")

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def warnings(self) -> tuple[str, ...]:
        """What could not be done as asked (no viewer to stream to, ...), in sentences."""
        return tuple(self._warnings)

    @property
    def errors(self) -> tuple[str, ...]:
        """Problems met while recording (each also logged to ``log``)."""
        return tuple(self._errors)

    @property
    def sidecar_path(self) -> Path | None:
        return None if self._final is None else self._final.with_suffix(".json")

    def __call__(self, event) -> None:
        close = False
        with self._lock:
            if self._closed or not self.enabled:
                return
            if self._first_event_at is None:
                self._first_event_at = time.monotonic()
            self._guarded(self._handle, event)
            if isinstance(event, StageFinished):
                last = event.name == self.stages[-1]
                close = last or not event.result.ok
        if close:
            self._guarded(self.close)

    @property
    def run_finished(self) -> bool:
        """Whether the run got to its end: its last stage finished, or a stage failed (the
        pipeline stops there) other than by being cancelled."""
        if not self._verdicts:
            return False
        last = list(self._verdicts.values())[-1]
        if last.reason == "cancelled":
            return False
        return last.name == self.stages[-1] or not last.ok

    def close(self) -> Path | None:
        """Finish the recording: send what is buffered, rename the file, write the sidecar.

        Idempotent. Returns the .rrd path (None when nothing was saved): the reserved name,
        or ``<name>.incomplete.rrd`` when the run did not get to its end or the file could
        not be written whole (`failure` then says why, naming the file and the cause)."""
        with self._lock:
            if self._closed:
                return self.path
            self._closed = True
            self._finished_at = time.monotonic()
            if self.enabled:
                if self._final is not None and not self.run_finished:
                    self._final = incomplete_path(self._final)
                self._guarded(self._flush_sim)
                self._guarded(self._log_final_frame)
                self._guarded(self._log_trajectory)
                self._guarded(self._log_report)
                try:
                    self._rec.flush(timeout_sec=10.0)
                except Exception as error:  # a lost viewer must not lose the file
                    if self._partial is None:
                        self._warnings.append(f"flushing the recording failed: {error}")
                    else:  # the file writer stopped: the file is cut where it stopped
                        cut = _write_failure(self._partial, error)
                        if not self._final.stem.endswith(INCOMPLETE):
                            self._final = incomplete_path(self._final)
                        self._failure = f"{self._final}: {cut}"
                self._rec.disconnect()
            # A dropped stream keeps its two threads (sender, chunk batcher) until rerun
            # sweeps orphaned recordings (rerun-io/rerun#2116): drop ours and sweep.
            self._rec = None
            rr.bindings.flush_and_cleanup_orphaned_recordings()
            if not self.enabled:
                return None
            if self._partial is not None:
                try:
                    self._partial.replace(self._final)
                except OSError as error:
                    self._failure = f"{self._partial}: cannot be renamed ({error.strerror})"
                    return None
                self.path = self._final
                try:
                    write_text_atomically(self.sidecar_path, strict_json(self.sidecar()))
                except OSError as error:  # a WriteError: the file and the cause
                    self._failure = "; ".join(filter(None, (self._failure, f"sidecar {error}")))
            return self.path

    @property
    def failure(self) -> str | None:
        """Why the recording's files are not whole (the .rrd cut short, the sidecar not
        written: the path and the cause), or None. The .rrd is then named incomplete."""
        return self._failure

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def sidecar(self) -> dict:
        """What the sidecar JSON says: scenario, seed, time, verdicts, metrics, durations."""
        end = self._finished_at if self._finished_at is not None else time.monotonic()
        start = self._first_event_at if self._first_event_at is not None else self._created_at
        return {
            "format": SIDECAR_FORMAT,
            "file": None if self._final is None else self._final.name,
            "scenario": self.scene.scenario.name,
            "scenario_source": self.scene.scenario.source,
            "seed": self.seed,
            "utc_time": self.utc_time_iso,
            "recording_id": self.recording_id,
            "planned_stages": list(self.stages),
            "complete": all(name in self._verdicts for name in self.stages),
            "duration_s": round(end - start, 6),
            "sim_duration_s": self._sim_stats.duration(),
            "stages": {name: dataclasses.asdict(v) for name, v in self._verdicts.items()},
            "metrics": self._metrics,
            "warnings": list(self._warnings),
            "errors": list(self._errors),
            "failure": self._failure,
        }

    def report(self) -> str:
        """The run's report as markdown (also logged to the ``report`` entity)."""
        scenario = self.scene.scenario
        lines = [
            f"# {scenario.name}, seed {self.seed}",
            "",
            f"Recorded {self.utc_time_iso}"
            + (f" to `{self._final.name}`" if self._final else "")
            + f" from `{scenario.source}`.",
            "",
            "| stage | ok | reason | message |",
            "| --- | --- | --- | --- |",
        ]
        for name in self.stages + tuple(n for n in self._verdicts if n not in self.stages):
            verdict = self._verdicts.get(name)
            if verdict is None:
                lines.append(f"| {name} | - | not run | |")
            else:
                mark = "yes" if verdict.ok else "**no**"
                lines.append(f"| {name} | {mark} | {verdict.reason} | {verdict.message} |")
        metrics = _flatten(self._metrics)
        if metrics:
            lines += ["", "## Metrics", ""]
            lines += [f"- {key}: {_format_value(value)}" for key, value in metrics.items()]
        for title, items in (("Warnings", self._warnings), ("Recorder errors", self._errors)):
            if items:
                lines += ["", f"## {title}", ""] + [f"- {item}" for item in items]
        return "\n".join(lines) + "\n"

    # ------------------------------------------------------------------ setup

    def _target_path(self) -> Path:
        if self.options.path is not None:
            return Path(self.options.path)
        directory = Path(self.options.directory or default_recordings_dir())
        return directory / f"{self.name}.rrd"

    def _viewer_url(self) -> str | None:
        options = self.options
        if options.connect:
            url = options.connect
        elif options.spawn:
            problem = _cannot_spawn()
            if problem:
                self._warnings.append(f"no viewer spawned: {problem}")
                return None
            self._rec.spawn(port=options.spawn_port, connect=False)  # starts the process only
            url = f"rerun+http://127.0.0.1:{options.spawn_port}/proxy"
        else:
            return None
        if not _reachable(url, options.viewer_timeout):
            self._warnings.append(f"no rerun viewer answers at {url}: not streaming to it")
            return None
        return url

    def _log_scene(self, visuals):
        rec, scene = self._rec, self.scene
        scenario = scene.scenario
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        if visuals is None:
            visuals = load_robot_visuals(scene)
        for visual in visuals:
            entity = self._robot.visual_entity(visual)
            rec.log(entity, _transform(visual.placement), static=True)
            rec.log(
                entity,
                rr.Mesh3D(
                    vertex_positions=visual.vertices,
                    triangle_indices=visual.triangles,
                    vertex_normals=visual.normals,
                    albedo_factor=visual.color,
                ),
                static=True,
            )
        for geometry in scene.visual_model.geometryObjects:
            name = geometry.name
            if scene_box(name) in (None, "cube") or not hasattr(geometry.geometry, "halfSide"):
                continue
            entity = "world/table" if name == "table" else f"world/obstacles/{scene_box(name)}"
            rec.log(
                entity,
                _boxes(geometry.placement, geometry.geometry.halfSide, geometry.meshColor),
                static=True,
            )
        half = np.array(scenario.cube.size) / 2
        for entity, placement, color in (  # the page's colours (workbench.palette)
            ("world/cube_start", scenario.cube_start.se3(), (*START, 255)),
            ("world/cube_goal", scenario.cube_goal.se3(), (*GOAL, 255)),
        ):
            rec.log(entity, _boxes(placement, half, color, solid=False), static=True)
        rec.log("world/cube", _boxes(pin.SE3.Identity(), half, (*CARRIED, 255)), static=True)
        rec.log(
            "world/cube_ref",
            _boxes(pin.SE3.Identity(), half, (*CARRIED, 90), solid=False),
            static=True,
        )
        self._log_series_styles()
        self._log_joint_limits()
        # Index 0 of every timeline: the rest posture, the cube at its start.
        zero = _indexes(plan=[0], path=[0], sim=[0.0])
        self._log_robot(zero, scene.q_rest[None])
        self._log_cubes("world/cube", zero, [pin.SE3ToXYZQUAT(scenario.cube_start.se3())])
        self._log_report()

    def _log_joint_limits(self):
        model = self.scene.model
        for group in self._groups:
            self._rec.log(
                f"robot/limits/{group.name}",
                rr.AnyValues(
                    joint=list(group.joints),
                    lower=self.scene.lower[group.iq],
                    upper=self.scene.upper[group.iq],
                    velocity=model.velocityLimit[group.iv],
                    effort=model.effortLimit[group.iv],
                ),
                static=True,
            )

    def _log_series_styles(self):
        rec = self._rec
        for group in self._groups:
            colors = [_PALETTE[i % len(_PALETTE)] for i in group.iv]
            light = [tuple(int(c + (255 - c) * 0.55) for c in color) for color in colors]
            styles = {
                "q": (colors, "", 1.5),
                "q_ref": (light, " ref", 1.0),
                "dq": (colors, "", 1.5),
                "dq_ref": (light, " ref", 1.0),
                "tau": (colors, "", 1.5),
                "tracking_error": (colors, "", 1.5),
            }
            for quantity, (palette, suffix, width) in styles.items():
                names = [f"{joint}{suffix}" for joint in group.joints]
                style = rr.SeriesLines(colors=palette, names=names, widths=width)
                rec.log(f"sim/joints/{group.name}/{quantity}", style, static=True)
            for quantity in ("q", "dq", "ddq"):
                style = rr.SeriesLines(colors=colors, names=list(group.joints))
                rec.log(f"trajectory/joints/{group.name}/{quantity}", style, static=True)
            style = rr.SeriesLines(colors=colors, names=list(group.joints))
            rec.log(f"plan/path/joints/{group.name}/q", style, static=True)
        rec.log(
            "plan/tree_nodes",
            rr.SeriesLines(
                names=["tree 0 (from the start)", "tree 1 (from the goal)"],
                colors=list(TREE_COLORS[:2]),
            ),
            static=True,
        )
        left_right = rr.SeriesLines(names=["left", "right"], colors=[_PALETTE[0], _PALETTE[3]])
        rec.log("sim/hands/position_error", left_right, static=True)
        rec.log("sim/hands/rotation_error", left_right, static=True)
        for entity, name in (
            ("sim/cube/goal_position_error", "to goal"),
            ("sim/cube/goal_rotation_error", "to goal"),
            ("sim/cube/ref_position_error", "to planned cube"),
            ("sim/grasp/force", "force"),
        ):
            rec.log(entity, rr.SeriesLines(names=[name]), static=True)
        rec.log(
            "sim/contacts",
            rr.SeriesLines(
                names=["robot-obstacle", "robot-table", "cube-hands"],
                colors=[_PALETTE[3], _PALETTE[1], _PALETTE[2]],
                interpolation_mode=rr.components.InterpolationMode.StepAfter,
            ),
            static=True,
        )

    # ------------------------------------------------------------------ events

    def _handle(self, event):
        if isinstance(event, TreeExtended):
            self._on_tree_extended(event)
        elif isinstance(event, SimSteps):
            self._on_sim_steps(event)
        elif isinstance(event, StageStarted):
            self._log_text(f"{event.name}: started")
        elif isinstance(event, StageFinished):
            self._on_stage_finished(event)
        elif isinstance(event, PathFound) and event.phase != "carry":
            self._log_text(f"plan: {event.phase} found ({len(event.path)} waypoints)")
        elif isinstance(event, PathFound):
            self._plan_iteration = max(self._plan_iteration, int(event.iteration))
            self._log_path("world/plan/path_found", event.path, _indexes(plan=[event.iteration]))
            self._log_text(f"plan: first carry path found at iteration {event.iteration}")
        elif isinstance(event, PathImproved):
            self._log_path("world/plan/path", event.path, _indexes(plan=[self._plan_iteration]))

    def _on_tree_extended(self, event: TreeExtended):
        tree = self._trees.get(event.tree)
        if tree is None:
            tree = self._trees[event.tree] = TreeEdges()
        tree.add(event.parent_index, event.node_index, event.placement.translation)
        self._plan_iteration = max(self._plan_iteration, int(event.iteration))
        interval = max(self.options.tree_every, self._last_snapshot // 10)
        if self._plan_iteration >= self._last_snapshot + interval:
            self._log_trees(self._plan_iteration)

    def _on_sim_steps(self, steps: SimSteps):
        self._pending.append(steps)
        now = time.monotonic()
        if self._flushed_at is None:
            self._flushed_at = now
        elif now - self._flushed_at >= self.options.flush_every:
            self._flush_sim()
            self._flushed_at = now

    def _on_stage_finished(self, event: StageFinished):
        name, result = event.name, event.result
        verdict = StageVerdict(name, bool(result.ok), str(result.reason), str(result.message))
        self._verdicts[name] = verdict
        self._metrics[name] = _plain(result.figures())
        handler = {
            "grasp": self._on_grasp,
            "plan": self._on_plan,
            "trajectory": self._on_trajectory,
            "control": self._on_control,
        }.get(name)
        if handler is not None:
            self._guarded(handler, result)
        # After the handler: the verdict is logged where the stage's data ends.
        level = "INFO" if verdict.ok else "ERROR"
        self._log_text(f"{name}: {verdict.reason}: {verdict.message}", level)
        self._log_report()

    def _on_grasp(self, result: GraspStageResult):
        if result.start.ok:
            # The planner starts from the start grasp: pose the robot there.
            self._log_robot(_indexes(plan=[0], path=[0]), np.asarray(result.start.q)[None])

    def _on_plan(self, result: TaskPlan):
        carry = result.carry
        final = max(self._plan_iteration, carry.stats.iterations if carry is not None else 0)
        self._plan_iteration = final
        if carry is not None and carry.trees:
            self._trees = {
                index: TreeEdges.whole(tree.segments(), len(tree))
                for index, tree in enumerate(carry.trees)
            }
        self._log_trees(final)
        everywhere = _indexes(plan=[final], path=[0], sim=[0.0])
        for phase in result.phases:
            # On every timeline: seen as the planner's result, along the path, and in the sim.
            if phase.name == "carry":
                self._log_path("world/plan/path", phase.path, everywhere)
            else:
                self._log_hands(f"world/plan/hands/{phase.name}", phase, everywhere)
        if result.phases:
            self._log_along_path(result)

    def _on_trajectory(self, result: TaskTrajectoryResult):
        # Logged once the simulation says where its carry phase starts (or at close).
        self._trajectory_result = result.trajectory

    def _on_control(self, result: ControlResult):
        self._flush_sim()
        steps = result.steps
        if len(steps):
            unlogged = np.flatnonzero(steps.t > self._sim_last_t)
            if len(unlogged):
                self._log_sim(_take(steps, unlogged))
        self._log_final_frame()
        self._log_trajectory()
        self._metrics["control"]["recorded"] = self._sim_stats.summary()

    # ------------------------------------------------------------------ planning

    def _log_trees(self, iteration: int):
        self._last_snapshot = iteration
        if not self._trees:
            return
        rec = self._rec
        rec.set_time(PLAN_TIMELINE, sequence=int(iteration))
        for index, tree in sorted(self._trees.items()):
            color = TREE_COLORS[index % len(TREE_COLORS)]
            rec.log(
                f"world/plan/trees/{index}",
                rr.LineStrips3D(tree.segments, radii=0.0025, colors=color),
            )
        counts = [tree.node_count for _, tree in sorted(self._trees.items())]
        rec.log("plan/tree_nodes", rr.Scalars(counts))
        rec.reset_time()

    def _log_path(self, entity: str, path, indexes):
        positions = path.cube_positions
        color = (255, 140, 0) if entity.endswith("found") else (230, 40, 40)
        strip = rr.LineStrips3D.columns(strips=[positions], radii=[0.004], colors=[color])
        self._rec.send_columns(entity, indexes=indexes, columns=strip.partition([1]))

    def _log_hands(self, entity: str, phase, indexes):
        """The two hands' paths of one phase, as two line strips."""
        hands = np.array(
            [[h.translation for h in self.scene.hand_placements(q)] for q in phase.path.q]
        )
        color = PHASE_COLORS.get(phase.name, CARRIED)
        strips = rr.LineStrips3D.columns(
            strips=[hands[:, 0], hands[:, 1]], radii=[0.003, 0.003], colors=[color, color]
        )
        self._rec.send_columns(entity, indexes=indexes, columns=strips.partition([2]))

    def _log_along_path(self, plan):
        """The robot and the cube along the task's waypoints, phase after phase, and the
        phases' names where they start."""
        path = plan.path
        indexes = _indexes(path=np.arange(len(path)))
        q = np.asarray(path.q, dtype=float)
        for group in self._groups:
            self._send_scalars(f"plan/path/joints/{group.name}/q", indexes, q[:, group.iq])
        self._log_robot(indexes, q)
        self._log_cubes("world/cube", indexes, [pin.SE3ToXYZQUAT(p) for p in path.placements])
        names = [p.name for p in plan.phases]
        self._rec.send_columns(
            "plan/phase",
            indexes=_indexes(path=plan.phase_starts()),
            columns=rr.TextLog.columns(text=names, level=["INFO"] * len(names)),
        )

    # ------------------------------------------------------------------ simulation

    def _flush_sim(self):
        if not self._pending:
            return
        steps = self._pending[0] if len(self._pending) == 1 else SimSteps.concatenate(self._pending)
        self._pending = []
        fresh = np.flatnonzero(steps.t > self._sim_last_t)
        if len(fresh) < len(steps):
            steps = _take(steps, fresh)
        if len(steps):
            self._log_sim(steps)

    def _log_sim(self, steps: SimSteps):
        """Every step's scalars in columns, the 3D placements at `transform_rate`."""
        k = len(steps)
        indexes = _indexes(sim=steps.t)
        error = steps.q_ref - steps.q
        for group in self._groups:
            prefix = f"sim/joints/{group.name}"
            self._send_scalars(f"{prefix}/q", indexes, steps.q[:, group.iq])
            self._send_scalars(f"{prefix}/q_ref", indexes, steps.q_ref[:, group.iq])
            self._send_scalars(f"{prefix}/dq", indexes, steps.dq[:, group.iv])
            self._send_scalars(f"{prefix}/dq_ref", indexes, steps.dq_ref[:, group.iv])
            self._send_scalars(f"{prefix}/tau", indexes, steps.tau[:, group.iv])
            self._send_scalars(f"{prefix}/tracking_error", indexes, error[:, group.iq])
        hands = steps.hand_errors
        self._send_scalars("sim/hands/position_error", indexes, hands[:, [0, 2]])
        self._send_scalars("sim/hands/rotation_error", indexes, hands[:, [1, 3]])
        goal = pin.SE3ToXYZQUAT(self.scene.scenario.cube_goal.se3())
        goal_position = np.linalg.norm(steps.cube[:, :3] - goal[:3], axis=1)
        goal_rotation = quaternion_angle(steps.cube[:, 3:], goal[3:])
        ref_position = np.linalg.norm(steps.cube[:, :3] - steps.cube_ref[:, :3], axis=1)
        self._send_scalars("sim/cube/goal_position_error", indexes, goal_position[:, None])
        self._send_scalars("sim/cube/goal_rotation_error", indexes, goal_rotation[:, None])
        self._send_scalars("sim/cube/ref_position_error", indexes, ref_position[:, None])
        self._send_scalars("sim/grasp/force", indexes, np.reshape(steps.force, (k, 1)))
        self._send_scalars("sim/contacts", indexes, np.asarray(steps.contacts, dtype=float))
        self._log_phases(steps)

        frames = np.floor(steps.t * self.options.transform_rate).astype(np.int64)
        chosen = np.flatnonzero(np.diff(frames, prepend=self._frame_last) != 0)
        self._frame_last = int(frames[-1])
        if len(chosen):
            self._log_placements(_take(steps, chosen))

        self._sim_last_t = float(steps.t[-1])
        self._sim_last_step = _take(steps, np.array([k - 1]))
        self._sim_frame_logged_t = float(steps.t[chosen[-1]]) if len(chosen) else None
        self._sim_stats.add(steps, error, goal_position, goal_rotation)

    def _log_phases(self, steps: SimSteps):
        phase = np.asarray(steps.phase, dtype=np.int64)
        changes = np.flatnonzero(np.diff(phase, prepend=self._phase_last) != 0)
        self._phase_last = int(phase[-1])
        if not len(changes):
            return
        names = [PHASES[p] if 0 <= p < len(PHASES) else f"phase {p}" for p in phase[changes]]
        self._rec.send_columns(
            "sim/phase",
            indexes=_indexes(sim=steps.t[changes]),
            columns=rr.TextLog.columns(text=names, level=["INFO"] * len(names)),
        )

    def _log_placements(self, steps: SimSteps):
        indexes = _indexes(sim=steps.t)
        self._log_robot(indexes, steps.q)
        self._log_cubes("world/cube", indexes, steps.cube)
        self._log_cubes("world/cube_ref", indexes, steps.cube_ref)

    def _log_final_frame(self):
        """The run's last step in 3D, when decimation skipped it."""
        last = self._sim_last_step
        if last is not None and self._sim_frame_logged_t != self._sim_last_t:
            self._log_placements(last)
            self._sim_frame_logged_t = self._sim_last_t

    def _log_trajectory(self):
        trajectory, self._trajectory_result = self._trajectory_result, None
        if trajectory is None:
            return
        duration = float(trajectory.duration)
        count = max(2, int(math.ceil(duration * self.options.trajectory_rate)) + 1)
        times = np.linspace(0.0, duration, count)
        q, dq, ddq = (np.asarray(a, dtype=float) for a in trajectory.evaluate(times))
        indexes = _indexes(sim=times)
        for group in self._groups:
            prefix = f"trajectory/joints/{group.name}"
            self._send_scalars(f"{prefix}/q", indexes, q[:, group.iq])
            self._send_scalars(f"{prefix}/dq", indexes, dq[:, group.iv])
            self._send_scalars(f"{prefix}/ddq", indexes, ddq[:, group.iv])
        cube = trajectory.cube_placements(times)
        if cube is None:  # a free motion of the arms: no cube to draw
            return
        cube = np.asarray(cube, dtype=float)
        strip = rr.LineStrips3D.columns(strips=[cube[:, :3]], radii=[0.002], colors=[(40, 90, 230)])
        self._rec.send_columns(
            "world/trajectory/cube", indexes=_indexes(sim=[0.0]), columns=strip.partition([1])
        )

    # ------------------------------------------------------------------ low level

    def _send_scalars(self, entity: str, indexes, values: np.ndarray):
        """One entity, one row per time, one instance per column of `values` (k, m)."""
        values = np.ascontiguousarray(values, dtype=np.float64)
        k, m = values.shape
        column = rr.ComponentColumn(
            rr.Scalars.descriptor_scalars(),
            rr.components.ScalarBatch(values.reshape(-1)),
            lengths=np.full(k, m),
        )
        self._rec.send_columns(entity, indexes=indexes, columns=[column])

    def _log_robot(self, indexes, q: np.ndarray):
        """Each link's placement in its parent link's frame at each row of q, in columns."""
        for entity, translations, quaternions in self._robot.transforms(q):
            self._send_transforms(entity, indexes, translations, quaternions)

    def _send_transforms(self, entity: str, indexes, translations, quaternions):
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
        self._rec.send_columns(entity, indexes=indexes, columns=columns)

    def _log_cubes(self, entity: str, indexes, placements):
        """Cube placements as xyzquat rows (k, 7)."""
        placements = np.asarray(placements, dtype=float).reshape(-1, 7)
        self._send_transforms(entity, indexes, placements[:, :3], placements[:, 3:])

    def _log_text(self, text: str, level: str = "INFO"):
        # On every timeline, where the run has got to, so that the Events view lists it
        # whichever timeline is shown (a row only shows on the timelines it is indexed on).
        rec = self._rec
        rec.set_time(PLAN_TIMELINE, sequence=self._plan_iteration)
        rec.set_time(PATH_TIMELINE, sequence=0)
        rec.set_time(SIM_TIMELINE, duration=max(self._sim_last_t, 0.0))
        rec.log("log", rr.TextLog(text, level=level))
        rec.reset_time()

    def _log_report(self):
        self._rec.log(
            "report", rr.TextDocument(self.report(), media_type=rr.MediaType.MARKDOWN), static=True
        )

    def _guarded(self, action, *args):
        """Run `action`; a failure is kept and logged, never raised into the run."""
        try:
            return action(*args)
        except Exception as error:  # the recorder must not break the run
            message = f"{getattr(action, '__name__', 'recorder')}: {type(error).__name__}: {error}"
            self._errors.append(message)
            if self.enabled and not self._closed:
                with contextlib.suppress(Exception):  # already kept in `errors`
                    self._log_text(message, "ERROR")
            return None


def _write_failure(path: Path, error: Exception) -> str:
    """Why rerun's file writer stopped: it says only that it did, so the cause comes from
    writing a little to the file here (`No space left on device`), which is then cut back;
    rerun's own message when that write works."""
    try:
        size = path.stat().st_size
        descriptor = os.open(path, os.O_WRONLY | os.O_APPEND)
        try:
            probe = memoryview(bytes(1 << 16))
            while probe:
                probe = probe[os.write(descriptor, probe) :]
            os.fsync(descriptor)
        finally:
            try:
                os.ftruncate(descriptor, size)
            finally:
                os.close(descriptor)
    except OSError as cause:
        return f"cut short ({cause.strerror or cause})"
    return f"cut short ({error})"


class _SimStats:
    """Running figures of the simulated run, for the sidecar and the report."""

    def __init__(self):
        self.steps = 0
        self.last_t: float | None = None
        self.max_tracking_error = 0.0
        self.max_carry_hand_position = 0.0
        self.max_carry_hand_rotation = 0.0
        self.max_force = 0.0
        self.robot_obstacle_contact_steps = 0
        self.robot_table_contact_steps = 0
        self.final_goal_position: float | None = None
        self.final_goal_rotation: float | None = None

    def add(self, steps: SimSteps, error, goal_position, goal_rotation):
        self.steps += len(steps)
        self.last_t = float(steps.t[-1])
        self.max_tracking_error = max(self.max_tracking_error, float(np.max(np.abs(error))))
        carry = np.asarray(steps.phase) == PHASES.index("carry")
        if np.any(carry):
            hands = steps.hand_errors[carry]
            self.max_carry_hand_position = max(
                self.max_carry_hand_position, float(np.max(hands[:, [0, 2]]))
            )
            self.max_carry_hand_rotation = max(
                self.max_carry_hand_rotation, float(np.max(hands[:, [1, 3]]))
            )
        self.max_force = max(self.max_force, float(np.max(steps.force)))
        contacts = np.asarray(steps.contacts)
        self.robot_obstacle_contact_steps += int(np.count_nonzero(contacts[:, 0]))
        self.robot_table_contact_steps += int(np.count_nonzero(contacts[:, 1]))
        self.final_goal_position = float(goal_position[-1])
        self.final_goal_rotation = float(goal_rotation[-1])

    def duration(self) -> float | None:
        return self.last_t

    def summary(self) -> dict:
        return {
            "steps": self.steps,
            "sim_duration_s": self.last_t,
            "max_tracking_error_rad": self.max_tracking_error,
            "max_carry_hand_position_error_m": self.max_carry_hand_position,
            "max_carry_hand_rotation_error_rad": self.max_carry_hand_rotation,
            "max_force_n": self.max_force,
            "robot_obstacle_contact_steps": self.robot_obstacle_contact_steps,
            "robot_table_contact_steps": self.robot_table_contact_steps,
            "final_cube_goal_position_error_m": self.final_goal_position,
            "final_cube_goal_rotation_error_rad": self.final_goal_rotation,
        }


# ---------------------------------------------------------------------------- helpers


def _joint_groups(scene: Scene) -> tuple[_Group, ...]:
    """Torso, left arm, right arm (`Scene.joint_groups`) with their q and v indices."""
    model = scene.model
    groups = []
    for group, names in scene.joint_groups:
        joints = [model.joints[model.getJointId(n)] for n in names]
        groups.append(
            _Group(
                group,
                tuple(names),
                np.array([j.idx_v for j in joints]),  # q has one coordinate per dof
                np.array([j.idx_v for j in joints]),
            )
        )
    return tuple(groups)


def _indexes(plan=None, path=None, sim=None) -> list[rr.TimeColumn]:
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


def _take(steps: SimSteps, rows: np.ndarray) -> SimSteps:
    return SimSteps(**{name: getattr(steps, name)[rows] for name in SimSteps.__dataclass_fields__})


def _transform(placement: pin.SE3) -> rr.Transform3D:
    xyzquat = pin.SE3ToXYZQUAT(placement)
    return rr.Transform3D(translation=xyzquat[:3], quaternion=xyzquat[3:])


def _boxes(placement: pin.SE3, half_size, color, solid: bool = True) -> rr.Boxes3D:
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


def _reachable(url: str, timeout_s: float) -> bool:
    """Whether something accepts TCP connections at the viewer address `url`.

    rerun's gRPC sink stalls set_sinks and disconnect by 5 s each when nothing listens."""
    parsed = urllib.parse.urlparse(url)
    host = parsed.hostname or "127.0.0.1"
    port = parsed.port or DEFAULT_VIEWER_PORT
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return True
    except OSError:
        return False


def _cannot_spawn() -> str | None:
    """Why no viewer can be spawned here, or None."""
    if shutil.which("rerun") is None:
        return "the rerun executable is not on PATH"
    on_linux = sys.platform.startswith("linux")
    if on_linux and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "no display (neither DISPLAY nor WAYLAND_DISPLAY is set)"
    return None


def _plain(figures):
    """A stage's figures as strict JSON for the sidecar: numpy scalars as Python numbers,
    non-finite numbers as None (JSON has no NaN)."""
    if isinstance(figures, dict):
        return {str(key): _plain(value) for key, value in figures.items()}
    if isinstance(figures, (list, tuple)):
        return [_plain(value) for value in figures]
    if isinstance(figures, np.generic):
        figures = figures.item()
    if isinstance(figures, float) and not math.isfinite(figures):
        return None
    return figures


def _flatten(value, prefix: str = "") -> dict:
    if isinstance(value, dict):
        flat = {}
        for key, item in value.items():
            flat.update(_flatten(item, f"{prefix}{key}."))
        return flat
    return {prefix[:-1]: value} if prefix else {}


def _format_value(value) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)
