"""The page's long jobs (Plan, Build trajectory, Simulate, Run all) in the worker process.

`PipelineRunner.start` turns a button into a `StageJob` for the worker (panels.stage_worker):
one job runs at a time, and a new one cancels the running one and waits for it to end.
What comes back is applied in the worker's listener thread: each stage's result goes
into the shared state (the renderer draws it), and the stream of events (tree nodes,
simulation steps) goes to the `live` sinks, which only buffer (the renderer draws them at
its rate). A job's end, a crash of the worker and a refusal become the status line.

Step by step equals Run all: Plan starts a run of the pipeline with the panel's options
and seed and keeps them (`StageInputs`) with its results; Build trajectory and Simulate
ask the worker for the later stages of that same run, which it continues where it
paused (or, if it cannot, reruns from the start, with the same seed).
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from panels.stage_worker import Events, JobEnded, StageJob, StageWorker, WorkerLost
from panels.state import Failure, GraspPreview, Notice, StageInputs, WorkbenchState
from panels.widgets import said_once
from workbench.events import Event, StageFinished, StageStarted
from workbench.pipeline import STAGES
from workbench.recordings import RecordingBudget, prune_recordings

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class JobKind:
    through: str
    """The last stage it runs."""
    name: str
    running: str
    """The status line while it runs."""
    done: str
    """The status line when it worked."""


JOBS = {
    "plan": JobKind("plan", "Plan", "Planning the task", "Task planned"),
    "trajectory": JobKind(
        "trajectory", "Trajectory", "Building the trajectory", "Trajectory built"
    ),
    "simulate": JobKind("control", "Simulation", "Simulating", "Delivered"),
    "run": JobKind("control", "Run all", "Running all stages", "Run ok"),
}
REBUILDING = ("load", "undo")
"""The `Snapshot.busy` of the page's own jobs that replace the scenario: no stage starts
meanwhile (it would run on the scenario they replace)."""
RESULT_FIELDS = {"plan": "plan", "trajectory": "trajectory", "control": "control"}
"""Which Snapshot field holds each stage's result (the grasp stage's go to the previews)."""


class Ticket:
    """A started job: `wait()` returns how it ended (`JobEnded`; state "dropped" when a
    newer job replaced it before it started)."""

    def __init__(self, job: StageJob, kind: str, play: bool = False):
        self.job = job
        self.kind = kind
        self.play = play
        """Play the simulation once it is delivered (a run started by a click or a drop)."""
        self.stage_started: float | None = None
        """When the running stage's start arrived (the listener's clock)."""
        self.superseded = False
        """A newer job cancelled this one: what it still sends is not shown."""
        self.ended: JobEnded | None = None
        self._done = threading.Event()

    @property
    def job_id(self) -> int:
        return self.job.job_id

    def wait(self, timeout: float | None = None) -> JobEnded | None:
        self._done.wait(timeout)
        return self.ended

    def _end(self, ended: JobEnded) -> None:
        self.ended = ended
        self._done.set()


class PipelineRunner:
    def __init__(
        self,
        state: WorkbenchState,
        assets_dir: str | Path,
        live: Sequence[Callable[[Event], None]] = (),
        budget: RecordingBudget = RecordingBudget(),
    ):
        self.state = state
        self.budget = budget
        """What a folder the page records into keeps: the oldest recordings go."""
        self._live = tuple(live)
        self._changed = threading.Condition()
        self._ids = itertools.count(1)
        self._running: Ticket | None = None
        self._pending: Ticket | None = None
        self.worker = StageWorker(assets_dir, self._on_message)

    # ------------------------------------------------------------------ API

    def start(
        self,
        kind: str,
        inputs: StageInputs | None,
        record_to: Path | None = None,
        play: bool = False,
    ) -> Ticket | None:
        """Start job `kind` (see JOBS) on `inputs`; None (and a notice) if there are none,
        if the scene is refused, or while a load or an Undo rebuilds the scene. `play`:
        the robot plays the simulation once it is delivered (`Snapshot.play_delivered`)."""
        if inputs is None:
            self.state.update(notice=Notice(JOBS[kind].name, "plan a path first", error=True))
            return None
        snapshot = self.state.snapshot()
        refused = snapshot.refused
        if snapshot.busy in REBUILDING:  # the scenario on the page is about to change
            refused = f"the scene is being rebuilt ({snapshot.busy})"
        if refused:  # what the page shows is not what the scenario holds: use neither
            self.state.update(notice=Notice(f"{JOBS[kind].name} refused", refused, error=True))
            return None
        job = StageJob(
            next(self._ids),
            inputs.scenario,
            JOBS[kind].through,
            inputs.options,
            inputs.seed,
            record_to,
        )
        ticket = Ticket(job, kind, play)
        with self._changed:
            if self._running is None:
                self._begin(ticket)
                return ticket
            self._running.superseded = True
            self.worker.cancel(self._running.job_id)
            if self._pending is not None:
                self._pending._end(JobEnded(self._pending.job_id, "dropped"))
            self._pending = ticket
        return ticket

    def cancel(self, discard: bool = False) -> None:
        """Stop the running job (its results so far stay, marked cancelled, unless
        `discard`: the scene changed under it) and drop the waiting one."""
        with self._changed:
            if self._pending is not None:
                self._pending._end(JobEnded(self._pending.job_id, "dropped"))
                self._pending = None
            if self._running is not None:
                self._running.superseded = self._running.superseded or discard
                self.worker.cancel(self._running.job_id)

    def prepare(self, scenario) -> None:
        """The robot, the table or the obstacles changed: have the worker build the scene."""
        self.worker.prepare(scenario)

    @property
    def running(self) -> str | None:
        with self._changed:
            return None if self._running is None else self._running.kind

    def wait_idle(self, timeout: float | None = None) -> bool:
        with self._changed:
            return self._changed.wait_for(
                lambda: self._running is None and self._pending is None, timeout
            )

    def stop(self) -> None:
        self.cancel(discard=True)
        self.worker.stop()

    # ------------------------------------------------------------------ the listener

    def _begin(self, ticket: Ticket) -> None:
        """(Lock held.) Send `ticket`'s job; clear what it will replace."""
        self._running = ticket
        first = 0 if ticket.kind in ("plan", "run") else STAGES.index(JOBS[ticket.kind].through)
        replaced = {RESULT_FIELDS[name]: None for name in STAGES[first:] if name in RESULT_FIELDS}
        job = ticket.job
        self.state.update(
            **replaced,
            inputs=StageInputs(job.scenario, job.options, job.seed),
            failure=None,
            run=None,
            busy=ticket.kind,
            stage=None,
            stage_times=(),
            play_delivered=ticket.play,
            notice=Notice(f"{JOBS[ticket.kind].running}...", about_results=True),
        )
        self.worker.send(job)

    def _on_message(self, message) -> None:
        with self._changed:
            ticket = self._running
        mine = ticket is not None and getattr(message, "job_id", None) == ticket.job_id
        if isinstance(message, Events) and mine:
            if not ticket.superseded:
                for event in message.events:
                    self._apply(ticket, event)
        elif isinstance(message, JobEnded) and mine:
            self._ended(ticket, message)
        elif isinstance(message, WorkerLost) and mine:
            state = "cancelled" if message.cancelled else "failed"
            why = f"the worker process ended ({message.description}); a fresh one took its place"
            self._ended(ticket, JobEnded(ticket.job_id, state, reason="worker_lost", message=why))
        elif isinstance(message, WorkerLost):  # while it waited: only its pause is lost
            why = f"the idle worker ended ({message.description}); a fresh one took its place"
            self.state.update(notice=Notice("Worker restarted", why, error=True, notify=True))

    def _apply(self, ticket: Ticket, event) -> None:
        for sink in self._live:
            sink(event)
        if isinstance(event, StageStarted):
            ticket.stage_started = time.monotonic()
            self.state.update(stage=event.name)
        elif isinstance(event, StageFinished):
            changes = {}
            if event.name == "grasp":
                changes.update(_previews(ticket.job.scenario, event.result))
            elif event.name in RESULT_FIELDS:
                changes[RESULT_FIELDS[event.name]] = event.result
            started, ticket.stage_started = ticket.stage_started, None
            took = () if started is None else ((event.name, time.monotonic() - started),)
            self.state.change(
                lambda snapshot: {**changes, "stage_times": (*snapshot.stage_times, *took)}
            )

    def _ended(self, ticket: Ticket, ended: JobEnded) -> None:
        if ended.error:  # the worker's traceback: the page says only its first line
            log.warning("%s failed in the worker:\n%s", JOBS[ticket.kind].name, ended.error)
        if ended.recording is not None:
            self.state.update(pruned=self._prune(Path(ended.recording).parent))
        if not ticket.superseded:
            self.state.change(lambda snapshot: _ending(ticket.kind, ended, snapshot))
        with self._changed:
            self._running = None
            ticket._end(ended)
            pending, self._pending = self._pending, None
            if pending is not None:
                self._begin(pending)
            else:
                self.state.update(busy=None, stage=None)
            self._changed.notify_all()

    def _prune(self, folder: Path) -> str:
        """Keep the recordings folder to the budget; what was removed, in words."""
        try:
            removed = prune_recordings(folder, self.budget)
        except OSError as error:
            return f"could not remove old recordings: {error}"
        if not removed:
            return ""
        freed = sum(info.size_bytes for info in removed) / 1e6
        bounds = [f"{self.budget.count} files"] if self.budget.count is not None else []
        bounds += [f"{self.budget.megabytes:g} MB"] if self.budget.megabytes is not None else []
        return (
            f"removed the {len(removed)} oldest ({freed:.1f} MB) to keep within "
            f"{' and '.join(bounds)}"
        )


def _previews(scenario, result) -> dict:
    """The grasp stage's grasps as the scene panel's previews (one vocabulary)."""
    changes = {}
    for which in ("start", "goal"):
        grasp = getattr(result, which, None)
        if grasp is not None:
            placement = getattr(scenario, f"cube_{which}")
            changes[which] = GraspPreview(
                placement, grasp.ok, grasp.reason, grasp.message, grasp.q, grasp.seconds
            )
    return changes


def _ending(kind: str, ended: JobEnded, snapshot) -> dict:
    """The state changes of a job's end: the failure, the status line, the run's verdict."""
    name = JOBS[kind].name
    changes = {"busy": None, "stage": None}
    if ended.recording is not None:
        changes["recording"] = ended.recording
    if kind == "run":
        changes["run"] = ended
    if ended.state == "failed":
        stage = snapshot.stage or "the worker"
        changes["failure"] = Failure(stage, ended.reason, ended.message)
        changes["notice"] = Notice(f"{name} failed", ended.message, error=True, notify=True)
    elif ended.failed_stage is not None:
        changes["failure"] = Failure(ended.failed_stage, ended.reason, ended.message)
        changes["notice"] = Notice(
            f"{name} stopped at the {ended.failed_stage} stage",
            f"{ended.reason}: {ended.message}",
            about_results=True,
        )
    elif ended.state == "cancelled":
        changes["notice"] = Notice(f"{name} cancelled", about_results=True)
    else:
        summary = _summary(kind, ended, snapshot)
        changes["notice"] = Notice(JOBS[kind].done, summary, about_results=True)
    return changes


def _summary(kind: str, ended: JobEnded, snapshot) -> str:
    if kind == "run":
        return f"{', '.join(ended.stages)} in {ended.seconds:.1f} s"
    result = {"plan": snapshot.plan, "trajectory": snapshot.trajectory}.get(kind, snapshot.control)
    return "" if result is None else said_once(JOBS[kind].done, result.message)
