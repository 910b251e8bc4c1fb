"""The benchmark runner (workbench/bench.py): runs that carry everything they need, one
Scene per environment, reports in case-file order, Ctrl-C in the middle of a benchmark.
(Runs in worker processes and on Ray: tests/test_workers.py; the `bench` command and its
JSON: tests/test_cli.py.)"""

from __future__ import annotations

import dataclasses
import pickle
import shutil
import sys
from pathlib import Path

import pytest

from workbench.assets import ENV_VAR, AssetsNotFound
from workbench.bench import (
    BenchInterrupted,
    BenchOptions,
    BenchWorker,
    InThisProcess,
    bench_runs,
    run_bench,
    run_sweep,
)
from workbench.cases import load_cases
from workbench.options import OptionError
from workbench.pipeline import PipelineOptions, apply_setting
from workbench.scenario import Obstacle, Placement, scenario_from_dict

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

PROJECT = Path(__file__).resolve().parent.parent


@pytest.fixture()
def two_cases(two_cases_file):
    """The lab's task and one whose goal is out of reach (tests/conftest.py)."""
    return load_cases(two_cases_file).cases


def test_a_run_carries_its_scenario_as_text_not_as_a_path(tmp_path, two_cases_file, assets_dir):
    folder = shutil.copytree(two_cases_file.parent, tmp_path / "cases")
    two_cases = load_cases(folder / two_cases_file.name).cases
    runs = bench_runs(two_cases, assets_dir, BenchOptions(seeds=2))
    assert [(run.case, run.seed) for run in runs] == [
        ("far", 0),
        ("far", 1),
        ("lab-default", 0),
        ("lab-default", 1),
    ]
    for run, case in zip(runs[::2], two_cases):
        assert scenario_from_dict(tomllib.loads(run.scenario_toml)) == case.scenario
    assert pickle.loads(pickle.dumps(runs)) == runs  # what a worker process receives
    (folder / "scenario.toml").unlink()  # the runs do not need the file any more
    entry = BenchWorker().run(runs[2])
    assert entry["grasp"]["start"]["verified"] and entry["grasp"]["goal"]["verified"]
    assert entry["expect"] == "nothing" and "error" not in entry


def test_a_worker_builds_one_scene_per_environment(two_cases, assets_dir):
    worker = BenchWorker()
    far, lab = (case.scenario for case in two_cases)
    scene = worker.scene(far, assets_dir)
    assert scene.scenario == far
    other_cube = worker.scene(lab, assets_dir)  # another cube, the same environment
    assert other_cube.model is scene.model and other_cube.scenario == lab
    box = Obstacle("box", (0.05, 0.05, 0.05), Placement((0.6, 0.4, 0.9)))
    moved = dataclasses.replace(lab, obstacles=(*lab.obstacles, box))
    assert worker.scene(moved, assets_dir).model is not scene.model


def test_a_worker_without_the_starting_machines_folder_finds_its_own(
    tmp_path, assets_dir, monkeypatch
):
    """On another machine the folder the benchmark started with may not exist: the worker
    finds the model files there as the command line does (here: WORKBENCH_ASSETS)."""
    monkeypatch.setenv(ENV_VAR, str(assets_dir))
    assert BenchWorker().package_dir(str(tmp_path / "not-here"), offline=True) == assets_dir
    monkeypatch.setenv(ENV_VAR, str(tmp_path))
    with pytest.raises(AssetsNotFound, match=f"{tmp_path} named by {ENV_VAR}"):
        BenchWorker().package_dir(str(tmp_path / "not-here"), offline=True)


def test_a_run_that_raises_is_an_entry_and_the_others_go_on(two_cases, tmp_path):
    first = bench_runs(two_cases, tmp_path, BenchOptions())[0]
    broken = dataclasses.replace(first, scenario_toml="name = 'x'\n")
    entry = BenchWorker().run(broken)
    assert entry["error"].startswith("ScenarioError") and "is missing" in entry["error"]
    assert entry["name"] == "far" and "traceback" in entry


def test_a_report_says_where_its_runs_ran(two_cases, assets_dir):
    report = run_bench(two_cases, assets_dir, BenchOptions(stages=("grasp",)))
    assert [entry["name"] for entry in report["cases"]] == ["far", "lab-default"]
    assert report["partial"] is False and report["runs_planned"] == 2
    workers = report["workers"]
    assert workers["scheduler"] == "this process" and workers["slots"] == 1
    assert workers["processes"] == 1 and len(workers["hosts"]) == 1
    assert workers["wall_seconds"] > 0 and len(workers["load_average_at_start"]) == 3
    assert report["summary"]["grasp"]["verified"] == 3  # the far goal is out of reach


def test_a_sweep_hands_every_run_to_the_workers_at_once(two_cases, assets_dir):
    started = []

    class Counting(InThisProcess):
        def started(self):
            started.append(1)
            return super().started()

    variants = [BenchOptions(settings=(("grasp.restarts", value),)) for value in ("0", "3")]
    reports = run_sweep(two_cases, assets_dir, variants, workers=Counting())
    assert started == [1]
    assert [report["cases"][0]["settings"] for report in reports] == [
        {"grasp.restarts": "0"},
        {"grasp.restarts": "3"},
    ]


def test_ctrl_c_keeps_the_runs_that_finished_marked_partial(two_cases, assets_dir):
    def interrupt_after_the_first(done, total, name):
        if done == 1:
            raise KeyboardInterrupt  # what Ctrl-C raises in this process

    with pytest.raises(BenchInterrupted) as interrupted:
        run_bench(two_cases, assets_dir, BenchOptions(seeds=2), interrupt_after_the_first)
    (report,) = interrupted.value.reports
    assert report["partial"] is True and report["runs_planned"] == 4
    assert [(entry["name"], entry["seed"]) for entry in report["cases"]] == [("far", 0)]
    assert report["summary"]["grasp"]["runs"] == 2  # the two ends of the one finished run


def test_nested_options_can_be_set_by_their_dotted_path():
    """task.approach is the joint-space search of the approach and retreat: its wall-clock
    limit is what a loaded machine trips first (see the README's big benchmarks)."""
    options = apply_setting(PipelineOptions(), "task.approach.time_limit", "60")
    assert options.task.approach.time_limit == 60.0
    assert options.task.approach.max_iterations == PipelineOptions().task.approach.max_iterations
    with pytest.raises(OptionError, match="task.approach.time_limit: must be more than 0"):
        apply_setting(PipelineOptions(), "task.approach.time_limit", "-1")
    for unknown in ("task.nosuch.time_limit", "task.lift_height.x", "plan", "stage_time_limit"):
        with pytest.raises(OptionError, match=f"{unknown}: unknown setting"):
            apply_setting(PipelineOptions(), unknown, "1")
