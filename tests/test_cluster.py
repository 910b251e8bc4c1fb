"""`workbench bench --ray ADDRESS` on a real two-node Ray cluster on this machine: a head
(`ray start --head`) and a second node (`ray start --address`) with its own resources.
The verdicts are those of `--jobs 1`; the second node killed mid-run loses nothing (Ray
retries the runs it held on the head) and the report is complete.

Marked `cluster`: CI installs Ray (.ci/run) and runs it there; elsewhere, without Ray, it
is skipped saying how to install it. The cluster is this test's own: its own temp folder,
free ports, a fresh auth token, loopback addresses; torn down by the ids of its processes
(never `ray stop`, which would stop every Ray instance on the machine)."""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.test_cli import still_alive
from tests.test_record import free_port
from tests.test_workers import TOKEN, needs_ray, started_with, without_timings
from workbench.bench import BenchOptions, run_bench
from workbench.cases import load_cases
from workbench.cli import main
from workbench.workers import RAY_LOCAL_ONLY, RayCluster

pytestmark = pytest.mark.cluster

RUNS = 6
STAGES = "control"
"""lab-default run to its simulation with seeds 0-5: each run takes a second or more, so
that the runs queue on the two nodes' two CPUs and the second node is running one when it
is killed. (Plans alone take 0.15 s now: in one CI run the second node was idle at the end
of every run, and was never killed.)"""
CASES = """scenario = "default"
[[case]]
name = "lab-default"
start = { xyz = [0.33, -0.3, 0.93], yaw = 0.0 }
goal = { xyz = [0.4, 0.11, 0.93], yaw = 0.0 }
"""
FAST_HEALTH_CHECKS = {
    "RAY_health_check_initial_delay_ms": "0",
    "RAY_health_check_period_ms": "1000",
    "RAY_health_check_timeout_ms": "1000",
    "RAY_health_check_failure_threshold": "3",
}
"""The head declares a node dead after 3 missed 1 s checks (Ray's default: 5 of 3 s)."""


@dataclass(frozen=True)
class TwoNodes:
    address: str
    head: str
    """The head's processes hold TOKEN=head in their environment, the second node's
    TOKEN=second (Ray's workers and agents, which overwrite theirs with their process
    titles, are found as their raylet's descendants)."""
    second: str


def descendants(pid: int) -> set[int]:
    found = set()
    with contextlib.suppress(OSError):
        for task in Path(f"/proc/{pid}/task").iterdir():
            for child in (task / "children").read_text().split():
                found |= {int(child)} | descendants(int(child))
    return found


def processes_of(token: str) -> set[int]:
    roots = set(started_with(token))
    return roots.union(*(descendants(pid) for pid in roots))


def title(pid: int) -> str:
    with contextlib.suppress(OSError):
        return Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0].decode()
    return ""


def kill(pids: set[int], signum=signal.SIGKILL) -> None:
    for pid in pids:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signum)


@pytest.fixture()
def two_nodes(monkeypatch) -> Iterator[TwoNodes]:
    needs_ray()
    ray_command = str(Path(sys.executable).with_name("ray"))
    auth = {"RAY_AUTH_TOKEN": secrets.token_hex(32)}  # the cluster's own, for every node
    for name, value in auth.items():
        monkeypatch.setenv(name, value)  # for the benchmarks this test starts
    temp = Path(tempfile.mkdtemp(prefix="wb-ray-", dir="/tmp"))  # short: Ray's socket paths
    port = free_port()
    tokens = TwoNodes(f"127.0.0.1:{port}", f"head-{os.getpid()}", f"second-{os.getpid()}")
    common = ["--node-ip-address=127.0.0.1", "--num-cpus=1", "--disable-usage-stats"]
    common_ports = ["--dashboard-agent-listen-port", "--metrics-export-port"]
    common_ports += ["--runtime-env-agent-port", "--dashboard-agent-grpc-port"]

    def start(token: str, *argv: str) -> None:
        ports = [f"{option}={free_port()}" for option in common_ports]
        env = {**os.environ, **auth, **FAST_HEALTH_CHECKS, TOKEN: token}
        # A local instance started earlier in this process (tests/test_workers.py) left
        # Ray's loopback-only switch set, which refuses a second node.
        env.pop(RAY_LOCAL_ONLY, None)
        started = subprocess.run(
            [ray_command, "start", *common, *ports, *argv],
            env=env,
            capture_output=True,
            text=True,
            timeout=180,
        )
        assert started.returncode == 0, started.stdout + started.stderr

    try:
        start(
            tokens.head,
            "--head",
            f"--port={port}",
            f"--ray-client-server-port={free_port()}",
            "--include-dashboard=false",
            f"--temp-dir={temp}",
        )
        start(tokens.second, f"--address={tokens.address}", '--resources={"second": 1}')
        yield tokens
    finally:
        everything = processes_of(tokens.head) | processes_of(tokens.second)
        kill(everything, signal.SIGTERM)
        kill(still_alive(everything, within=10.0))
        shutil.rmtree(temp, ignore_errors=True)


def bench_killing_the_second_node(address: str, case_file: str, assets_dir: str, second: str):
    """In a process of its own (Ray's driver state, its auth token among it, must not stay
    in the test process, whose other tests start local instances): the benchmark on the
    cluster, the second node (its raylet, agents and workers) killed at the first run in
    after it started one of its own. Writes the report and what was killed to a JSON file
    beside the case file."""
    held: list[str] = []
    killed: dict = {}

    def kill_the_second_node(done, total, name):
        if held:
            return
        nodes = processes_of(second)
        held.extend(t for pid in nodes if (t := title(pid)).startswith("ray::run_in"))
        if held:
            kill(nodes)
            killed.update(done=done, pids=sorted(nodes))

    cases = load_cases(case_file).cases
    started = time.perf_counter()
    report = run_bench(
        cases,
        assets_dir,
        BenchOptions(stages=(STAGES,), seeds=RUNS),
        kill_the_second_node,
        RayCluster(address),
    )
    wall = time.perf_counter() - started
    out = Path(case_file).with_name("killed.json")
    out.write_text(json.dumps({"report": report, "held": held, "killed": killed, "wall": wall}))


def test_a_two_node_cluster_gives_the_serial_verdicts_and_survives_a_dead_node(
    two_nodes, assets_dir, tmp_path
):
    case_file = tmp_path / "cases.toml"
    case_file.write_text(CASES, encoding="utf-8")
    argv = ["bench", "--cases", str(case_file), "--stages", STAGES, "--seeds", str(RUNS)]
    argv += ["--assets", str(assets_dir), "--offline"]

    assert main([*argv, "--jobs", "1", "--json", str(tmp_path / "serial.json")]) == 0
    serial = json.loads((tmp_path / "serial.json").read_text())
    started = time.perf_counter()
    command = [str(Path(sys.executable).with_name("workbench")), *argv]
    command += ["--ray", two_nodes.address, "--json", str(tmp_path / "ray.json")]
    done = subprocess.run(command, capture_output=True, text=True, timeout=600)
    cli_wall = time.perf_counter() - started
    assert done.returncode == 0, done.stderr
    on_cluster = json.loads((tmp_path / "ray.json").read_text())
    assert f"(Ray, {two_nodes.address}, started in" in done.stderr
    assert on_cluster["workers"]["slots"] == 2  # the head's CPU and the second node's
    assert without_timings(on_cluster["cases"]) == without_timings(serial["cases"])
    assert on_cluster["summary"][STAGES]["verified"] == RUNS

    # Again, and kill the second node mid-run.
    second = processes_of(two_nodes.second)
    driver = multiprocessing.get_context("spawn").Process(
        target=bench_killing_the_second_node,
        args=(two_nodes.address, str(case_file), str(assets_dir), two_nodes.second),
    )
    driver.start()
    driver.join(600)
    assert driver.exitcode == 0
    result = json.loads((tmp_path / "killed.json").read_text())
    report, held, killed = result["report"], result["held"], result["killed"]
    assert held, "the second node never ran a run while the others were going"
    assert not still_alive(second | set(killed["pids"]), within=10.0)
    assert report["partial"] is False and len(report["cases"]) == RUNS
    assert report["summary"]["errors"] == 0
    assert without_timings(report["cases"]) == without_timings(serial["cases"])
    on_second = [e for e in report["cases"] if e["pid"] in killed["pids"]]
    assert len(on_second) <= killed["done"]  # it finished these before it died: the run it
    # held when killed, and those not started, ran on the head
    print(
        f"\ntwo nodes: --ray {two_nodes.address}: {cli_wall:.1f} s for {RUNS} runs, verdicts "
        f"as --jobs 1 ({serial['workers']['wall_seconds']:.1f} s); the second node killed "
        f"after {killed['done']} runs were in, running {held}: {result['wall']:.1f} s, "
        f"{len(on_second)} runs done there, {RUNS - len(on_second)} on the head, no errors"
    )
