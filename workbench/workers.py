"""Where a benchmark's runs run when one process is not enough: local worker processes, or
Ray (a local instance or a cluster). Both are standard schedulers used as they come; see
`workbench.bench.Workers` for what they provide and `InThisProcess` for the serial default.

- `LocalProcesses(jobs)`: a `concurrent.futures.ProcessPoolExecutor` of `jobs` processes,
  started with ``spawn`` (a fresh interpreter each: no forked pinocchio, pybullet or thread
  state). Ctrl-C is handled by this process: it sets an Event the workers share, their
  running pipelines stop at the next check, the runs not started are dropped.
- `RayCluster(address, cpus)`: one Ray task per run (one CPU each). ``address=None``
  starts a local instance (of `cpus` CPUs, default all); ``"auto"`` joins the cluster this
  machine belongs to, ``"ray://host:10001"`` one through Ray's client. Every node needs the
  project installed and the model files (see `BenchWorker.package_dir`). Ray is an
  optional extra (``.[cluster]``), imported only here, only when asked for.

Each worker process keeps one `BenchWorker` for all its runs (its Scenes are built once).
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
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
        pool = ProcessPoolExecutor(
            self.jobs,
            mp_context=context,
            initializer=start_worker_process,
            initargs=(cancel,),
        )

        def results(runs: Sequence[BenchRun]) -> Iterator[tuple[int, dict]]:
            with _new_processes_ignore_interrupts():  # submit() starts the processes
                futures = {pool.submit(run_in_worker_process, run): i for i, run in enumerate(runs)}
            yield from _as_finished(futures, runs)

        # The processes start (import, build their Scenes) with their first runs.
        about = {"scheduler": "processes", "slots": self.jobs, "startup_seconds": None}
        try:
            yield StartedWorkers(about, results)
        except BaseException:
            cancel.set()  # the running runs stop at their next check
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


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
    """Processes started in this block never get SIGINT, and a Ctrl-C meanwhile interrupts
    this one only once they are started (KeyboardInterrupt at the end of the block).

    A Ctrl-C at the terminal signals every process of the foreground group, and a worker
    still importing (before the pool's initializer ignores SIGINT) would die of it with a
    traceback: the signal is blocked in this thread meanwhile, a mask the new processes
    inherit (through exec too). Blocked here, it still reaches this process through another
    of its threads (the pool's), and Python would raise the KeyboardInterrupt at once, in
    the middle of handing a new process its start-up data, which then dies reading it
    ("EOFError: Ran out of input"): so the handler only notes it until the block ends.
    Where there are no signal masks (Windows), or off the main thread, this does nothing."""
    if not hasattr(signal, "pthread_sigmask") or threading.current_thread() is not (
        threading.main_thread()
    ):
        yield
        return
    interrupted = []
    handler = signal.signal(signal.SIGINT, lambda signum, frame: interrupted.append(signum))
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        signal.signal(signal.SIGINT, handler)
    if interrupted:
        raise KeyboardInterrupt


def _as_finished(futures: dict[Future, int], runs: Sequence[BenchRun]):
    """(index, entry) as each future finishes. A run whose worker did not answer is an
    entry with the error: a process that died breaks a process pool (its run and those not
    yet done fail with BrokenProcessPool; the report is still written), while Ray retries
    a task whose worker died (3 times, its default) and the other runs go on."""
    for future in as_completed(futures):
        index = futures[future]
        try:
            entry = future.result()
        except Exception as error:  # noqa: BLE001 - the run's result is this error
            entry = failed_entry(runs[index], error)
        yield index, entry
