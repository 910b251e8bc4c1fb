"""The worker process: the pipeline's heavy stages run here, never in the page's server.

Planning, the trajectory, the simulation and Run all hold the GIL for seconds; in the
server's process they would starve viser's event loop, and a tab opened meanwhile would
wait for its panels. So they run in one child process (multiprocessing, "spawn": a
clean interpreter, no forked locks), which builds the Scene once per scenario and runs
`workbench.pipeline.run_pipeline` on it, exactly as the command line does.

Protocol (frozen dataclasses over one pipe each way, pickled): the server sends a
`StageJob` (run the stages through `through`), a `Prepare` (build the scene of a
scenario ahead of its first job) or `Stop`. The worker answers with `Events` (what the
stages emitted, in batches: at most every `BATCH_SECONDS`, at once at a stage's start and
end) and one `JobEnded` per job. Cancelling is a shared counter, not a message: the
server writes the id of the job to stop, the stages' cancel token reads it, so a cancel
reaches a busy worker at once.

Step by step equals Run all: a job that ends before the last stage does not end its
pipeline run. The run waits, between two stages, for the next request: a `StageJob` with
the same scenario, options and seed that asks for later stages resumes it (same results,
same random generator: the same as one Run all), anything else abandons it.

`StageWorker` is the server's side: it starts the process, sends jobs, reads the answers
in a listener thread, and replaces a worker that died (a pinocchio or pybullet fault, a
`kill -9`, a cancel that a stage did not honour within `CANCEL_GRACE_SECONDS`), telling
`on_message` with a `WorkerLost`. A worker that recorded a run is replaced too, quietly
(see `StageWorker._retire`). A worker that dies before it is `Ready` (it cannot
start: a broken install) is not replaced in a loop: the next request starts one.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import signal
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from pathlib import Path

from workbench.events import Event, Progress, SimSteps, StageFinished, StageStarted
from workbench.pipeline import STAGES, PipelineOptions, run_pipeline
from workbench.scenario import Scenario

log = logging.getLogger(__name__)

BATCH_SECONDS = 0.05
"""Events are sent at most this often (and at once at a stage's start and end)."""
NICENESS = 10
"""The worker's scheduling priority below the server's: on a machine with few cores the
server (and a browser on the same machine) keeps the upper hand over a long plan."""
AUTOGROUP_NICENESS = 19
"""The same for the worker's own scheduling group (Linux autogroups: see `_yield_cpu`)."""
CANCEL_GRACE_SECONDS = 1.0
"""A job still running this long after its cancel is stopped by replacing the worker
(the trajectory stage, for one, has no cancel token to check)."""


# ---------------------------------------------------------------------------- messages


@dataclass(frozen=True)
class StageJob:
    """Run the pipeline's stages through `through` on `scenario` (server -> worker)."""

    job_id: int
    scenario: Scenario
    through: str
    options: PipelineOptions
    seed: int
    record_to: Path | None = None
    """Write a rerun recording of the run into this folder (a run from its first stage)."""

    def continues(self, other: StageJob) -> bool:
        """Whether this job asks for later stages of the run `other` started."""
        return (
            self.record_to is None
            and (self.scenario, self.options, self.seed)
            == (other.scenario, other.options, other.seed)
            and STAGES.index(self.through) > STAGES.index(other.through)
        )


@dataclass(frozen=True)
class Prepare:
    """Build the scene of `scenario` now, before its first job (server -> worker)."""

    scenario: Scenario


@dataclass(frozen=True)
class Stop:
    """End the worker (server -> worker)."""


@dataclass(frozen=True)
class Ready:
    """The worker has started and waits for requests (worker -> server)."""

    pid: int


@dataclass(frozen=True)
class Events:
    """A batch of what a job's stages emitted, in order (worker -> server), but for the
    simulation's `SimSteps`, which the page does not draw (the whole run arrives in the
    control stage's result); of the `Progress` events, a batch keeps the latest."""

    job_id: int
    events: tuple[Event, ...]


@dataclass(frozen=True)
class JobEnded:
    """How a job ended (worker -> server; the results came in `Events` before it).

    `state`: "done" (the stages ran through `through`, or stopped at one that failed:
    see `failed_stage`), "cancelled" or "failed" (an exception: `error`)."""

    job_id: int
    state: str
    stages: tuple[str, ...] = ()
    """The stages that ran, in order."""
    failed_stage: str | None = None
    reason: str = "ok"
    message: str = ""
    seconds: float = 0.0
    recording: str | None = None
    """The .rrd file the job wrote, if it recorded."""
    error: str = ""


@dataclass(frozen=True)
class WorkerLost:
    """The worker process ended without being asked (server-side notice); a fresh one
    has been started. `job_id` is the job it was running, if any."""

    exitcode: int | None
    job_id: int | None
    cancelled: bool = False
    """True when the server stopped it because a cancelled job ran past its grace."""

    @property
    def description(self) -> str:
        if self.exitcode is not None and self.exitcode < 0:
            try:
                return f"killed by {signal.Signals(-self.exitcode).name}"
            except ValueError:
                return f"killed by signal {-self.exitcode}"
        return f"exit status {self.exitcode}"


# ---------------------------------------------------------------------------- worker side


class _Abandoned(Exception):
    """Raised from the event sink to end a waiting run; carries the request that ended it."""

    def __init__(self, request):
        super().__init__("run abandoned")
        self.request = request


class _CancelToken:
    """The stages' cancel token: set once the server has cancelled the current job."""

    def __init__(self, cancelled, run: _Run):
        self._cancelled = cancelled
        self._run = run

    def is_set(self) -> bool:
        return self._cancelled.value >= self._run.job.job_id


@dataclass
class _Run:
    """One pipeline run in the worker: the job it serves now and its unsent events."""

    job: StageJob
    started: float = field(default_factory=time.perf_counter)
    batch: list = field(default_factory=list)
    sent_at: float = 0.0
    stages: list = field(default_factory=list)
    failed: tuple[str, str, str] | None = None
    """(stage, reason, message) of the stage that failed."""


class _Worker:
    def __init__(self, connection: Connection, cancelled, assets_dir: Path):
        self.connection = connection
        self.cancelled = cancelled
        self.assets_dir = assets_dir
        self._scene = None

    def scene_for(self, scenario: Scenario):
        """The scene of `scenario`: built once per robot, table and obstacles."""
        from panels.memory import release_freed_memory
        from workbench.scene import Scene

        if self._scene is None:
            self._scene = Scene(scenario, self.assets_dir)
        old, self._scene = self._scene, self._scene.for_scenario(scenario)
        if old.model is not self._scene.model:  # another world: give the old one back
            del old
            release_freed_memory()
        return self._scene

    def loop(self) -> None:
        request = None
        while True:
            if request is None:
                try:
                    request = self.connection.recv()
                except EOFError:  # the server has gone
                    return
            if isinstance(request, Stop):
                return
            if isinstance(request, Prepare):
                self.scene_for(request.scenario)
                request = None
                continue
            request = self.run(request)

    def run(self, job: StageJob):
        """Run `job`; returns the request that abandoned it while it waited, if one did."""
        run = _Run(job)
        recorder = None
        try:
            scene = self.scene_for(job.scenario)
            if job.record_to is not None:
                from workbench.record import Recorder, RecorderOptions

                recorder = Recorder(
                    scene, seed=job.seed, options=RecorderOptions(directory=job.record_to)
                )

            def sink(event):
                if recorder is not None:
                    recorder(event)
                self._on_event(run, event)

            run_pipeline(
                scene,
                STAGES,
                job.options,
                job.seed,
                on_event=sink,
                cancel=_CancelToken(self.cancelled, run),
            )
        except _Abandoned as abandoned:
            return abandoned.request
        except Exception as error:
            self._flush(run)
            self._end(run, "failed", error=f"{error}\n{traceback.format_exc()}")
            return None
        finally:
            written = recorder.close() if recorder is not None else None
        self._flush(run)
        self._end(run, "cancelled" if self._was_cancelled(run) else "done", written)
        return None

    def _was_cancelled(self, run: _Run) -> bool:
        return run.failed is not None and run.failed[1] == "cancelled"

    def _on_event(self, run: _Run, event) -> None:
        if isinstance(event, SimSteps):  # the recorder's; the page does not draw them
            return
        if isinstance(event, Progress):  # only the latest is drawn
            run.batch = [e for e in run.batch if not isinstance(e, Progress)]
        run.batch.append(event)
        now = time.perf_counter()
        boundary = isinstance(event, StageStarted | StageFinished)
        if boundary or now - run.sent_at >= BATCH_SECONDS:
            self._flush(run)
        if isinstance(event, StageFinished):
            run.stages.append(event.name)
            result = event.result
            if not result.ok:
                run.failed = (event.name, result.reason, result.message)
            elif event.name == run.job.through and event.name != STAGES[-1]:
                self._end(run, "done")
                self._wait_for_more(run)

    def _wait_for_more(self, run: _Run) -> None:
        """Between two stages: resume for a job that continues this run, else abandon it."""
        try:
            request = self.connection.recv()
        except EOFError:
            request = Stop()
        if isinstance(request, StageJob) and request.continues(run.job):
            run.job = request
            run.started = time.perf_counter()
            run.stages = []
            return
        raise _Abandoned(request)

    def _flush(self, run: _Run) -> None:
        if run.batch:
            self.connection.send(Events(run.job.job_id, tuple(run.batch)))
            run.batch = []
        run.sent_at = time.perf_counter()

    def _end(self, run: _Run, state: str, recording=None, error: str = "") -> None:
        stage, reason, message = run.failed or (None, "ok", "")
        if state == "failed":
            reason, message = "error", error.splitlines()[0] if error else "failed"
        self.connection.send(
            JobEnded(
                run.job.job_id,
                state,
                tuple(run.stages),
                stage,
                reason,
                message,
                time.perf_counter() - run.started,
                None if recording is None else str(recording),
                error,
            )
        )


def worker_main(connection: Connection, cancelled, assets_dir: str) -> None:
    """The worker process's entry point."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the server's to handle
    _yield_cpu()
    connection.send(Ready(os.getpid()))
    _Worker(connection, cancelled, Path(assets_dir)).loop()


def _yield_cpu() -> None:
    """Put the worker below the server and any browser on this machine. `os.nice` orders
    the processes of one scheduling group; with Linux's autogroups (a group per session, on
    by default) a browser started from another session shares the CPU with the worker's
    whole group whatever its nice, and a plan took half the cores a new tab renders with.
    So the worker leaves the server's session for its own group, at the lowest weight."""
    os.nice(NICENESS)
    with contextlib.suppress(OSError):  # not Linux, or no autogroups: nice alone
        os.setsid()
        Path("/proc/self/autogroup").write_text(f"{AUTOGROUP_NICENESS}\n")


def _let_end(process, connection: Connection) -> None:
    """Wait for a worker told to stop (killed after 5 s), and close its pipe."""
    process.join(5.0)
    if process.is_alive():
        process.kill()
        process.join()
    connection.close()


# ---------------------------------------------------------------------------- server side


class StageWorker:
    """The worker process, seen from the server: send jobs, cancel them, get answers.

    One job at a time is in flight (the caller sends the next after the last `JobEnded`).
    `on_message(message)` runs in the listener thread for each `Events`, `JobEnded` and
    `WorkerLost`, in order.
    """

    def __init__(
        self,
        assets_dir: str | Path,
        on_message: Callable[[object], None],
        name: str = "workbench-worker",
    ):
        self.assets_dir = Path(assets_dir)
        self._on_message = on_message
        self._name = name
        self._context = multiprocessing.get_context("spawn")
        self._cancelled = self._context.RawValue("q", 0)
        self._changed = threading.Condition()
        self._process = self._connection = None
        self._in_flight: int | None = None
        self._cancel_deadline: float | None = None
        self._prepared: Scenario | None = None
        self._ready = False
        self._recording = False
        self._stopping = False
        with self._changed:
            self._start()
        self._listener = threading.Thread(target=self._listen, name=f"{name}-listener", daemon=True)
        self._listener.start()

    # ------------------------------------------------------------------ API

    @property
    def pid(self) -> int | None:
        with self._changed:
            return None if self._process is None else self._process.pid

    def send(self, job: StageJob) -> None:
        with self._changed:
            self._start_if_none()
            self._in_flight = job.job_id
            self._cancel_deadline = None
            self._recording = job.record_to is not None
            self._prepared = job.scenario  # what a replacement builds first
            self._connection.send(job)

    def prepare(self, scenario: Scenario) -> None:
        """Have the worker build the scene of `scenario` while it waits for a job."""
        with self._changed:
            self._start_if_none()
            self._prepared = scenario
            self._connection.send(Prepare(scenario))

    def cancel(self, job_id: int) -> None:
        """Stop job `job_id` (at the stages' next check; the worker is replaced if the job
        runs on for `CANCEL_GRACE_SECONDS`)."""
        with self._changed:
            self._cancelled.value = max(self._cancelled.value, job_id)
            if self._in_flight == job_id and self._cancel_deadline is None:
                self._cancel_deadline = time.monotonic() + CANCEL_GRACE_SECONDS
                self._changed.notify_all()

    def kill(self) -> None:
        """SIGKILL the worker (tests and measurements of the recovery)."""
        with self._changed:
            if self._process is not None:
                self._process.kill()

    def stop(self, timeout: float = 5.0) -> None:
        with self._changed:
            self._stopping = True
            process, connection = self._process, self._connection
            if connection is not None:
                with contextlib.suppress(OSError):  # it may have died already
                    connection.send(Stop())
            self._changed.notify_all()
        if process is not None:
            process.join(timeout)
            if process.is_alive():
                process.kill()
                process.join(timeout)
        self._listener.join(timeout)
        if connection is not None:
            connection.close()

    # ------------------------------------------------------------------ internals

    def _start_if_none(self) -> None:
        """(Lock held.) Start a worker if the last one died before it was ready."""
        if self._process is None:
            self._start()

    def _start(self) -> None:
        """(Lock held.)"""
        ours, theirs = self._context.Pipe(duplex=True)
        process = self._context.Process(
            target=worker_main,
            args=(theirs, self._cancelled, str(self.assets_dir)),
            name=self._name,
            daemon=True,
        )
        process.start()
        theirs.close()
        self._process, self._connection = process, ours
        self._ready = self._recording = False
        if self._prepared is not None:
            ours.send(Prepare(self._prepared))
        self._changed.notify_all()

    def _listen(self) -> None:
        while True:
            with self._changed:
                while self._process is None and not self._stopping:
                    self._changed.wait()  # until a request starts a worker
                if self._stopping and (self._process is None or not self._process.is_alive()):
                    return
                connection, process = self._connection, self._process
                deadline = self._cancel_deadline
            timeout = 0.1 if deadline is None else max(0.0, min(0.1, deadline - time.monotonic()))
            ready = wait([connection, process.sentinel], timeout)
            if connection in ready:
                try:
                    self._received(connection.recv())
                    continue
                except (EOFError, OSError):  # the worker has gone: reap it below
                    process.join(1.0)
                    ready = [process.sentinel]
            overdue = deadline is not None and time.monotonic() >= deadline
            if process.sentinel in ready or overdue:
                if self._stopping:
                    return
                self._replace(process, cancelled=overdue and process.is_alive())

    def _received(self, message) -> None:
        retired = None
        with self._changed:
            if isinstance(message, Ready):
                self._ready = True
                return
            if isinstance(message, JobEnded) and self._in_flight == message.job_id:
                self._in_flight = self._cancel_deadline = None
                if self._recording:
                    retired = self._retire()
        self._notify(message)
        if retired is not None:  # after the lock and the notice: it can take seconds
            _let_end(*retired)

    def _retire(self):
        """(Lock held.) Replace a worker that recorded a run by a fresh one: rerun keeps
        two threads of each recording's in-memory blueprint for the life of the process
        (rerun-io/rerun#2116), so a long-lived worker that records would grow by two
        threads a run. Returns the old (process, connection), told to stop, for
        `_let_end`."""
        process, connection = self._process, self._connection
        connection.send(Stop())
        self._start()
        return process, connection

    def _replace(self, process, cancelled: bool) -> None:
        if process.is_alive():
            process.kill()
        process.join()
        with self._changed:
            job_id, self._in_flight, self._cancel_deadline = self._in_flight, None, None
            self._connection.close()
            if self._ready:
                self._start()
            else:  # it could not even start: the next request tries again
                self._process = self._connection = None
        log.warning("worker %s ended (%s); next: %s", process.pid, process.exitcode, self.pid)
        self._notify(WorkerLost(process.exitcode, job_id, cancelled))

    def _notify(self, message) -> None:
        try:
            self._on_message(message)
        except Exception:  # a drawing bug must not stop the answers
            log.exception("handling %s failed", type(message).__name__)
