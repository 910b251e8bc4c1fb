"""Benchmarks in worker processes and on Ray (workbench/workers.py): the same report as a
serial run, but for the timings and where each run ran; Ctrl-C stops the workers.

The Ray test needs the cluster extra: CI installs it (.ci/run) and there the test must
run; elsewhere, without Ray, it is skipped saying how to install it."""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from workbench.bench import BenchInterrupted, BenchOptions, run_bench
from workbench.cases import load_cases
from workbench.cli import main
from workbench.workers import (
    RAY_LOCAL_ONLY,
    LocalProcesses,
    RayCluster,
    RayMissing,
    _new_processes_ignore_interrupts,
    check_ray_installed,
)

PROJECT = Path(__file__).resolve().parent.parent
WHERE_AND_HOW_LONG = re.compile(r"seconds|wall_s|real_time_factor|^host$|^pid$")
"""The keys of an entry that may differ between two runs of the same case and seed."""
SEARCHES_FOR_MINUTES = ["carry.lift=0", "carry.max_iterations=1000000", "task.time_limit=120"]
"""The lab's task with no room above the wall: the carry's search goes on until stopped."""


@pytest.fixture(scope="module")
def case_file(two_cases_file) -> Path:
    """The lab's task and one whose goal is out of reach (tests/conftest.py)."""
    return two_cases_file


def bench(case_file: Path, assets_dir: Path, out: Path, *more: str, stages="plan") -> dict:
    argv = ["bench", "--cases", str(case_file), "--stages", stages, "--seeds", "2"]
    argv += ["--json", str(out), "--assets", str(assets_dir), "--offline", *more]
    assert main(argv) == 0
    return json.loads(out.read_text())


@pytest.fixture(scope="module")
def serial(case_file, assets_dir, tmp_path_factory) -> dict:
    return bench(case_file, assets_dir, tmp_path_factory.mktemp("serial") / "out.json")


def without_timings(value):
    """The report with every timing (and host, pid) left out: what must not depend on where
    and in which order the runs ran."""
    if isinstance(value, dict):
        return {
            key: without_timings(v)
            for key, v in value.items()
            if not WHERE_AND_HOW_LONG.search(key)
        }
    if isinstance(value, list):
        return [without_timings(v) for v in value]
    return value


def check_same_runs(parallel: dict, serial: dict) -> None:
    assert [(e["name"], e["seed"]) for e in parallel["cases"]] == [
        ("far", 0),
        ("far", 1),
        ("lab-default", 0),
        ("lab-default", 1),
    ]
    assert serial["cases"][2]["plan"]["verified"] and serial["cases"][3]["plan"]["verified"]
    assert without_timings(parallel["cases"]) == without_timings(serial["cases"])
    assert without_timings(parallel["summary"]) == without_timings(serial["summary"])
    assert parallel["partial"] is False
    workers = parallel["workers"]
    assert workers["slots"] == 2 and 1 <= workers["processes"] <= 2
    assert workers["hosts"] == [socket.gethostname()]
    assert os.getpid() not in {e["pid"] for e in parallel["cases"]}  # ran elsewhere


def test_worker_processes_give_the_serial_report(case_file, assets_dir, serial, tmp_path, capsys):
    parallel = bench(case_file, assets_dir, tmp_path / "out.json", "--jobs", "2")
    check_same_runs(parallel, serial)
    assert parallel["workers"]["scheduler"] == "processes"
    err = capsys.readouterr().err
    assert "running 4 runs, 2 at a time (local worker processes)" in err
    assert "not comparable with a serial run's (--jobs 1)" in err  # the timings' warning


def test_sweeps_and_reachability_run_in_the_worker_processes(case_file, assets_dir, tmp_path):
    def sweep(jobs: str) -> list[dict]:
        more = ["--reachability", "5", "--sweep", "grasp.restarts=0,2", "--jobs", jobs]
        out = tmp_path / f"{jobs}.json"
        return bench(case_file, assets_dir, out, *more, stages="grasp")["runs"]

    serial, parallel = sweep("1"), sweep("2")
    assert {run["workers"]["scheduler"] for run in parallel} == {"processes"}
    cases = [run["cases"] for run in parallel]
    assert without_timings(cases) == without_timings([run["cases"] for run in serial])
    assert cases[0][0]["grasp"]["goal"]["reachable"] is False  # the far goal, by 5 restarts


def needs_ray() -> None:
    """A skip saying how to install Ray when it is missing; in CI (which installs the
    extra) a failure. Ray itself is first imported by the command, as a user's would be."""
    try:
        check_ray_installed()
    except RayMissing:
        if os.environ.get("CI"):
            pytest.fail("CI installs the cluster extra (.ci/run), but Ray is not importable")
        pytest.skip("needs Ray: python -m pip install -e '.[cluster]'")


@pytest.mark.cluster
def test_ray_tasks_give_the_serial_report(case_file, assets_dir, serial, tmp_path, capsys):
    needs_ray()
    parallel = bench(case_file, assets_dir, tmp_path / "out.json", "--ray", "--jobs", "2")
    check_same_runs(parallel, serial)
    workers = parallel["workers"]
    assert workers["scheduler"] == "ray" and workers["address"] == "local"
    assert workers["startup_seconds"] > 0
    assert "(Ray, local, started in" in capsys.readouterr().err
    import ray

    assert not ray.is_initialized()  # the local instance was stopped
    assert os.environ.get(RAY_LOCAL_ONLY) == "0"  # and it listened on loopback only


def test_ctrl_c_stops_the_worker_processes(case_file, assets_dir):
    """Ctrl-C once the quick case's runs are in: the searches of the other case, which would
    go on for minutes, stop at their next check, and the workers exit."""
    cases = load_cases(case_file).cases
    options = BenchOptions(stages=("plan",), seeds=2, settings=settings(SEARCHES_FOR_MINUTES))

    def interrupt_when_the_quick_runs_are_in(done, total, name):
        if done == 2:
            raise KeyboardInterrupt  # what Ctrl-C raises in this process

    started = time.perf_counter()
    with pytest.raises(BenchInterrupted) as interrupted:
        run_bench(
            cases, assets_dir, options, interrupt_when_the_quick_runs_are_in, LocalProcesses(2)
        )
    assert time.perf_counter() - started < 60  # not the searches' 120 s: they were stopped
    (report,) = interrupted.value.reports
    assert report["partial"] is True and report["runs_planned"] == 4
    assert [(e["name"], e["seed"]) for e in report["cases"]] == [("far", 0), ("far", 1)]
    assert multiprocessing.active_children() == []


def settings(pairs: list[str]) -> tuple[tuple[str, str], ...]:
    return tuple(tuple(pair.split("=", 1)) for pair in pairs)


def test_a_ctrl_c_while_the_workers_start_waits_until_they_have():
    """A SIGINT that reaches this process (through another of its threads) while the pool
    hands its new processes their start-up data is raised only once that is done: raised
    at once, it left a worker dying of "EOFError: Ran out of input" (4 command-line runs in
    10). Python runs the SIGINT handler in the main thread wherever it is at the time: here
    called directly, as it would be."""
    handed_over = False
    with pytest.raises(KeyboardInterrupt), _new_processes_ignore_interrupts():
        signal.getsignal(signal.SIGINT)(signal.SIGINT, None)
        handed_over = True
    assert handed_over


TOKEN = "WORKBENCH_TEST_TOKEN"
"""In the environment of a command under test, which its processes inherit."""


def started_with(token: str) -> list[int]:
    """The processes whose environment holds `token` (a command's, and its children's)."""
    found = []
    for environ in Path("/proc").glob("[0-9]*/environ"):
        with contextlib.suppress(OSError):
            if f"{TOKEN}={token}".encode() in environ.read_bytes().split(b"\0"):
                found.append(int(environ.parent.name))
    return found


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_signal_at_the_command_line_writes_a_partial_report_and_reaps_the_workers(
    signum, case_file, assets_dir, tmp_path
):
    token = f"{os.getpid()}-{signum}"
    from tests.test_cli import alive

    out = tmp_path / "out.json"
    command = Path(sys.executable).with_name("workbench")
    argv = [str(command), "bench", "--cases", str(case_file), "--stages", "plan", "--jobs", "2"]
    argv += ["--json", str(out), "--assets", str(assets_dir), "--offline"]
    for setting in SEARCHES_FOR_MINUTES:
        argv += ["--set", setting]
    bench = subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1", TOKEN: token},
    )
    first = bench.stderr.readline()  # the workers are started
    assert first.startswith("running 2 runs, 2 at a time"), first
    bench.send_signal(signum)
    printed, err = bench.communicate(timeout=60)
    assert bench.returncode == 128 + signum, first + printed + err
    assert not [pid for pid in started_with(token) if alive(pid)]  # no orphans
    assert "Traceback" not in err and printed == ""
    assert "interrupted: " in err and " of 2 runs finished, the others stopped" in err
    report = json.loads(out.read_text())
    assert report["partial"] is True and report["runs_planned"] == 2


def test_a_cluster_has_its_own_cpus():  # (the ranges: tests/test_options.py)
    with pytest.raises(ValueError, match="its own CPUs"):
        RayCluster("auto", cpus=2)


DIE_ONCE = "WORKBENCH_TEST_DIE_ONCE"
"""A marker file's path: the worker given seed 1 kills itself unless the file exists (and
makes it first), so the run dies once and is retried in a new worker."""
DIE_ALWAYS = "WORKBENCH_TEST_DIE_ALWAYS"


def entry_or_death(run):
    """A worker's task in the dead-worker tests (imported by name in the spawned workers)."""
    if run.seed == 1:
        marker = os.environ.get(DIE_ONCE)
        if os.environ.get(DIE_ALWAYS) or (marker and not os.path.exists(marker)):
            if marker:
                Path(marker).touch()
            os.kill(os.getpid(), signal.SIGKILL)
    return {"name": run.case, "seed": run.seed, "pid": os.getpid()}


def pool_results(seeds: int, **environment) -> dict[int, dict]:
    from workbench.bench import bench_runs
    from workbench.workers import _Pool

    context = multiprocessing.get_context("spawn")
    cases = load_cases(PROJECT / "assets" / "cases" / "lab.toml").cases[:1]
    runs = bench_runs(cases, "", BenchOptions(seeds=seeds))
    pool = _Pool(context, context.Event(), 2, task=entry_or_death)
    saved = dict(os.environ)
    os.environ.update(environment)  # the workers inherit it
    try:
        return dict(pool.results(runs))
    finally:
        pool.close()
        os.environ.clear()
        os.environ.update(saved)


def test_a_dead_worker_loses_no_run_it_is_retried_once(tmp_path):
    entries = pool_results(4, **{DIE_ONCE: str(tmp_path / "died")})
    assert sorted(entries) == [0, 1, 2, 3] and all("error" not in e for e in entries.values())
    assert entries[1]["retried"].startswith("once, after its worker process (pid ")
    assert entries[1]["retried"].endswith("died (killed by SIGKILL)")
    assert all("retried" not in entries[i] for i in (0, 2, 3))
    assert multiprocessing.active_children() == []  # every worker reaped, the dead one too


def test_a_run_that_kills_its_worker_twice_is_reported_and_the_others_keep_theirs():
    entries = pool_results(3, **{DIE_ALWAYS: "1"})
    assert sorted(entries) == [0, 1, 2]
    assert entries[1]["reason"] == "worker_died" and "WorkerDied" in entries[1]["error"]
    assert "after a retry" in entries[1]["error"] and "killed by SIGKILL" in entries[1]["error"]
    assert "error" not in entries[0] and "error" not in entries[2]
    assert multiprocessing.active_children() == []
