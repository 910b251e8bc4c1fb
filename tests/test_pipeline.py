"""The pipeline: stages in order, implied stages, stops at the first failure, time limits."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from workbench.cases import load_cases
from workbench.events import StageFinished, StageStarted
from workbench.files import PROJECT_DIR
from workbench.grasp import solve_grasp
from workbench.pipeline import STAGES, PipelineOptions, run_pipeline, stages_through
from workbench.results import StageResult
from workbench.scenario import Placement
from workbench.scene import Scene


def test_a_stage_implies_the_ones_before_it():
    assert stages_through("plan") == ("grasp", "plan")
    assert stages_through(["trajectory", "grasp"]) == STAGES[:3]
    with pytest.raises(ValueError, match="unknown stage"):
        stages_through("dance")


def test_stages_run_in_order_with_events(scene):
    events = []
    report = run_pipeline(scene, "plan", seed=0, on_event=events.append)
    assert report.ok and report.reason == "ok" and report.failed_stage is None
    marks = [
        (type(e).__name__, e.name) for e in events if isinstance(e, (StageStarted, StageFinished))
    ]
    assert marks == [
        ("StageStarted", "grasp"),
        ("StageFinished", "grasp"),
        ("StageStarted", "plan"),
        ("StageFinished", "plan"),
    ]


def test_the_run_stops_at_the_first_failure(scene, default_scenario):
    far = default_scenario.replace(cube_goal=Placement((1.2, 0.3, 0.93)))
    report = run_pipeline(scene, "control", scenario=far)
    assert not report.ok
    assert report.failed_stage == "grasp" and report.reason == "unreachable"
    assert report.results["grasp"].message.startswith("no grasp at the goal: ")
    assert list(report.results) == ["grasp"]


def test_a_stage_over_its_time_limit_fails_with_timeout(scene):
    report = run_pipeline(scene, "plan", PipelineOptions(stage_time_limit=1e-9))
    assert report.failed_stage == "plan" and report.reason == "timeout"


def test_every_stage_result_keeps_the_protocol_and_its_figures_are_json(scene):
    report = run_pipeline(scene, "trajectory", seed=0)
    assert report.ok and list(report.results) == list(STAGES[:3])
    for name, result in report.results.items():
        assert isinstance(result, StageResult), name
        figures = result.figures()
        assert not {"ok", "reason", "message"} & set(figures), name
        assert json.loads(json.dumps(figures)) == figures, name
    assert report.results["plan"].figures()["waypoints"] == report.results["plan"].waypoints
    assert report.results["grasp"].figures()["start"]["ok"] is True


def test_a_run_does_not_depend_on_the_runs_before_it(default_scenario, assets_dir):
    """A benchmark's worker plans case after case on one Scene: each must plan as it would
    alone. (Coal's GJK used to start from each pair's last answer, so a verdict near a
    margin, and the plan after it, depended on the queries before: this pair of
    obstacles.toml cases planned with 78 or 84 iterations.)"""
    obstacles = load_cases(PROJECT_DIR / "assets" / "cases" / "obstacles.toml")
    cases = {c.name: c for c in obstacles.cases}
    before, case = cases["post-in-the-way"].scenario, cases["post-turn-between"].scenario

    def plan(scene):
        plan = run_pipeline(scene, "plan", seed=0, scenario=case).results["plan"]
        return plan.figures()["iterations"], plan.path.q

    alone = plan(Scene(case, assets_dir))
    shared = Scene(case, assets_dir)
    run_pipeline(shared, "plan", seed=0, scenario=before)
    after = plan(shared)
    assert alone[0] == after[0] and np.array_equal(alone[1], after[1])


def test_every_stage_is_described_once_in_the_order_they_run():
    """The pipeline, the benchmark and the command line read the same descriptions."""
    from workbench.results import STAGES
    from workbench.stages import STAGE

    assert tuple(STAGE) == STAGES
    assert all(STAGE[name].name == name for name in STAGES)


def test_the_grasp_stage_grasps_the_cube_where_the_task_picks_it(scene, default_scenario):
    """anywhere-050's goal, beside the wall: at the scenario's height (the lab's 5 mm gap)
    one arm posture clears the wall by 2.5 mm, but the task sets the cube down on the
    table, 4 mm lower, where none does (searched over the whole chest range). The stage
    grasps where the task does, so its verdict is one the task can use."""
    goal = Placement((0.3353, -0.4022, default_scenario.cube_rest_z), 0.4034)
    assert solve_grasp(scene, goal).ok  # 4 mm above where it rests
    case = dataclasses.replace(default_scenario, cube_goal=goal)
    grasps = run_pipeline(scene, "grasp", seed=0, scenario=case).results["grasp"]
    assert grasps.start.ok and not grasps.goal.ok
    assert grasps.goal.reason == "collision" and "wall" in grasps.goal.message
