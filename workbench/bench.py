"""Benchmarks: run the pipeline over a case file, check every result independently.

`run_bench` runs each case of a case file (workbench/cases.py) for each seed through the
stages asked for, and returns a JSON-able report::

    {"cases": [{"name", "seed", "settings", "grasp": {"start": {...}, "goal": {...}},
                "plan": {...}, ...}],
     "summary": {"grasp": {...}, "plan": {...}, ...}}

Every stage entry has `ok` (what the stage said) and `verified` (what the stage's
`verify_*` function, run here again on the result, says). A case that raises is recorded
as failed with its error and the run goes on. `settings` overrides options
(`carry.max_iterations=100`); a sweep runs the whole file once per value of one setting,
which is how the report's experiments are reproduced (see the README).

Runs are independent: each is a `BenchRun` that carries all it needs (the scenario as TOML
text, the seed, the options), its randomness comes only from its own seed, and it runs in
a `BenchWorker` that builds each environment's Scene once and reuses it. So the runs can
go to other processes or machines (workbench/workers.py) and the report is the same as a
serial run's, in the case file's order: only the timings and the `host` and `pid` of each
entry say where it ran.
"""

from __future__ import annotations

import contextlib
import functools
import os
import signal
import socket
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import pinocchio as pin

from workbench.assets import check_assets, ensure_assets
from workbench.cases import Case
from workbench.grasp import GraspOptions, solve_grasp
from workbench.options import AT_LEAST_ONE, NON_NEGATIVE, POSITIVE, check_ranges
from workbench.pipeline import RunReport, pipeline_options, run_pipeline, stages_through
from workbench.scenario import Scenario, scenario_from_toml, scenario_to_toml
from workbench.scene import Scene
from workbench.stages import STAGE, grasped_placements


@dataclass(frozen=True)
class BenchOptions:
    stages: tuple[str, ...] = ("grasp",)
    seeds: int = 1
    """Each case runs with seeds 0 .. seeds - 1."""
    time_limit: float | None = None
    """Wall-clock bound (s) on each stage of each case, and on its task plan
    (`task.time_limit`) unless a setting gives another (`pipeline_options`)."""
    settings: tuple[tuple[str, str], ...] = ()
    """Option overrides, as ("carry.max_iterations", "100") pairs."""
    reachability_restarts: int = 0
    """When > 0, also decide whether each grasp placement is reachable at all, by this many
    random restarts: the grasp success rate is then quoted over reachable placements."""

    def __post_init__(self) -> None:
        check_ranges(
            self, seeds=AT_LEAST_ONE, time_limit=POSITIVE, reachability_restarts=NON_NEGATIVE
        )


ProgressCallback = Callable[[int, int, str], None]
WARM_START_OFFSET_M = 0.01
"""A warm start is timed from the grasp of a placement this far away in a random
direction: one translation step of the planner (`CarryOptions.translation_step`)."""
_REACHABILITY_SEEDS = 10_000
"""The reachability restarts of a run with seed s draw from seed s + this: not the
run's own draws, and the same for the same seed wherever it runs."""


@dataclass(frozen=True)
class BenchRun:
    """One run of a benchmark (a case, a seed, the options), with all it needs to run in
    another process or on another machine: the scenario travels as its TOML text, since a
    path would name a file on this machine only."""

    case: str
    scenario_toml: str
    source: str
    """Where the scenario was read from, for messages."""
    seed: int
    options: BenchOptions
    assets_dir: str
    """The model files' folder on the machine that started the benchmark (see
    `BenchWorker.package_dir` for a worker on a machine without it)."""
    offline: bool = False
    """Never download the model files (a worker that has none fails its runs instead)."""
    expect: str | None = None


def bench_runs(
    cases: Sequence[Case], assets_dir, options: BenchOptions, offline: bool = False
) -> list[BenchRun]:
    """The runs of a benchmark, in report order: every case of the file, each seed."""
    return [
        BenchRun(
            case=case.name,
            scenario_toml=scenario_to_toml(case.scenario),
            source=case.scenario.source,
            seed=seed,
            options=options,
            assets_dir=str(assets_dir),
            offline=offline,
            expect=case.expect,
        )
        for case in cases
        for seed in range(options.seeds)
    ]


class BenchWorker:
    """Runs benchmark runs, one at a time, in one process: the Scene of each environment
    (robot base, table, obstacles) is built on its first run and reused by the others, and
    the model files are looked for once. Holds mutable caches: one per process (or per
    serial benchmark), never shared between threads."""

    def __init__(self, cancel=None):
        self.cancel = cancel
        """Stops a running pipeline at its next check when set (anything with is_set())."""
        self._scenes: dict = {}
        self._package_dirs: dict[tuple[str, bool], Path] = {}

    def run(self, run: BenchRun) -> dict:
        """The report entry of one run (a run that raises is an entry with its error)."""
        options = run.options
        entry = _entry_head(run)
        started = time.perf_counter()
        try:
            scenario = scenario_from_toml(run.scenario_toml, source=run.source)
            scene = self.scene(scenario, self.package_dir(run.assets_dir, run.offline))
            report = run_pipeline(
                scene,
                stages_through(options.stages),
                pipeline_options(options.settings, options.time_limit),
                seed=run.seed,
                cancel=self.cancel,
            )
            entry.update(stage_summaries(scene, report, options, run.seed))
        except Exception as error:  # noqa: BLE001 - a crashing case is a result, not the end
            entry["error"] = f"{type(error).__name__}: {error}"
            entry["traceback"] = traceback.format_exc(limit=4)
        entry["host"] = socket.gethostname()
        entry["pid"] = os.getpid()
        entry["run_seconds"] = time.perf_counter() - started
        return entry

    def scene(self, scenario: Scenario, package_dir: Path) -> Scene:
        """One Scene per environment (robot and base, table, obstacles, box): cases share it."""
        key = (scenario.world_key(), package_dir)
        if key not in self._scenes:
            self._scenes[key] = Scene(scenario, package_dir)
        return self._scenes[key].for_scenario(scenario)

    def package_dir(self, assets_dir: str, offline: bool) -> Path:
        """The model files: the folder the benchmark started with when this machine has it
        and it verifies, else found here the way the command line finds them
        (`WORKBENCH_ASSETS`, the checkout, the user cache; fetched unless `offline`).
        Every folder that verifies holds the same files (the manifest's hashes)."""
        key = (assets_dir, offline)
        if key not in self._package_dirs:
            given = Path(assets_dir)
            self._package_dirs[key] = (
                given if check_assets(given).ok else ensure_assets(offline=offline).package_dir
            )
        return self._package_dirs[key]


@functools.cache
def _worker_of_this_process() -> BenchWorker:
    """The BenchWorker of a worker process (a process pool's or Ray's): its Scenes live as
    long as the process, for every run it is given. Per process, never shared between
    threads: such a process runs one task at a time, and the command's own process never
    calls this (a serial benchmark makes its own `BenchWorker`)."""
    return BenchWorker()


def run_in_worker_process(run: BenchRun) -> dict:
    """A worker process's task: one run, with the process's Scenes."""
    return _worker_of_this_process().run(run)


def start_worker_process(cancel) -> None:
    """A process pool's initializer. Ctrl-C belongs to the main process, which sets
    `cancel` (a multiprocessing Event): the running pipeline stops at its next check."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _worker_of_this_process().cancel = cancel


def failed_entry(run: BenchRun, error: BaseException) -> dict:
    """The entry of a run whose worker did not answer (it died, or could not be reached)."""
    return {**_entry_head(run), "error": f"{type(error).__name__}: {error}"}


def _entry_head(run: BenchRun) -> dict:
    entry = {"name": run.case, "seed": run.seed, "settings": dict(run.options.settings)}
    if run.expect:
        entry["expect"] = run.expect
    return entry


@dataclass(frozen=True)
class StartedWorkers:
    """Workers ready for runs (see `Workers`)."""

    about: dict
    """JSON-able: the scheduler, how many runs at a time (``slots``), the seconds it took to
    start (``startup_seconds``; None when the workers start with their first runs)..."""
    results: Callable[[Sequence[BenchRun]], Iterator[tuple[int, dict]]]
    """Runs them all and yields (index in the runs, entry) as each finishes, in any order."""


class Workers(Protocol):
    """Where a benchmark's runs run: `InThisProcess`, or workbench/workers.py's
    `LocalProcesses` and `RayCluster`. Leaving `started()` (also by an exception, such as
    Ctrl-C's KeyboardInterrupt) stops every run still going."""

    def started(self) -> AbstractContextManager[StartedWorkers]: ...


@dataclass(frozen=True)
class InThisProcess:
    """One run after another in this process (Ctrl-C interrupts the running one)."""

    @contextlib.contextmanager
    def started(self) -> Iterator[StartedWorkers]:
        worker = BenchWorker()
        yield StartedWorkers(
            {"scheduler": "this process", "slots": 1, "startup_seconds": 0.0},
            lambda runs: ((index, worker.run(run)) for index, run in enumerate(runs)),
        )


class BenchInterrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM, SIGHUP: `signum`) during a benchmark: the workers were stopped;
    `reports` hold the runs that had finished, each marked ``"partial": true``."""

    def __init__(self, reports: list[dict], signum: int = signal.SIGINT):
        super().__init__("benchmark interrupted")
        self.reports = reports
        self.signum = signum


def run_bench(
    cases: Sequence[Case],
    assets_dir,
    options: BenchOptions = BenchOptions(),
    on_progress: ProgressCallback | None = None,
    workers: Workers | None = None,
    offline: bool = False,
) -> dict:
    """Run every case for every seed; returns the JSON-able report (see module docstring).
    `workers` says where the runs run (default: in this process, one after another)."""
    return run_sweep(cases, assets_dir, (options,), on_progress, workers, offline)[0]


def run_sweep(
    cases: Sequence[Case],
    assets_dir,
    variants: Sequence[BenchOptions],
    on_progress: ProgressCallback | None = None,
    workers: Workers | None = None,
    offline: bool = False,
    on_started: Callable[[dict], None] | None = None,
) -> list[dict]:
    """One report per option set in `variants`, every run of them all handed to the same
    workers at once (so that they stay busy across the variants).

    Each report has its entries in case-file order, and says where its runs ran
    (``"workers"``: the scheduler, how many runs at a time, the processes and hosts that
    ran them, the wall time). Ctrl-C stops the workers and raises `BenchInterrupted`
    holding the reports of the runs that had finished. `on_started` is called with the
    workers' description once they are ready (Ray's start-up can take seconds)."""
    workers = InThisProcess() if workers is None else workers
    planned = [bench_runs(cases, assets_dir, options, offline) for options in variants]
    runs = [run for variant in planned for run in variant]
    entries: list[dict | None] = [None] * len(runs)
    progress = on_progress or (lambda done, total, name: None)
    load = os.getloadavg()
    started = time.perf_counter()
    about: dict = {}
    done = 0
    progress(0, len(runs), "starting")
    try:
        with workers.started() as pool:
            about = dict(pool.about)
            if on_started is not None:
                on_started(about)
            for index, entry in pool.results(runs):
                entries[index] = entry
                done += 1
                progress(done, len(runs), f"{entry['name']} seed {entry['seed']}")
    except KeyboardInterrupt as interrupt:  # Ctrl-C, or the command line's SIGTERM/SIGHUP
        about["wall_seconds"] = time.perf_counter() - started
        signum = getattr(interrupt, "signum", signal.SIGINT)
        raise BenchInterrupted(_reports(planned, entries, variants, about, load), signum) from None
    about["wall_seconds"] = time.perf_counter() - started
    return _reports(planned, entries, variants, about, load)


def _reports(planned, entries, variants, about: dict, load) -> list[dict]:
    """One report per variant, from the entries that have finished (in run order)."""
    reports = []
    offset = 0
    finished = [entry for entry in entries if entry is not None]
    where = {
        "hosts": sorted({entry["host"] for entry in finished if "host" in entry}),
        "processes": len({(e["host"], e["pid"]) for e in finished if "pid" in e}),
        "load_average_at_start": [round(value, 2) for value in load],
    }
    for options, runs in zip(variants, planned):
        mine = [entry for entry in entries[offset : offset + len(runs)] if entry is not None]
        offset += len(runs)
        stages = stages_through(options.stages)
        reports.append(
            {
                "stages": list(stages),
                "cases": mine,
                "summary": summarize(mine, stages),
                "partial": len(mine) < len(runs),
                "runs_planned": len(runs),
                "workers": {**about, **where},
            }
        )
    return reports


def stage_summaries(
    scene: Scene, report: RunReport, options: BenchOptions | None = None, seed: int = 0
) -> dict:
    """JSON-able figures of each stage of a run: its verdict (`ok`, `reason`, `message`),
    its `figures()`, and `verified`: the stage's result checked again by its verify
    function. The grasp stage has one such entry per end (``start``, ``goal``); with bench
    options, grasps also get a timed warm start and (when asked) a reachability verdict."""
    summaries = {}
    for name in report.stages:
        result = report.results.get(name)
        if result is None:
            summaries[name] = {"ok": False, "verified": False, "reason": "not_run"}
        elif name == "grasp":
            summaries[name] = _grasp_summary(scene, report, options, seed)
        else:
            summaries[name] = {
                "ok": result.ok,
                "verified": bool(STAGE[name].verified(scene, result, report)),
                "reason": result.reason,
                "message": result.message,
                **result.figures(),
            }
    return summaries


def _grasp_summary(scene: Scene, report: RunReport, options: BenchOptions | None, seed: int):
    """The grasp stage's figures per end, each with its verdict checked again; with bench
    options, a timed warm start and (when asked) a reachability verdict."""
    result = report.results["grasp"]
    summary = result.figures()
    verified = STAGE["grasp"].verified(scene, result, report)
    scenario = scene.scenario
    rng = np.random.default_rng(seed)
    for end, grasp, placement in zip(
        ("start", "goal"), (result.start, result.goal), grasped_placements(scenario)
    ):
        entry = summary[end]
        entry["verified"] = verified[end]
        if options is None:
            continue
        if grasp.ok:
            entry.update(_warm_start(scene, placement, rng))
        if options.reachability_restarts > 0:
            entry["reachable"] = grasp.ok or _reachable(scene, placement, options, seed)
    return summary


def _warm_start(scene: Scene, placement: pin.SE3, rng) -> dict:
    """Time a warm start: from the grasp of a placement `WARM_START_OFFSET_M` away."""
    direction = rng.normal(size=3)
    nearby = pin.SE3(
        placement.rotation,
        placement.translation + WARM_START_OFFSET_M * direction / np.linalg.norm(direction),
    )
    near = solve_grasp(scene, nearby, options=GraspOptions(check_collisions=False))
    if not near.ok:
        return {"warm_ok": False}
    warm = solve_grasp(scene, placement, near.q, GraspOptions(restarts=0))
    return {"warm_ok": warm.ok, "warm_seconds": warm.seconds, "warm_iterations": warm.iterations}


def _reachable(scene: Scene, placement, options: BenchOptions, seed: int) -> bool:
    restarts = GraspOptions(restarts=options.reachability_restarts, explain=False)
    return solve_grasp(
        scene, placement, options=restarts, rng=np.random.default_rng(_REACHABILITY_SEEDS + seed)
    ).ok


# ---------------------------------------------------------------------------- summaries


def summarize(entries: list[dict], stages: Sequence[str]) -> dict:
    """Success rates and time percentiles per stage."""
    summary = {}
    for stage in stages:
        if stage == "grasp":
            ends = [e["grasp"][end] for e in entries if "grasp" in e for end in ("start", "goal")]
            row = _rates(ends, len(entries) * 2)
            row.update(_percentiles("seconds", [g["seconds"] for g in ends]))
            row.update(
                _percentiles("verified_seconds", [g["seconds"] for g in ends if g["verified"]])
            )
            row.update(
                _percentiles(
                    "warm_seconds", [g["warm_seconds"] for g in ends if "warm_seconds" in g]
                )
            )
            reachable = [g for g in ends if g.get("reachable")]
            if any("reachable" in g for g in ends):
                row["reachable"] = len(reachable)
                row["verified_of_reachable"] = _fraction(
                    sum(g["verified"] for g in reachable), len(reachable)
                )
            summary[stage] = row
        else:
            runs = [e[stage] for e in entries if stage in e]
            row = _rates(runs, len(entries))
            row.update(_percentiles("seconds", [r["seconds"] for r in runs if r.get("ok")]))
            if stage == "control":
                for name in (
                    "final_position_error_m",
                    "tracking_rms_rad",
                    "tracking_max_rad",
                    "real_time_factor",
                ):
                    row.update(
                        _percentiles(name, [r[name] for r in runs if name in r and r["verified"]])
                    )
                planned = sum(bool(e.get("plan", {}).get("verified")) for e in entries)
                row["planned"] = planned
                row["verified_of_planned"] = _fraction(row["verified"], planned)
                carried = sum(bool(e.get("plan", {}).get("carry_ok")) for e in entries)
                row["carry_planned"] = carried
                row["verified_of_carry_planned"] = _fraction(row["verified"], carried)
            if stage in ("plan", "trajectory", "control"):
                reasons = {}
                for r in runs:
                    reasons[r["reason"]] = reasons.get(r["reason"], 0) + 1
                row["reasons"] = reasons
            if stage == "plan":
                for name in ("first_path_seconds", "carry_seconds"):
                    values = [
                        r[name] for r in runs if r.get("carry_ok") and r.get(name) is not None
                    ]
                    row.update(_percentiles(name, values))
            summary[stage] = row
    summary["errors"] = sum("error" in e for e in entries)
    return summary


def _rates(runs: list[dict], expected: int) -> dict:
    return {
        "runs": expected,
        "ok": sum(bool(r.get("ok")) for r in runs),
        "verified": sum(bool(r.get("verified")) for r in runs),
        "success_rate": _fraction(sum(bool(r.get("verified")) for r in runs), expected),
    }


def _percentiles(name: str, values: list[float]) -> dict:
    if not values:
        return {}
    values = np.asarray(values, dtype=float)
    return {
        f"{name}_min": float(values.min()),
        f"{name}_median": float(np.median(values)),
        f"{name}_p95": float(np.percentile(values, 95)),
        f"{name}_max": float(values.max()),
    }


def _fraction(count: int, total: int) -> float | None:
    return count / total if total else None
