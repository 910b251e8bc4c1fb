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

The entity paths, and what each holds: `workbench.record.entities`. Per-joint scalars
are grouped so that a 1 kHz run costs few rows: rerun's cost is per row and per call
(examples/record_overhead.py measures it). Every simulated step's scalars are kept; the 3D
placements are kept at `RecorderOptions.transform_rate`.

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
import threading
import time
import uuid
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
import rerun as rr

import workbench.record.columns as cols
from workbench.events import (
    PathFound,
    PathImproved,
    SimSteps,
    StageFinished,
    StageStarted,
    TreeExtended,
)
from workbench.files import strict_json, write_text_atomically
from workbench.palette import CARRIED
from workbench.palette import PHASES as PHASE_COLORS
from workbench.palette import TREES as TREE_COLORS
from workbench.record import entities as e
from workbench.record.blueprint import build_blueprint
from workbench.record.options import RecorderOptions
from workbench.record.simulation import SimulationLog
from workbench.record.sinks import (
    cannot_spawn_viewer,
    viewer_reachable,
    write_failure,
)
from workbench.record.static import joint_groups, log_scene
from workbench.record.summary import flatten, format_value, plain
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
from workbench.robot_visuals import LinkVisual, RobotTransforms
from workbench.scene import Scene
from workbench.tree_edges import TreeEdges

if TYPE_CHECKING:
    from workbench.control import ControlResult
    from workbench.stages import GraspStageResult
    from workbench.task import TaskPlan
    from workbench.task_trajectory import TaskTrajectoryResult


# ---------------------------------------------------------------------------- recorder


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

        self._groups = joint_groups(scene)
        self._robot = RobotTransforms(scene.model)
        self._trees: dict[int, TreeEdges] = {}
        self._plan_iteration = 0
        self._last_snapshot = 0
        self._sim = SimulationLog(
            self._rec,
            self._robot,
            self._groups,
            scene.scenario.cube_goal.se3(),
            options.transform_rate,
        )
        self._flushed_at: float | None = None
        self._trajectory_result = None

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
        self._guarded(self._log_static, visuals)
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
                self._guarded(self._sim.flush)
                self._guarded(self._sim.log_final_frame)
                self._guarded(self._log_trajectory)
                self._guarded(self._log_report)
                try:
                    self._rec.flush(timeout_sec=10.0)
                except Exception as error:  # a lost viewer must not lose the file
                    if self._partial is None:
                        self._warnings.append(f"flushing the recording failed: {error}")
                    else:  # the file writer stopped: the file is cut where it stopped
                        cut = write_failure(self._partial, error)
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
            "sim_duration_s": self._sim.stats.duration(),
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
        metrics = flatten(self._metrics)
        if metrics:
            lines += ["", "## Metrics", ""]
            lines += [f"- {key}: {format_value(value)}" for key, value in metrics.items()]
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
            problem = cannot_spawn_viewer()
            if problem:
                self._warnings.append(f"no viewer spawned: {problem}")
                return None
            self._rec.spawn(port=options.spawn_port, connect=False)  # starts the process only
            url = f"rerun+http://127.0.0.1:{options.spawn_port}/proxy"
        else:
            return None
        if not viewer_reachable(url, options.viewer_timeout):
            self._warnings.append(f"no rerun viewer answers at {url}: not streaming to it")
            return None
        return url

    def _log_static(self, visuals):
        log_scene(self._rec, self.scene, self._robot, self._groups, visuals)
        self._log_report()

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
            self._log_path(e.PATH_FOUND, event.path, cols.indexes(plan=[event.iteration]))
            self._log_text(f"plan: first carry path found at iteration {event.iteration}")
        elif isinstance(event, PathImproved):
            self._log_path(e.PATH, event.path, cols.indexes(plan=[self._plan_iteration]))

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
        self._sim.pending.append(steps)
        now = time.monotonic()
        if self._flushed_at is None:
            self._flushed_at = now
        elif now - self._flushed_at >= self.options.flush_every:
            self._sim.flush()
            self._flushed_at = now

    def _on_stage_finished(self, event: StageFinished):
        name, result = event.name, event.result
        verdict = StageVerdict(name, bool(result.ok), str(result.reason), str(result.message))
        self._verdicts[name] = verdict
        self._metrics[name] = plain(result.figures())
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
            cols.send_robot(
                self._rec,
                self._robot,
                cols.indexes(plan=[0], path=[0]),
                np.asarray(result.start.q)[None],
            )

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
        everywhere = cols.indexes(plan=[final], path=[0], sim=[0.0])
        for phase in result.phases:
            # On every timeline: seen as the planner's result, along the path, and in the sim.
            if phase.name == "carry":
                self._log_path(e.PATH, phase.path, everywhere)
            else:
                self._log_hands(e.hands(phase.name), phase, everywhere)
        if result.phases:
            self._log_along_path(result)

    def _on_trajectory(self, result: TaskTrajectoryResult):
        # Logged once the simulation says where its carry phase starts (or at close).
        self._trajectory_result = result.trajectory

    def _on_control(self, result: ControlResult):
        self._sim.flush()
        self._sim.log_unsent(result.steps)
        self._sim.log_final_frame()
        self._log_trajectory()
        self._metrics["control"]["recorded"] = self._sim.stats.summary()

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
                e.tree(index),
                rr.LineStrips3D(tree.segments, radii=0.0025, colors=color),
            )
        counts = [tree.node_count for _, tree in sorted(self._trees.items())]
        rec.log(e.TREE_NODES, rr.Scalars(counts))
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
        indexes = cols.indexes(path=np.arange(len(path)))
        q = np.asarray(path.q, dtype=float)
        for group in self._groups:
            cols.send_scalars(
                self._rec, e.joints(e.PATH_JOINTS, group.name, "q"), indexes, q[:, group.iq]
            )
        cols.send_robot(self._rec, self._robot, indexes, q)
        cols.send_cubes(self._rec, e.CUBE, indexes, [pin.SE3ToXYZQUAT(p) for p in path.placements])
        names = [p.name for p in plan.phases]
        self._rec.send_columns(
            e.PATH_PHASE,
            indexes=cols.indexes(path=plan.phase_starts()),
            columns=rr.TextLog.columns(text=names, level=["INFO"] * len(names)),
        )

    def _log_trajectory(self):
        trajectory, self._trajectory_result = self._trajectory_result, None
        if trajectory is None:
            return
        duration = float(trajectory.duration)
        count = max(2, int(math.ceil(duration * self.options.trajectory_rate)) + 1)
        times = np.linspace(0.0, duration, count)
        q, dq, ddq = (np.asarray(a, dtype=float) for a in trajectory.evaluate(times))
        indexes = cols.indexes(sim=times)
        for group in self._groups:
            prefix = f"{e.TRAJECTORY_JOINTS}/{group.name}"
            cols.send_scalars(self._rec, f"{prefix}/q", indexes, q[:, group.iq])
            cols.send_scalars(self._rec, f"{prefix}/dq", indexes, dq[:, group.iv])
            cols.send_scalars(self._rec, f"{prefix}/ddq", indexes, ddq[:, group.iv])
        cube = trajectory.cube_placements(times)
        if cube is None:  # a free motion of the arms: no cube to draw
            return
        cube = np.asarray(cube, dtype=float)
        strip = rr.LineStrips3D.columns(strips=[cube[:, :3]], radii=[0.002], colors=[CARRIED])
        self._rec.send_columns(
            e.TRAJECTORY_CUBE, indexes=cols.indexes(sim=[0.0]), columns=strip.partition([1])
        )

    # ------------------------------------------------------------------ low level

    def _log_text(self, text: str, level: str = "INFO"):
        # On every timeline, where the run has got to, so that the Events view lists it
        # whichever timeline is shown (a row only shows on the timelines it is indexed on).
        rec = self._rec
        rec.set_time(PLAN_TIMELINE, sequence=self._plan_iteration)
        rec.set_time(PATH_TIMELINE, sequence=0)
        rec.set_time(SIM_TIMELINE, duration=max(self._sim.last_t, 0.0))
        rec.log(e.LOG, rr.TextLog(text, level=level))
        rec.reset_time()

    def _log_report(self):
        self._rec.log(
            e.REPORT, rr.TextDocument(self.report(), media_type=rr.MediaType.MARKDOWN), static=True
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
