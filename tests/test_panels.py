"""The workbench panels in-process, without a browser: gizmo moves, grasp previews, the
scenario library's folder rules, the job runner, the planner panel's live trees.

One app (one viser server on a free port) serves the whole module; each test puts the
cubes back where the default scenario has them before it starts.
"""

from __future__ import annotations

import asyncio
import dataclasses
import threading
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from panels import JobRunner, ScenarioAccessError, ScenarioLibrary, WorkbenchApp, plain_name
from panels.scene_panel import COLORS, placement_wxyz
from panels.tree_view import TreeBuffer
from workbench.events import TreeExtended
from workbench.grasp import verify_grasp
from workbench.planner import PlanOptions
from workbench.scenario import Placement, load_scenario

WAIT = 30.0


@pytest.fixture(scope="module")
def app(scene, tmp_path_factory):
    folder = tmp_path_factory.mktemp("scenarios")
    recordings = tmp_path_factory.mktemp("recordings")
    workbench = WorkbenchApp(scene, port=0, scenario_dirs=[folder], recordings_dir=recordings)
    assert workbench.wait_idle(WAIT)
    yield workbench
    workbench.stop()


@pytest.fixture
def fresh(app, default_scenario):
    """The app with both cubes back at the default scenario's placements."""
    for which in ("start", "goal"):
        app.scene_panel.move_cube(which, getattr(default_scenario, f"cube_{which}"))
    assert app.wait_idle(WAIT)
    snapshot = app.state.snapshot()
    assert snapshot.start.ok and snapshot.goal.ok
    return app


def on_table(scenario, x, y, yaw=0.0) -> Placement:
    return Placement((x, y, scenario.cube_rest_z), yaw)


def box_color(app, which):
    return tuple(int(c) for c in app.scene_panel.cube_boxes[which].color)


# ---------------------------------------------------------------------------- gizmos


def test_a_reachable_start_moves_the_robot_onto_a_verified_grasp(fresh, default_scenario):
    before = fresh.scene_panel.robot.q.copy()
    placement = on_table(default_scenario, 0.32, -0.34, -0.2)
    fresh.scene_panel.move_cube("start", placement)
    assert fresh.wait_idle(WAIT)
    snapshot = fresh.state.snapshot()
    assert snapshot.start.ok, snapshot.start.message
    assert snapshot.scenario.cube_start == placement
    assert snapshot.scene.scenario.cube_start == placement  # what the stages will read
    q = fresh.scene_panel.robot.q
    np.testing.assert_allclose(q, snapshot.start.q)
    assert np.max(np.abs(q - before)) > 0.01
    assert verify_grasp(snapshot.scene, q, placement).ok
    assert box_color(fresh, "start") == COLORS["start"]
    assert "grasp ok" in fresh.scene_panel.cube_status["start"].content


def test_an_unreachable_start_turns_the_cube_red_and_says_why(fresh, default_scenario):
    good = fresh.state.snapshot().start
    fresh.scene_panel.move_cube("start", on_table(default_scenario, 1.3, -0.3))
    assert fresh.wait_idle(WAIT)
    snapshot = fresh.state.snapshot()
    assert not snapshot.start.ok
    assert snapshot.start.reason in ("unreachable", "joint_limits", "not_converged")
    assert box_color(fresh, "start") == COLORS["invalid"]
    status = fresh.scene_panel.cube_status["start"].content
    assert snapshot.start.reason in status and snapshot.start.message in status
    fresh.scene_panel.move_cube("start", good.placement)
    assert fresh.wait_idle(WAIT)
    assert box_color(fresh, "start") == COLORS["start"]


def test_a_goal_off_the_table_or_in_the_wall_is_refused_with_the_scenarios_reason(
    fresh, default_scenario
):
    cases = {
        (2.0, 0.11): "not over the table top",
        (0.43, -0.1): "overlaps obstacle 'wall'",
    }
    for (x, y), expected in cases.items():
        fresh.scene_panel.move_cube("goal", on_table(default_scenario, x, y))
        assert fresh.wait_idle(WAIT)
        snapshot = fresh.state.snapshot()
        assert snapshot.goal.reason == "placement"
        assert expected in snapshot.goal.message
        assert expected.replace("'", "") in fresh.scene_panel.cube_status["goal"].content.replace(
            "'", ""
        )
        assert box_color(fresh, "goal") == COLORS["invalid"]
        assert snapshot.scenario.cube_goal == default_scenario.cube_goal  # kept the valid one


def test_a_goal_grasp_in_collision_names_the_links(fresh, default_scenario):
    # Right next to the wall: the hands are on the hooks, a wrist goes through the wall.
    fresh.scene_panel.move_cube("goal", on_table(default_scenario, 0.43, -0.02))
    assert fresh.wait_idle(WAIT)
    goal = fresh.state.snapshot().goal
    assert goal.reason == "collision", goal.message
    assert "wall" in goal.message
    assert "wall" in fresh.scene_panel.cube_status["goal"].content
    np.testing.assert_allclose(fresh.scene_panel.ghost.q, goal.q)  # the ghost shows it


def test_the_gizmo_callback_snaps_to_the_table_and_keeps_only_the_yaw(fresh, default_scenario):
    gizmo = fresh.scene_panel.cube_gizmos["start"]
    gizmo.position = (0.35, -0.27, 1.4)  # lifted: must come back to the table
    tilted = np.array([0.95, 0.2, 0.0, 0.24])
    gizmo.wxyz = tilted / np.linalg.norm(tilted)
    callback = fresh.scene_panel._cube_callback("start")
    asyncio.run(callback(SimpleNamespace(phase="end", target=gizmo)))
    assert fresh.wait_idle(WAIT)
    start = fresh.state.snapshot().start
    assert start.placement.xyz[2] == pytest.approx(default_scenario.cube_rest_z)
    assert float(gizmo.position[2]) == pytest.approx(default_scenario.cube_rest_z)
    w, z = gizmo.wxyz[0], gizmo.wxyz[3]
    assert start.placement.yaw == pytest.approx(2 * np.arctan2(z, w), abs=0.05)
    assert start.ok, start.message


def test_drag_updates_are_coalesced_into_the_latest_placement(fresh, default_scenario):
    block = threading.Event()
    fresh.jobs.submit("hold", lambda cancel: block.wait(WAIT))
    placements = [on_table(default_scenario, 0.33, -0.3 + 0.005 * i) for i in range(10)]
    jobs = [fresh.scene_panel.move_cube("start", p, final=False) for p in placements]
    block.set()
    assert fresh.wait_idle(WAIT)
    states = [job.outcome.state for job in jobs]
    assert states == ["dropped"] * 9 + ["done"]
    assert fresh.state.snapshot().start.placement == placements[-1]


def test_moving_the_obstacle_rebuilds_the_scene_or_says_why_it_cannot(fresh, default_scenario):
    panel = fresh.scene_panel
    wall = default_scenario.obstacles[0]
    old_scene = fresh.state.snapshot().scene
    onto_start = Placement((0.33, -0.3, wall.placement.xyz[2]), 0.0)
    panel.move_obstacle(0, onto_start)
    assert fresh.wait_idle(WAIT)
    assert fresh.state.snapshot().scene is old_scene
    assert tuple(int(c) for c in panel.obstacle_boxes[0].color) == COLORS["invalid"]
    assert "overlaps obstacle" in panel.obstacle_status.content
    moved = dataclasses.replace(wall.placement, xyz=(0.45, 0.4, wall.placement.xyz[2]))
    panel.move_obstacle(0, moved)
    assert fresh.wait_idle(WAIT)
    snapshot = fresh.state.snapshot()
    assert snapshot.scene is not old_scene
    assert snapshot.scene.scenario.obstacles[0].placement == moved
    assert snapshot.start.ok and snapshot.goal.ok
    panel.move_obstacle(0, wall.placement)
    assert fresh.wait_idle(WAIT)
    assert fresh.state.snapshot().scenario.obstacles == default_scenario.obstacles


# ---------------------------------------------------------------------------- scenarios


@pytest.mark.parametrize(
    "name", ["../evil", "/tmp/evil", "sub/evil", ".hidden", "", "a" * 80, "..", "x\\y"]
)
def test_plain_name_refuses_anything_but_a_file_name(name):
    with pytest.raises(ScenarioAccessError):
        plain_name(name)


def test_the_library_refuses_paths_outside_its_folders(tmp_path, default_scenario):
    inside, outside = tmp_path / "inside", tmp_path / "outside"
    inside.mkdir()
    outside.mkdir()
    library = ScenarioLibrary([inside])
    for name in ("../outside/evil", str(outside / "evil"), "../evil"):
        with pytest.raises(ScenarioAccessError):
            library.save(default_scenario, name)
    assert list(outside.iterdir()) == [] and not (tmp_path / "evil.toml").exists()
    (inside / "linked.toml").symlink_to(outside / "elsewhere.toml")
    (outside / "elsewhere.toml").write_text("not read")
    assert "linked" not in library.names()
    for name in ("../outside/elsewhere", "linked", "missing", "/etc/passwd"):
        with pytest.raises(ScenarioAccessError):
            library.load(name)
    saved = library.save(default_scenario, "mine.toml")
    assert saved == inside / "mine.toml"
    assert library.load("mine") == default_scenario.replace(name="mine")


def test_the_run_panel_saves_and_loads_only_in_the_allowed_folders(fresh):
    folder = fresh.library.save_folder
    assert fresh.run_panel.save("../escaped") is None
    assert not (folder.parent / "escaped.toml").exists()
    assert "refused" in fresh.run_panel.library_status.content
    assert "refused" in fresh.notifier.status.content
    assert fresh.run_panel.load("../../etc/passwd") is None
    path = fresh.run_panel.save("from_the_page")
    assert path == folder / "from_the_page.toml"
    assert load_scenario(path).cube_start == fresh.state.snapshot().scenario.cube_start
    assert "from_the_page" in fresh.run_panel.scenario_dropdown.options
    assert "default" in fresh.run_panel.scenario_dropdown.options  # assets/scenarios too
    job = fresh.run_panel.load("from_the_page")
    assert job.wait(WAIT).state == "done"
    assert fresh.wait_idle(WAIT)
    assert fresh.state.snapshot().scenario.name == "from_the_page"


# ---------------------------------------------------------------------------- jobs


def test_the_job_runner_cancels_the_stale_job_and_runs_the_new_one():
    runner = JobRunner()
    started, results = threading.Event(), []
    try:

        def long_job(cancel):
            started.set()
            return "cancelled" if cancel.wait(WAIT) else "ran out"

        first = runner.submit("plan", long_job, on_done=results.append)
        assert started.wait(WAIT)
        second = runner.submit("preview", lambda cancel: "preview", cancel_running=True)
        assert first.wait(WAIT).state == "cancelled"
        assert second.wait(WAIT).state == "done"
        assert results == ["cancelled"]
        assert second.outcome.result == "preview"
    finally:
        runner.stop()


def test_the_job_runner_keeps_working_after_a_job_fails():
    runner = JobRunner()
    errors = []
    try:

        def broken(cancel):
            raise RuntimeError("boom")

        failed = runner.submit("broken", broken, on_error=errors.append)
        after = runner.submit("next", lambda cancel: 42)
        assert failed.wait(WAIT).state == "failed"
        assert after.wait(WAIT).result == 42
        assert [str(e) for e in errors] == ["boom"]
    finally:
        runner.stop()


def test_a_failed_job_becomes_a_notice_and_keeps_the_last_good_result(fresh):
    fresh.clear_results()
    job = fresh.motion_panel.trajectory()  # no plan yet: it must fail, not crash
    assert job.wait(WAIT).state == "failed"
    assert "plan a path first" in fresh.notifier.status.content


# ---------------------------------------------------------------------------- planner


class _BlockingPlanner:
    """Stands in for workbench.planner: grows a fan of edges, then waits to be cancelled."""

    def __init__(self, real, edges: int):
        self.PlanOptions = real.PlanOptions
        self.real = real
        self.edges = edges
        self.started = threading.Event()

    def plan_transport(self, scene, start, goal, q_start, q_goal, options, rng, on_event, cancel):
        q = scene.q_rest
        for tree, root in ((0, start), (1, goal)):
            on_event(TreeExtended(tree, -1, 0, root, q))
        for index in range(1, self.edges + 1):
            placement = start.copy()
            placement.translation = start.translation + 0.001 * index * np.array([1.0, 1.0, 0])
            on_event(TreeExtended(index % 2, 0, (index + 1) // 2, placement, q, index))
        self.started.set()
        cancel.wait(WAIT)
        stats = self.real.PlanStats(nodes=self.edges + 2)
        return self.real.PlanResult(False, "cancelled", "cancelled", None, (), stats)


def test_a_drag_while_planning_cancels_the_plan_and_the_trees_are_drawn_live(
    fresh, default_scenario, monkeypatch
):
    panel = fresh.planner_panel
    blocking = _BlockingPlanner(panel.planner, edges=2000)
    monkeypatch.setattr(panel, "planner", blocking)
    plan = panel.plan()
    assert blocking.started.wait(WAIT)
    assert fresh.planner_panel.plan_button.disabled and not panel.cancel_button.disabled
    panel.tick(1e9)  # what the redraw loop does at its next tick
    assert panel.trees.edges_drawn == [1000, 1000]
    drag = fresh.scene_panel.move_cube("start", on_table(default_scenario, 0.34, -0.3))
    outcome = plan.wait(WAIT)
    assert outcome.state == "cancelled" and outcome.result.reason == "cancelled"
    assert drag.wait(WAIT).state == "done"
    assert fresh.wait_idle(WAIT)
    assert not panel.plan_button.disabled and panel.cancel_button.disabled


def test_the_tree_buffer_grows_past_its_capacity_and_reports_changes():
    buffer = TreeBuffer()
    buffer.add(0, -1, 0, np.zeros(3))
    for node in range(1, 5000):
        buffer.add(0, node - 1, node, np.array([node, 0.0, 0.0]), iteration=node)
    version, (tree0, tree1) = buffer.changed_since(-1)
    assert tree0.shape == (4999, 2, 3) and tree1.shape == (0, 2, 3)
    np.testing.assert_allclose(tree0[-1], [[4998, 0, 0], [4999, 0, 0]])
    assert buffer.changed_since(version) is None
    assert buffer.iteration == 4999


def test_plan_finds_a_verified_path_and_draws_it(fresh):
    panel = fresh.planner_panel
    job = panel.plan()
    outcome = job.wait(120)
    assert outcome.state == "done", outcome.error
    result = outcome.result
    assert result.ok, result.message
    snapshot = fresh.state.snapshot()
    verdict = panel.planner.verify_path(
        snapshot.scene, result.path, snapshot.scenario.cube_start, snapshot.scenario.cube_goal
    )
    assert verdict.ok, verdict.message
    assert sum(panel.trees.edges_drawn) == sum(len(t) - 1 for t in result.trees if len(t))
    assert panel._trail is not None
    assert "Path found" in panel.stats.content
    assert "path" in fresh.motion_panel.source.options
    fresh.motion_panel.show_time(fresh.motion_panel.timelines["path"].duration)
    np.testing.assert_allclose(fresh.scene_panel.robot.q, result.path.q[-1])
    assert fresh.wait_idle(WAIT)
    assert not fresh.motion_panel.trajectory_button.disabled


def test_planner_options_out_of_range_are_refused_naming_the_option(fresh):
    handle, _ = fresh.planner_panel.option_inputs["goal_bias"]
    handle.value = 1.5
    try:
        assert fresh.planner_panel.plan() is None
        status = fresh.notifier.status.content.replace("\\", "")  # unescape the markdown
        assert "goal_bias: must be at least 0 and at most 1, not 1.5" in status
        assert fresh.run_panel.run_all() is None
        assert "Run all" in fresh.notifier.status.content
    finally:
        handle.value = PlanOptions().goal_bias


def test_placement_wxyz_is_a_unit_yaw_quaternion():
    wxyz = placement_wxyz(Placement((0, 0, 0), np.pi / 2))
    np.testing.assert_allclose(wxyz, [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])


def test_run_all_runs_every_stage_draws_each_result_and_records_the_run(fresh):
    panel = fresh.run_panel
    panel.record_checkbox.value = True
    try:
        job = panel.run_all()
        outcome = job.wait(600)
    finally:
        panel.record_checkbox.value = False
    assert outcome.state == "done", outcome.error
    report = outcome.result
    assert tuple(report.results) == report.stages[: len(report.results)]
    snapshot = fresh.state.snapshot()
    assert snapshot.plan is report.results["plan"]
    assert sum(fresh.planner_panel.trees.edges_drawn) > 0
    if report.ok:
        assert "Run ok" in panel.run_status.content
    else:
        assert report.failed_stage in panel.run_status.content
    if "control" in report.results:
        assert snapshot.control is report.results["control"]
        assert "simulation" in fresh.motion_panel.source.options
    recording = Path(snapshot.recording)
    assert recording.is_file() and recording.suffix == ".rrd"
    assert recording.parent == fresh.recordings_dir
    assert recording.name in panel.recording.content


def test_loading_a_scenario_redraws_its_obstacles_and_checks_its_cubes(fresh):
    panel = fresh.run_panel
    try:
        assert panel.load("two_obstacles").wait(WAIT).state == "done"
        assert fresh.wait_idle(WAIT)
        snapshot = fresh.state.snapshot()
        assert snapshot.scenario.name == "two_obstacles"
        assert snapshot.scene.scenario == snapshot.scenario
        assert len(fresh.scene_panel.obstacle_boxes) == len(snapshot.scenario.obstacles) == 2
        assert snapshot.start is not None and snapshot.goal is not None
        assert snapshot.start.placement == snapshot.scenario.cube_start
    finally:
        assert panel.load("default").wait(WAIT).state == "done"
        assert fresh.wait_idle(WAIT)
    assert len(fresh.scene_panel.obstacle_boxes) == 1
