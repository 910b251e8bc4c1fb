"""Where a benchmark's runs run when one process is not enough: local worker processes, or
Ray (a local instance or a cluster). Both are standard schedulers used as they come; see
`workbench.bench.Workers` for what they provide and `InThisProcess` for the serial default.

- `LocalProcesses(jobs)`: `jobs` processes started with ``spawn`` (a fresh interpreter
  each: no forked pinocchio, pybullet or thread state), each handed one run at a time over
  its own pipe, so that a worker that dies loses only the run it held, which is retried
  once in a new one. Ctrl-C (and the command line's SIGTERM, SIGHUP) is handled by this
  process: it sets an Event the workers share, their running pipelines stop at the next
  check, the runs not started are dropped, and every worker is reaped.
- `RayCluster(address, cpus)`: one Ray task per run (one CPU each). ``address=None``
  starts a local instance (of `cpus` CPUs, default all); ``"auto"`` joins the cluster this
  machine belongs to, ``"ray://host:10001"`` one through Ray's client. Every node needs the
  project installed and the model files (see `BenchWorker.package_dir`). Ray is an
  optional extra (``.[cluster]``), imported only here, only when asked for.

Each worker process keeps one `BenchWorker` for all its runs (its Scenes are built once).
"""

from __future__ import annotations

import collections
import contextlib
import importlib.util
import logging
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import Future, as_completed
from dataclasses import dataclass

from workbench.bench import (
    BenchRun,
    StartedWorkers,
    failed_entry,
    run_in_worker_process,
    start_worker_process,
)
from workbench.options import AT_LEAST_ONE, check_ranges

INSTALL_RAY = "python -m pip install 'nextage-workbench[cluster]' (in a checkout: -e '.[cluster]')"
"""How to get Ray, for the message of a --ray without it."""


RAY_LOCAL_ONLY = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
"""Ray's environment variable that, set to 0, keeps its instances on the loopback address
(the default on Windows and macOS; see `import_ray`)."""


class RayMissing(ImportError):
    """--ray was asked for and Ray is not installed: the message says how to install it."""


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity, which containers and `taskset`
    narrow), what ``--jobs auto`` means."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


@dataclass(frozen=True)
class LocalProcesses:
    """Runs in `jobs` worker processes on this machine."""

    jobs: int = 2

    def __post_init__(self) -> None:
        check_ranges(self, jobs=AT_LEAST_ONE)

    @contextlib.contextmanager
    def started(self) -> Iterator[StartedWorkers]:
        context = multiprocessing.get_context("spawn")
        cancel = context.Event()
        pool = _Pool(context, cancel, self.jobs)
        # The processes start (import, build their Scenes) with their first runs.
        about = {"scheduler": "processes", "slots": self.jobs, "startup_seconds": None}
        try:
            yield StartedWorkers(about, pool.results)
        except BaseException:
            cancel.set()  # the running runs stop at their next check
            raise
        finally:
            pool.close()


WORKER_DIED = "worker_died"
"""The `reason` of a run whose worker process died under it twice (it is retried once)."""
STOP_GRACE_S = 10.0
"""How long stopped workers get to see the cancel (the pipelines check it at least every
0.1 s of work) and exit before they are terminated."""


class WorkerDied(RuntimeError):
    """The worker process running a run died (killed, out of memory, a crash)."""


class _Slot:
    """One worker process, the pipe to it, and the index of the run it holds (or None)."""

    def __init__(self, context, cancel, task):
        ours, theirs = context.Pipe()
        self.process = context.Process(target=_serve_runs, args=(theirs, cancel, task), daemon=True)
        with _new_processes_ignore_interrupts():
            self.process.start()
        theirs.close()
        self.connection = ours
        self.index: int | None = None

    def death(self) -> str:
        """How the process ended, once it has: "killed by SIGKILL", "exit code 1"."""
        self.process.join()
        code = self.process.exitcode
        if code is not None and code < 0:
            with contextlib.suppress(ValueError):
                return f"killed by {signal.Signals(-code).name}"
            return f"killed by signal {-code}"
        return f"exit code {code}"


class _Pool:
    """Worker processes, each given one run at a time over its own pipe, so that the run a
    dead worker held is known: it is retried once in a new worker (the entry then says so
    in ``retried``), and a second death makes it an entry with reason `WORKER_DIED`. The
    other runs keep their workers and results. (A `ProcessPoolExecutor` fails every
    pending run when one worker dies, without saying which run it held.)"""

    def __init__(self, context, cancel, jobs: int, task=run_in_worker_process):
        self.context = context
        self.cancel = cancel
        self.jobs = jobs
        self.task = task
        """What a worker does with a run (a picklable function: run -> entry)."""
        self.slots: list[_Slot] = []

    def results(self, runs: Sequence[BenchRun]) -> Iterator[tuple[int, dict]]:
        pending = collections.deque(range(len(runs)))
        retried: dict[int, str] = {}
        while pending or any(slot.index is not None for slot in self.slots):
            while pending and len(self.slots) < self.jobs:
                self.slots.append(_Slot(self.context, self.cancel, self.task))
            for slot in self.slots:
                if slot.index is None and pending:
                    slot.index = pending.popleft()
                    with contextlib.suppress(OSError):  # a dead worker: seen by its sentinel
                        slot.connection.send(runs[slot.index])
            busy = [slot for slot in self.slots if slot.index is not None]
            waited = [slot.connection for slot in busy] + [slot.process.sentinel for slot in busy]
            multiprocessing.connection.wait(waited)
            for slot in busy:
                entry = _answer(slot)
                index = slot.index
                if entry is not None:
                    slot.index = None
                    if index in retried:
                        entry["retried"] = retried[index]
                    yield index, entry
                elif not slot.process.is_alive():
                    death = f"its worker process (pid {slot.process.pid}) died ({slot.death()})"
                    self._retire(slot)
                    if index not in retried:
                        retried[index] = f"once, after {death}"
                        pending.appendleft(index)
                    else:
                        entry = failed_entry(runs[index], WorkerDied(f"{death}, after a retry"))
                        yield index, {**entry, "reason": WORKER_DIED, "retried": retried[index]}

    def _retire(self, slot: _Slot) -> None:
        self.slots.remove(slot)
        slot.connection.close()

    def close(self) -> None:
        """Stop every worker and reap it: closing its pipe ends an idle worker's wait and a
        busy one's answer (it has seen the cancel when stopped early); one that does not
        exit within `STOP_GRACE_S` is terminated, then killed."""
        for slot in self.slots:
            slot.connection.close()
        deadline = time.monotonic() + STOP_GRACE_S
        for slot in self.slots:
            slot.process.join(max(0.0, deadline - time.monotonic()))
            for stop in (slot.process.terminate, slot.process.kill):
                if slot.process.is_alive():
                    stop()
                    slot.process.join(STOP_GRACE_S)
        self.slots.clear()


def _answer(slot: _Slot) -> dict | None:
    """The entry the worker sent, if it sent one (None: not yet, or it died)."""
    try:
        return slot.connection.recv() if slot.connection.poll() else None
    except (EOFError, OSError):
        return None


def _serve_runs(connection, cancel, task) -> None:
    """A worker process: runs what it is sent, one at a time, until its pipe closes."""
    start_worker_process(cancel)
    signal.signal(signal.SIGHUP, signal.SIG_IGN)  # the terminal's hang-up is the command's
    while True:
        try:
            run = connection.recv()
        except (EOFError, OSError):
            return
        entry = task(run)
        try:
            connection.send(entry)
        except OSError:
            return


@dataclass(frozen=True)
class RayCluster:
    """Runs as Ray tasks on a local Ray instance (`address` None) or a cluster."""

    address: str | None = None
    """None: start a local instance; "auto", "host:port" or "ray://host:10001": join one."""
    cpus: int | None = None
    """The local instance's CPUs (None: all of this machine's); a cluster has its own."""

    def __post_init__(self) -> None:
        check_ranges(self, cpus=AT_LEAST_ONE)
        if self.address is not None and self.cpus is not None:
            raise ValueError("a Ray cluster has its own CPUs: give cpus only for a local one")

    @contextlib.contextmanager
    def started(self) -> Iterator[StartedWorkers]:
        ray = import_ray(loopback_only=self.address is None)
        submitted = []
        try:
            startup = self._join(ray)
            remote = ray.remote(num_cpus=1)(run_in_worker_process)

            def results(runs: Sequence[BenchRun]) -> Iterator[tuple[int, dict]]:
                submitted.extend(remote.remote(run) for run in runs)
                yield from _as_finished({ref.future(): i for i, ref in enumerate(submitted)}, runs)

            about = {
                "scheduler": "ray",
                "address": self.address or "local",
                "slots": int(ray.cluster_resources().get("CPU", 0)),
                "startup_seconds": startup,
            }
            yield StartedWorkers(about, results)
        except BaseException:
            for ref in submitted:
                ray.cancel(ref)  # a KeyboardInterrupt in the running ones, the others dropped
            raise
        finally:
            ray.shutdown()  # a local instance stops; a cluster is only left

    def _join(self, ray) -> float:
        """Start the local instance or connect to the cluster; returns the seconds it took."""
        clock = time.perf_counter()
        if self.address is None:
            ray.init(
                address="local",
                num_cpus=self.cpus,
                include_dashboard=False,
                logging_level=logging.WARNING,
            )
        else:
            try:
                ray.init(address=self.address, logging_level=logging.WARNING)
            except (ConnectionError, RuntimeError, ValueError) as error:
                raise ConnectionError(
                    f"--ray {self.address}: cannot join the Ray cluster ({error})"
                ) from None
        return time.perf_counter() - clock


def check_ray_installed() -> None:
    """Raise `RayMissing`, saying how to install it, unless Ray can be imported."""
    if importlib.util.find_spec("ray") is None:
        raise RayMissing(f"--ray needs Ray, which is not installed: {INSTALL_RAY}")


def import_ray(loopback_only: bool = False):
    """The `ray` module (or `RayMissing`). With `loopback_only`, when Ray is imported here
    for the first time, its instances listen on 127.0.0.1 only: a local instance is this
    benchmark's own, and on Linux Ray would otherwise use (and open its ports on) this
    machine's network address. Ray's switch for that, read once when it is imported,
    also means that this process cannot join a cluster on another machine afterwards."""
    check_ray_installed()
    if loopback_only and "ray" not in sys.modules:
        os.environ.setdefault(RAY_LOCAL_ONLY, "0")
    import ray

    return ray


@contextlib.contextmanager
def _new_processes_ignore_interrupts():
    """Processes started in this block never get SIGINT, and a Ctrl-C (or SIGTERM, SIGHUP)
    meanwhile stops this process only once they are started (raised at the end of the block).

    A Ctrl-C at the terminal signals every process of the foreground group, and a worker
    still importing (before its start-up ignores SIGINT) would die of it with a traceback:
    SIGINT is blocked in this thread meanwhile, a mask the new processes inherit (through
    exec too). Blocked here, it still reaches this process through another of its threads,
    and Python would raise at once, in the middle of handing a new process its start-up
    data, which then dies reading it ("EOFError: Ran out of input"): so the handlers of
    the stopping signals only note them until the block ends, and then the signal is
    raised again for the usual handler. Where there are no signal masks (Windows), or off
    the main thread, this does nothing."""
    if not hasattr(signal, "pthread_sigmask") or threading.current_thread() is not (
        threading.main_thread()
    ):
        yield
        return
    noted = []
    handlers = {
        signum: signal.getsignal(signum)
        for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
        if callable(signal.getsignal(signum))
    }
    for signum in handlers:
        signal.signal(signum, lambda signum, frame: noted.append(signum))
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        for signum, handler in handlers.items():
            signal.signal(signum, handler)
    if noted:
        handlers[noted[0]](noted[0], None)


def _as_finished(futures: dict[Future, int], runs: Sequence[BenchRun]):
    """(index, entry) as each of Ray's futures finishes. Ray retries a task whose worker or
    node died (3 times, its default) and the other runs go on; a run whose worker still did
    not answer is an entry with the error."""
    for future in as_completed(futures):
        index = futures[future]
        try:
            entry = future.result()
        except Exception as error:  # noqa: BLE001 - the run's result is this error
            entry = failed_entry(runs[index], error)
        yield index, entry
