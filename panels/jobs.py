"""The page's short jobs, one at a time, in one thread: grasp previews, scene edits, loads.

(The long ones, planning, the trajectory, the simulation and Run all, run in the worker
process: panels.runner.) A job is a callable `work(cancel) -> result` with a `key`. Jobs
run in submission order, but a job submitted while another with the same key is still
waiting replaces it: a burst of drag updates becomes one preview of the latest placement,
and a pending scene rebuild is not lost because a preview came in after it.
`submit(..., cancel_running=True)` also asks the running job to stop (it sets the job's
`cancel` event, for jobs that check it).

`on_done(result)` and `on_error(exception)` run in the job thread, right after the job,
so that what a job reports is always in step with the order the jobs ran in.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

log = logging.getLogger(__name__)

Work = Callable[[threading.Event], Any]


@dataclass(frozen=True)
class JobOutcome:
    """How a job ended: `state` is "done", "failed", "cancelled" (asked to stop while it
    ran, whatever it returned) or "dropped" (replaced or cancelled before it started)."""

    key: str
    state: str
    result: Any = None
    error: BaseException | None = None
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return self.state == "done"


class Job:
    """A submitted job: its cancel token and, once it has ended, its outcome."""

    def __init__(self, key: str, work: Work, on_done, on_error):
        self.key = key
        self.cancel = threading.Event()
        self._work = work
        self._on_done = on_done
        self._on_error = on_error
        self._finished = threading.Event()
        self.outcome: JobOutcome | None = None

    def wait(self, timeout: float | None = None) -> JobOutcome | None:
        """Block until the job has ended (its callbacks included); None on timeout."""
        self._finished.wait(timeout)
        return self.outcome

    def _finish(self, outcome: JobOutcome):
        self.outcome = outcome
        self._finished.set()


class JobRunner:
    """A single worker thread running keyed jobs; see the module docstring."""

    def __init__(self, name: str = "jobs"):
        self._condition = threading.Condition()
        self._pending: OrderedDict[str, Job] = OrderedDict()
        self._running: Job | None = None
        self._stopping = False
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ API

    def submit(
        self,
        key: str,
        work: Work,
        *,
        on_done: Callable[[Any], None] | None = None,
        on_error: Callable[[BaseException], None] | None = None,
        cancel_running: bool = False,
    ) -> Job:
        """Queue `work`; a waiting job with the same key is dropped in its favour."""
        job = Job(key, work, on_done, on_error)
        with self._condition:
            if self._stopping:
                job._finish(JobOutcome(key, "dropped"))
                return job
            stale = self._pending.pop(key, None)
            if stale is not None:
                stale._finish(JobOutcome(key, "dropped"))
            if cancel_running and self._running is not None:
                self._running.cancel.set()
            self._pending[key] = job
            self._condition.notify_all()
        return job

    def cancel(self, key: str | None = None) -> None:
        """Ask the running job to stop and drop the waiting ones (only `key`'s, if given)."""
        with self._condition:
            if self._running is not None and key in (None, self._running.key):
                self._running.cancel.set()
            for pending_key in list(self._pending):
                if key in (None, pending_key):
                    self._pending.pop(pending_key)._finish(JobOutcome(pending_key, "dropped"))

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Block until nothing runs and nothing waits; False on timeout."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._condition:
            while self._running is not None or self._pending:
                remaining = None if deadline is None else deadline - time.monotonic()
                if remaining is not None and remaining <= 0:
                    return False
                self._condition.wait(remaining)
            return True

    def stop(self, timeout: float = 5.0) -> None:
        """Cancel everything and end the worker thread."""
        with self._condition:
            self._stopping = True
        self.cancel()
        with self._condition:
            self._condition.notify_all()
        self._thread.join(timeout)

    # ------------------------------------------------------------------ worker

    def _loop(self):
        while True:
            with self._condition:
                while not self._pending and not self._stopping:
                    self._condition.wait()
                if self._stopping:
                    return
                _, job = self._pending.popitem(last=False)
                self._running = job
            outcome = self._run(job)
            with self._condition:
                self._running = None
                job._finish(outcome)
                self._condition.notify_all()

    def _run(self, job: Job) -> JobOutcome:
        started = time.perf_counter()
        try:
            result = job._work(job.cancel)
        except Exception as error:  # every failure must reach the page, never kill the worker
            if job._on_error is None:  # else the callback reports it (and logs it once)
                log.exception("job %r failed", job.key)
            self._callback(job._on_error, error)
            return JobOutcome(job.key, "failed", error=error, seconds=time.perf_counter() - started)
        state = "cancelled" if job.cancel.is_set() else "done"
        self._callback(job._on_done, result)
        return JobOutcome(job.key, state, result=result, seconds=time.perf_counter() - started)

    def _callback(self, callback, argument):
        if callback is None:
            return
        try:
            callback(argument)
        except Exception:
            log.exception("callback of a job failed")
