"""The workbench panels in-process, without a browser: gizmo moves, grasp previews, Undo,
the scenario library's folder rules, the job runner, the worker process (step by step
equals Run all, cancelling, a killed worker), and what the page shows after each.

One app (one viser server on a free port, one worker process) serves the whole module;
each test puts the cubes back where the default scenario has them before it starts.
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import os
import threading
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from page_support import FAR, LONG_PLAN, WAIT, resident_mb, set_plan_options, threads_of

from panels import (
    JobRunner,
    ScenarioAccessError,
    ScenarioLibrary,
    plain_name,
    serve,
)
from panels.plots import ASPECT, TimePlot, with_cursor
from panels.rotations import yaw_of, yaw_wxyz
from panels.scene_panel import COLORS
from panels.stage_worker import AUTOGROUP_NICENESS, NICENESS
from panels.state import UNDO_DEPTH
from panels.tree_view import TreeBuffer, TreeView
from panels.widgets import said_once
from workbench.grasp import verify_grasp
from workbench.planner import CarryOptions
from workbench.scenario import Placement, load_scenario
from workbench.task import resting_placement, verify_task_plan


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
    resting = resting_placement(default_scenario, placement)  # where the task grasps it
    assert verify_grasp(snapshot.scene, q, resting).ok
    assert box_color(fresh, "start") == COLORS["start"]
    assert "grasp ok" in fresh.scene_panel.cube_status["start"].content
    gizmo = fresh.scene_panel.cube_gizmos["start"]
    np.testing.assert_allclose(gizmo.position, placement.xyz)  # a move from code moves it
    assert yaw_of(gizmo.wxyz) == pytest.approx(-0.2)


def test_an_unreachable_start_turns_the_cube_red_and_says_why(fresh, default_scenario):
    good = fresh.state.snapshot().start
    fresh.scene_panel.move_cube("start", on_table(default_scenario, *FAR))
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
        np.testing.assert_allclose(fresh.scene_panel.cube_gizmos["goal"].position[:2], (x, y))


def test_a_goal_grasp_in_collision_names_the_links_and_says_collision_once(fresh, default_scenario):
    # Right next to the wall: the hands are on the hooks, a wrist goes through the wall.
    fresh.scene_panel.move_cube("goal", on_table(default_scenario, 0.43, -0.02))
    assert fresh.wait_idle(WAIT)
    goal = fresh.state.snapshot().goal
    assert goal.reason == "collision", goal.message
    assert "wall" in goal.message
    status = fresh.scene_panel.cube_status["goal"].content
    assert "wall" in status and status.count("collision") == 1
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


def test_a_drag_is_one_undo_step_and_undo_puts_the_cube_and_its_gizmo_back(fresh, default_scenario):
    panel = fresh.scene_panel
    before = fresh.state.snapshot()
    depth = len(before.history)
    for i in range(1, 6):  # one drag: updates, then the release
        panel.move_cube("goal", on_table(default_scenario, 0.4, 0.11 + 0.01 * i), final=False)
    panel.move_cube("goal", on_table(default_scenario, 0.4, 0.17, 0.3), final=True)
    assert fresh.wait_idle(WAIT)
    moved = fresh.state.snapshot()
    assert moved.scenario.cube_goal.yaw == pytest.approx(0.3)
    assert len(moved.history) == min(depth + 1, UNDO_DEPTH)
    assert not panel.undo_button.disabled
    fresh.edits.undo().wait(WAIT)
    assert fresh.wait_idle(WAIT)
    undone = fresh.state.snapshot()
    assert undone.scenario.cube_goal == before.scenario.cube_goal
    gizmo = panel.cube_gizmos["goal"]
    np.testing.assert_allclose(gizmo.position, before.scenario.cube_goal.xyz)
    assert yaw_of(gizmo.wxyz) == pytest.approx(before.scenario.cube_goal.yaw, abs=1e-9)
    assert undone.goal.placement == before.scenario.cube_goal and undone.goal.ok


def test_undo_keeps_the_last_twenty_edits(fresh, default_scenario):
    panel = fresh.scene_panel
    for i in range(UNDO_DEPTH + 5):
        panel.move_cube("goal", on_table(default_scenario, 0.4, 0.12 + 0.002 * (i % 2)))
        assert fresh.wait_idle(WAIT)
    assert len(fresh.state.snapshot().history) == UNDO_DEPTH


def test_obstacle_gizmos_are_locked_unless_editing_obstacles_and_then_the_cubes_are(fresh):
    panel = fresh.scene_panel

    def locked(gizmo):
        return gizmo.disable_axes and gizmo.disable_sliders and gizmo.disable_rotations

    assert all(locked(g) for g in panel.obstacle_gizmos)
    assert not any(locked(g) for g in panel.cube_gizmos.values())
    panel.edit_obstacles.value = True
    fresh.renderer.invalidate()
    assert fresh.wait_idle(WAIT)
    assert fresh.renderer.wait_rendered(WAIT)
    fresh.renderer.invalidate()
    fresh.state.update(obstacle_problem="")  # a new version: the next frame draws it
    assert fresh.wait_idle(WAIT)
    assert not any(locked(g) for g in panel.obstacle_gizmos)
    assert all(locked(g) for g in panel.cube_gizmos.values())


def test_moving_the_obstacle_rebuilds_the_scene_or_says_why_it_cannot(fresh, default_scenario):
    panel = fresh.scene_panel
    wall = default_scenario.obstacles[0]
    old_scene = fresh.state.snapshot().scene
    onto_start = Placement((0.33, -0.3, wall.placement.xyz[2]), 0.0)
    fresh.edits.move_obstacle(0, onto_start)
    assert fresh.wait_idle(WAIT)
    assert fresh.state.snapshot().scene is old_scene
    assert tuple(int(c) for c in panel.obstacle_boxes[0].color) == COLORS["invalid"]
    assert "overlaps obstacle" in panel.obstacle_status.content
    moved = dataclasses.replace(wall.placement, xyz=(0.45, 0.4, wall.placement.xyz[2]))
    fresh.edits.move_obstacle(0, moved)
    assert fresh.wait_idle(WAIT)
    snapshot = fresh.state.snapshot()
    assert snapshot.scene is not old_scene
    assert snapshot.scene.scenario.obstacles[0].placement == moved
    assert snapshot.start.ok and snapshot.goal.ok
    assert panel.obstacle_status.content == ""
    np.testing.assert_allclose(panel.obstacle_gizmos[0].position, moved.xyz)
    fresh.edits.undo().wait(WAIT)
    assert fresh.wait_idle(WAIT)
    assert fresh.state.snapshot().scenario.obstacles == default_scenario.obstacles
    np.testing.assert_allclose(panel.obstacle_gizmos[0].position, wall.placement.xyz)


def test_an_obstacle_dropped_where_it_is_refused_stays_there_and_nothing_runs(
    fresh, default_scenario
):
    panel = fresh.scene_panel
    wall = default_scenario.obstacles[0]
    onto_start = Placement((0.33, -0.3, wall.placement.xyz[2]), 0.0)
    fresh.edits.move_obstacle(0, onto_start)
    assert fresh.wait_idle(WAIT)
    snapshot = fresh.state.snapshot()
    assert snapshot.scenario.obstacles == default_scenario.obstacles  # never used
    assert snapshot.refused
    np.testing.assert_allclose(panel.obstacle_gizmos[0].position, onto_start.xyz)
    assert fresh.planner_panel.plan() is None and fresh.run_panel.run_all() is None
    assert fresh.planner_panel.plan_button.disabled and fresh.run_panel.save_button.disabled
    fresh.edits.move_obstacle(0, wall.placement)  # back where it was: a valid drop
    assert fresh.wait_idle(WAIT)
    assert not fresh.state.snapshot().refused and not fresh.planner_panel.plan_button.disabled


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
    assert fresh.wait_idle(WAIT)
    assert not (folder.parent / "escaped.toml").exists()
    assert "refused" in fresh.run_panel.library_status.content
    assert "refused" in fresh.notifier.status.content
    assert fresh.run_panel.load("../../etc/passwd") is None
    path = fresh.run_panel.save("from_the_page")
    assert path == folder / "from_the_page.toml"
    assert load_scenario(path).cube_start == fresh.state.snapshot().scenario.cube_start
    assert fresh.wait_idle(WAIT)
    assert fresh.renderer.wait_rendered(WAIT)
    fresh.state.update(obstacle_problem="")  # one more frame: the list is re-read at a tick
    assert fresh.wait_idle(WAIT)
    assert "from_the_page" in fresh.run_panel.scenario_dropdown.options
    assert "default" in fresh.run_panel.scenario_dropdown.options  # assets/scenarios too
    job = fresh.run_panel.load("from_the_page")
    assert job.wait(WAIT).state == "done"
    assert fresh.wait_idle(WAIT)
    assert fresh.state.snapshot().scenario.name == "from_the_page"
    path.unlink()  # deleted from outside: the list forgets it at its next re-read
    fresh.run_panel._listed_at = -1e9
    fresh.state.update(obstacle_problem="")
    assert fresh.wait_idle(WAIT)
    assert "from_the_page" not in fresh.run_panel.scenario_dropdown.options
    assert fresh.run_panel.load("default").wait(WAIT).state == "done"
    assert fresh.wait_idle(WAIT)


def test_loading_a_scenario_sets_every_gizmo_from_it(fresh):
    """Load a scenario whose cubes are turned, then the default: no gizmo keeps a turn."""
    panel = fresh.run_panel
    try:
        assert panel.load("tall_obstacle").wait(WAIT).state == "done"
        assert fresh.wait_idle(WAIT)
        tall = fresh.state.snapshot().scenario
        assert yaw_of(fresh.scene_panel.cube_gizmos["start"].wxyz) == pytest.approx(
            tall.cube_start.yaw
        )
    finally:
        assert panel.load("default").wait(WAIT).state == "done"
        assert fresh.wait_idle(WAIT)
    default = fresh.state.snapshot().scenario
    for which in ("start", "goal"):
        gizmo = fresh.scene_panel.cube_gizmos[which]
        placement = getattr(default, f"cube_{which}")
        np.testing.assert_allclose(gizmo.position, placement.xyz)
        assert yaw_of(gizmo.wxyz) == pytest.approx(placement.yaw, abs=1e-9)
    assert fresh.state.snapshot().history == ()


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


def test_a_stage_without_its_inputs_is_refused_with_a_notice(fresh):
    assert fresh.motion_panel.trajectory() is None  # no plan yet
    assert fresh.wait_idle(WAIT)
    assert "plan a path first" in fresh.notifier.status.content


# ---------------------------------------------------------------------------- the worker


def test_plan_finds_a_verified_path_in_the_worker_and_draws_it(fresh):
    server_pid = os.getpid()
    ended = fresh.planner_panel.plan().wait(WAIT)
    assert ended.state == "done" and ended.stages == ("grasp", "plan"), ended
    assert fresh.wait_idle(WAIT)
    assert fresh.runner.worker.pid != server_pid
    snapshot = fresh.state.snapshot()
    result = snapshot.plan
    assert result.ok, result.message
    verdict = verify_task_plan(
        snapshot.scene, result, snapshot.scenario.cube_start, snapshot.scenario.cube_goal
    )
    assert verdict.ok, verdict.message
    panel = fresh.planner_panel
    trees = result.carry.trees
    assert sum(panel.trees.edges_drawn) == sum(len(t) - 1 for t in trees if len(t))
    # The trail: boxes on the carry's cube path, from its start to its end.
    carried = result.phase("carry").path.cube_positions
    drawn = np.asarray(panel.trail.batched_positions)
    np.testing.assert_allclose(drawn[[0, -1]], carried[[0, -1]], atol=1e-6)
    assert np.abs(drawn[:, None] - carried[None]).max(axis=2).min(axis=1).max() < 1e-6
    # The hands' paths of every phase around the carry are drawn too.
    phases = [p.name for p in result.phases if p.name != "carry"]
    assert [h.name for h in panel.hand_paths] == [f"/plan/hands/{name}" for name in phases]
    assert "Task planned" in panel.stats.content
    assert "Task planned" in fresh.notifier.status.content
    assert "path" in fresh.motion_panel.source.options
    motion = fresh.motion_panel
    motion.time_slider.value = motion.timelines["path"].duration
    fresh.renderer.invalidate()
    fresh.state.update(obstacle_problem="")
    assert fresh.wait_idle(WAIT)
    np.testing.assert_allclose(fresh.scene_panel.robot.q, result.path.q[-1])
    assert not motion.trajectory_button.disabled


def test_clearing_the_results_leaves_nothing_of_them_on_the_page(fresh):
    assert fresh.planner_panel.plan().wait(WAIT).state == "done"
    assert fresh.motion_panel.trajectory().wait(WAIT).state == "done"
    assert fresh.wait_idle(WAIT)
    motion = fresh.motion_panel
    motion.time_slider.value = motion.timelines["trajectory"].duration / 2
    fresh.renderer.invalidate()
    fresh.state.update(obstacle_problem="")
    assert fresh.wait_idle(WAIT)
    assert motion.cube.visible and "Trajectory built" in fresh.notifier.status.content
    fresh.clear_results()
    assert fresh.wait_idle(WAIT)
    snapshot = fresh.state.snapshot()
    assert fresh.notifier.status.content == "Ready."
    assert fresh.planner_panel.stats.content == "" and motion.verdict.content == ""
    assert fresh.planner_panel.trail is None and sum(fresh.planner_panel.trees.edges_drawn) == 0
    assert not motion.cube.visible and motion.time_slider.disabled
    np.testing.assert_allclose(fresh.scene_panel.robot.q, snapshot.start.q)
    assert motion.trajectory_button.disabled and motion.simulate_button.disabled


def test_the_planner_panel_plans_with_the_options_it_shows(fresh):
    """Its angles are shown in degrees, rounded to 6 places; untouched, they are the very
    radians of the options, as from the command line (the round trip through 34.377468
    degrees made the yaw margin 0.600000005 rad, and the default task another plan: a
    13.39 s trajectory against 13.77); an angle typed in is its degrees converted."""
    panel = fresh.planner_panel
    assert panel.options().carry == CarryOptions()
    panel.option_inputs["margin_yaw"][0].value = 30.0  # as a user types it
    assert panel.options().carry.margin_yaw == math.radians(30.0)
    panel.set_option("margin_yaw", CarryOptions().margin_yaw)
    assert panel.options().carry == CarryOptions()


def test_step_by_step_equals_run_all(fresh):
    """Plan, Build trajectory and Simulate with a seed give what Run all gives with it."""
    fresh.state.update(seed=3)
    steps = {}
    for start in (fresh.planner_panel.plan, fresh.motion_panel.trajectory):
        ended = start().wait(WAIT)
        assert ended.state == "done" and ended.failed_stage is None, ended
        assert fresh.wait_idle(WAIT)
    assert fresh.state.snapshot().trajectory.ok
    ended = fresh.motion_panel.simulate().wait(600)
    assert ended.stages == ("control",), ended  # the paused run went on: nothing replanned
    assert fresh.wait_idle(WAIT)
    snapshot = fresh.state.snapshot()
    steps = {"plan": snapshot.plan, "trajectory": snapshot.trajectory, "control": snapshot.control}
    ended = fresh.run_panel.run_all().wait(600)
    assert ended.stages == ("grasp", "plan", "trajectory", "control"), ended
    assert fresh.wait_idle(WAIT)
    snapshot = fresh.state.snapshot()
    np.testing.assert_array_equal(snapshot.plan.path.q, steps["plan"].path.q)
    t = np.linspace(0.0, steps["trajectory"].duration_s, 50)
    np.testing.assert_array_equal(
        snapshot.trajectory.trajectory.evaluate(t)[0], steps["trajectory"].trajectory.evaluate(t)[0]
    )
    np.testing.assert_array_equal(snapshot.control.steps.q, steps["control"].steps.q)
    assert snapshot.control.ok == steps["control"].ok
    assert snapshot.inputs.seed == 3
    fresh.state.update(seed=0)


def test_an_unreachable_goal_has_one_reason_in_the_scene_the_planner_and_run_all(
    fresh, default_scenario
):
    fresh.scene_panel.move_cube("goal", on_table(default_scenario, 0.85, 0.11))
    assert fresh.wait_idle(WAIT)
    reason = fresh.state.snapshot().goal.reason
    assert reason in ("unreachable", "joint_limits", "not_converged")
    assert reason in fresh.scene_panel.cube_status["goal"].content
    ended = fresh.planner_panel.plan().wait(WAIT)
    assert (ended.failed_stage, ended.reason) == ("grasp", reason)
    assert ended.message.startswith("no grasp at the goal: ")
    assert fresh.wait_idle(WAIT)
    stats = fresh.planner_panel.stats.content
    assert reason in stats and "goal" in stats and "invalid" not in stats
    ended = fresh.run_panel.run_all().wait(WAIT)
    assert (ended.failed_stage, ended.reason) == ("grasp", reason)
    assert fresh.wait_idle(WAIT)
    status = fresh.run_panel.run_status.content
    assert "Run stopped at the grasp stage" in status and reason in status
    assert "Task planned" not in fresh.notifier.status.content
    assert fresh.state.snapshot().goal.reason == reason  # the grasp stage said the same


def test_a_drag_while_planning_cancels_the_plan_and_the_trees_are_drawn_live(
    fresh, default_scenario
):
    set_plan_options(fresh, LONG_PLAN)
    try:
        panel = fresh.planner_panel
        ticket = panel.plan()
        assert panel.buffer.wait_for_nodes(200, WAIT), "the tree does not grow"
        assert fresh.renderer.wait_rendered(WAIT)
        assert panel.plan_button.disabled and not panel.cancel_button.disabled
        assert fresh.runner.running == "plan"
        drag = fresh.scene_panel.move_cube("start", on_table(default_scenario, 0.34, -0.3))
        ended = ticket.wait(WAIT)
        assert ended.state == "cancelled" and ended.reason == "cancelled"
        assert drag.wait(WAIT).state == "done"
        assert fresh.wait_idle(WAIT)
        assert not panel.plan_button.disabled and panel.cancel_button.disabled
        assert fresh.state.snapshot().plan is None  # the stale plan is not shown
        assert sum(panel.trees.edges_drawn) == 0
    finally:
        set_plan_options(fresh, {})


def release(app, which: str, placement: Placement) -> None:
    """Release a cube's gizmo at `placement`, through the gizmo's own callback."""
    gizmo = app.scene_panel.cube_gizmos[which]
    gizmo.position, gizmo.wxyz = placement.xyz, yaw_wxyz(placement.yaw)
    callback = app.scene_panel._cube_callback(which)
    asyncio.run(callback(SimpleNamespace(phase="end", target=gizmo)))


def test_a_cube_released_mid_plan_cancels_it_replans_and_the_robot_plays_the_delivery(
    fresh, default_scenario
):
    """Replan on drop: the running plan is cancelled, Run all runs on the dropped goal
    (the trees grow live), the status line gives each stage's time, and once delivered
    the robot plays the simulation without another click."""
    from workbench.pipeline import STAGES

    fresh.run_panel.replan_checkbox.value = True
    set_plan_options(fresh, LONG_PLAN)
    ticket = fresh.planner_panel.plan()
    set_plan_options(fresh, {})  # the replan runs with the default options
    assert fresh.planner_panel.buffer.wait_for_nodes(50, WAIT), "the long plan does not grow"
    goal = on_table(default_scenario, 0.42, 0.14, 0.1)
    release(fresh, "goal", goal)
    assert ticket.wait(WAIT).state == "cancelled"
    running = fresh.state.wait_for(lambda s: s.busy == "run" and s.stage == "plan", WAIT)
    assert running is not None
    dropped = running.inputs.scenario.cube_goal
    assert dropped.xyz == pytest.approx(goal.xyz) and dropped.yaw == pytest.approx(goal.yaw)
    assert fresh.planner_panel.buffer.wait_for_nodes(20, WAIT), "no live trees"
    ended = fresh.state.wait_for(lambda s: s.busy is None and s.run is not None, WAIT)
    assert ended is not None and ended.run.failed_stage is None, ended and ended.run
    assert ended.control.ok, ended.control.message
    assert [name for name, _ in ended.stage_times] == list(STAGES)
    assert fresh.renderer.wait_rendered(WAIT)
    motion = fresh.motion_panel
    assert motion.source.value == "simulation"
    assert motion._playing and motion.play_button.label == "Pause", "the robot does not play"
    status = fresh.run_panel.run_status.content
    for name, seconds in ended.stage_times:
        assert f"{name} {seconds:.2f} s" in status, status
    motion.toggle_play()  # pause: the next tests start still
    assert fresh.wait_idle(WAIT)


def test_a_release_where_the_cube_is_red_or_with_replan_off_starts_nothing(fresh, default_scenario):
    """A refused placement (in the wall), an unreachable one (far) and, with the toggle
    off, a good one: none starts a job (the rule of issue 25: a refused placement is never
    used, and the last valid one is not used in its place)."""
    wall = default_scenario.obstacles[0].placement
    fresh.run_panel.replan_checkbox.value = True
    for placement in (
        on_table(default_scenario, wall.xyz[0], wall.xyz[1] - 0.03),
        on_table(default_scenario, *FAR),
    ):
        release(fresh, "goal", placement)
        assert fresh.wait_idle(WAIT)
        snapshot = fresh.state.snapshot()
        assert not snapshot.goal.ok
        assert snapshot.inputs is None and snapshot.run is None and snapshot.busy is None
    fresh.run_panel.replan_checkbox.value = False
    release(fresh, "goal", on_table(default_scenario, 0.42, 0.14))
    assert fresh.wait_idle(WAIT)
    snapshot = fresh.state.snapshot()
    assert snapshot.goal.ok and snapshot.inputs is None and snapshot.run is None


def test_plan_and_run_all_are_off_from_a_load_until_its_scene_is_built(fresh):
    """The load waits behind another job of the preview thread: the page is busy from the
    click on, so Plan and Run all are off (and refused from code), not only once the
    load's own job starts building the scene."""
    block = threading.Event()
    fresh.jobs.submit("hold", lambda cancel: block.wait(WAIT))
    try:
        job = fresh.run_panel.load("two_obstacles")
        assert fresh.renderer.wait_rendered(WAIT)
        assert fresh.planner_panel.plan_button.disabled and fresh.run_panel.run_button.disabled
        assert fresh.planner_panel.plan() is None and fresh.run_panel.run_all() is None
        assert "being rebuilt" in fresh.state.snapshot().notice.body
    finally:
        block.set()
    assert job.wait(WAIT).state == "done"
    assert fresh.wait_idle(WAIT)
    snapshot = fresh.state.snapshot()
    assert snapshot.scenario.name == "two_obstacles" and snapshot.busy is None
    assert not fresh.planner_panel.plan_button.disabled
    assert fresh.run_panel.load("default").wait(WAIT).state == "done"
    assert fresh.wait_idle(WAIT)


def test_cancel_keeps_the_trees_grown_so_far_and_says_cancelled(fresh):
    set_plan_options(fresh, LONG_PLAN)
    try:
        ticket = fresh.planner_panel.plan()
        assert fresh.planner_panel.buffer.wait_for_nodes(100, WAIT)
        fresh.runner.cancel()
        assert ticket.wait(WAIT).state == "cancelled"
        assert fresh.wait_idle(WAIT)
        plan = fresh.state.snapshot().plan
        assert plan.reason == "cancelled" and plan.carry.stats.nodes >= 100
        assert "cancelled" in fresh.planner_panel.stats.content
    finally:
        set_plan_options(fresh, {})


def test_a_killed_worker_is_a_notice_and_the_next_plan_works(fresh):
    set_plan_options(fresh, LONG_PLAN)
    worker = fresh.runner.worker
    try:
        killed = worker.pid
        ticket = fresh.planner_panel.plan()
        assert fresh.planner_panel.buffer.wait_for_nodes(50, WAIT)
        worker.kill()
        ended = ticket.wait(WAIT)
        assert ended.state == "failed" and ended.reason == "worker_lost", ended
        assert "SIGKILL" in ended.message
        assert fresh.wait_idle(WAIT)
        assert "SIGKILL" in fresh.notifier.status.content
        assert worker.pid not in (None, killed)
    finally:
        set_plan_options(fresh, {})
    ended = fresh.planner_panel.plan().wait(WAIT)
    assert ended.state == "done" and ended.failed_stage is None, ended
    assert fresh.wait_idle(WAIT)
    assert fresh.state.snapshot().plan.ok


def test_recorded_runs_leave_the_servers_threads_flat_and_the_file_named(fresh, default_scenario):
    """Run all with recording, stopped at the grasp (a far goal) so that it is quick."""
    fresh.scene_panel.move_cube("goal", on_table(default_scenario, *FAR))
    assert fresh.wait_idle(WAIT)
    fresh.run_panel.record_checkbox.value = True
    counts, workers = [], []
    for _ in range(4):
        ended = fresh.run_panel.run_all().wait(WAIT)
        assert ended.failed_stage == "grasp" and ended.recording is not None, ended
        assert fresh.wait_idle(WAIT)
        counts.append(threads_of(os.getpid()))
        workers.append(fresh.runner.worker.pid)
    recording = Path(fresh.state.snapshot().recording)
    assert recording.is_file() and recording.parent == fresh.recordings_dir
    assert recording.name in fresh.run_panel.recording.content
    assert counts[-1] <= counts[0], counts
    assert len(set(workers)) == len(workers)  # a worker that recorded is replaced
    assert threads_of(workers[-1]) < 40


def test_a_second_server_on_a_taken_port_says_so(app, default_scenario, assets_dir):
    said = []
    stop = threading.Event()
    stop.set()  # serve, say where, and stop at once
    serve(
        default_scenario.source,
        assets_dir,
        port=app.port,
        stop=stop,
        console=SimpleNamespace(print=said.append),
    )
    assert said[0].startswith(f"port {app.port} is taken"), said
    assert "Nextage workbench at http://127.0.0.1:" in said[1]
    assert f":{app.port} " not in said[1]


# ---------------------------------------------------------------------------- pieces


def test_the_tree_buffer_grows_past_its_capacity_and_reports_changes():
    buffer = TreeBuffer()
    buffer.add(0, -1, 0, np.zeros(3))
    for node in range(1, 5000):
        buffer.add(0, node - 1, node, np.array([node, 0.0, 0.0]), iteration=node)
    version, _, (tree0, tree1) = buffer.changed_since(-1)
    assert tree0.shape == (4999, 2, 3) and tree1.shape == (0, 2, 3)
    np.testing.assert_allclose(tree0[-1], [[4998, 0, 0], [4999, 0, 0]])
    assert buffer.changed_since(version) is None
    assert buffer.iteration == 4999


def test_a_redraw_sends_the_chunks_that_grew_not_the_whole_tree(app):
    buffer = TreeBuffer()
    view = TreeView(app.server, buffer, name="/test/trees")
    buffer.add(0, -1, 0, np.zeros(3))
    for node in range(1, 5001):
        buffer.add(0, node - 1, node, np.array([node, 0.0, 0.0]))
    assert view.redraw() and view.edges_sent == 5000 and view.edges_drawn == [5000, 0]
    for node in range(5001, 5011):
        buffer.add(0, node - 1, node, np.array([node, 0.0, 0.0]))
    assert view.redraw() and view.edges_sent == 5000 + 10  # only the new, sixth chunk
    assert not view.redraw()
    buffer.set_segments([np.zeros((1500, 2, 3)), np.zeros((0, 2, 3))])  # a new generation
    assert view.redraw() and view.edges_sent == 5010 + 1500
    assert [chunk.visible for chunk in view.chunks[0]] == [True, True] + [False] * 4


def test_placement_wxyz_is_a_unit_yaw_quaternion():
    wxyz = yaw_wxyz(Placement((0, 0, 0), np.pi / 2).yaw)
    np.testing.assert_allclose(wxyz, [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    assert yaw_of(wxyz) == pytest.approx(np.pi / 2)


def test_a_word_is_said_once():
    assert said_once("collision", "collision: a-b") == "a-b"
    assert said_once("Delivered", "delivered: 0.4 cm") == "0.4 cm"
    assert said_once("collision", "no grasp at the goal: a-b") == "no grasp at the goal: a-b"


def test_the_plot_cursor_is_a_vertical_line_at_the_time_asked():
    t = np.linspace(0.0, 2.0, 5)
    x, y, line = with_cursor(t, [t * 10], 0.75)
    assert list(x) == [0.0, 0.5, 0.75, 0.75, 1.0, 1.5, 2.0]
    np.testing.assert_allclose(y[2:4], 7.5)
    assert np.isnan(line[[0, 1, 4, 5, 6]]).all() and list(line[2:4]) == [0.0, 21.0]


def test_a_plot_is_laid_out_again_only_while_it_shows_a_run():
    """`lay_out` changes the chart's height by a hair, back and forth (the page lays it out
    anew), and sends nothing while no run is shown."""
    handle = SimpleNamespace()

    def add_uplot(data, series, **props):
        vars(handle).update(props, data=data)
        return handle

    plot = TimePlot(SimpleNamespace(add_uplot=add_uplot), "Tracking", "mrad", ["error"])
    plot.lay_out()
    assert handle.aspect == ASPECT
    plot.show(np.linspace(0.0, 2.0, 5), np.ones(5))
    aspects = []
    for _ in range(2):
        plot.lay_out()
        aspects.append(handle.aspect)
    assert aspects[0] != ASPECT and aspects[1] == ASPECT
    assert aspects[0] == pytest.approx(ASPECT, rel=1e-6)
    plot.hide()
    plot.lay_out()
    assert handle.aspect == ASPECT and not handle.visible


@pytest.mark.skipif(not Path("/proc/self/autogroup").exists(), reason="no Linux autogroups")
def test_the_worker_yields_the_cpu_to_the_server_and_a_browser(fresh):
    """Niced, and in a scheduling group of its own at the lowest weight: with autogroups,
    nice alone does not rank the worker below a browser started from another session."""
    ended = fresh.planner_panel.plan().wait(WAIT)  # the worker has started and answered
    assert ended.state == "done", ended
    pid = fresh.runner.worker.pid
    assert os.getpriority(os.PRIO_PROCESS, pid) >= NICENESS
    assert os.getsid(pid) == pid != os.getsid(0)
    assert Path(f"/proc/{pid}/autogroup").read_text().split()[-1] == str(AUTOGROUP_NICENESS)


def test_a_scenario_with_another_robot_and_box_redraws_them(
    fresh, robots_extra, baxter_scenario, default_scenario
):
    """Loading Baxter's scenario into the Nextage's page: the cubes take its box's size
    and hooks, the robot views its profile (they used to keep the Nextage's 10 cm cube)."""
    panel = fresh.scene_panel
    try:
        fresh.edits.apply_scenario(baxter_scenario)
        assert fresh.wait_idle(WAIT)
        scene = fresh.state.snapshot().scene
        for box in panel.cube_boxes.values():
            assert tuple(box.dimensions) == baxter_scenario.cube.size
        offsets = scene.hook_offsets * 2
        for frame, offset in zip(panel.hook_frames, offsets):
            assert np.allclose(frame.position, offset.translation)
        assert scene.robot.name == "baxter" and panel.robot.model is scene.model
    finally:
        fresh.edits.apply_scenario(default_scenario)
        assert fresh.wait_idle(WAIT)


def test_loading_baxter_and_the_default_in_turn_gives_the_old_robots_memory_back(
    fresh, robots_extra
):
    """Ten loads, Baxter and the default in turn: after each default the server is near
    where it was before the first Baxter (before, +129, +227, +227, +267 MB: the dropped
    robots' freed pages stayed with the allocator)."""
    from panels.memory import release_freed_memory

    release_freed_memory()
    before = resident_mb(os.getpid())
    grown = []
    for name in ("baxter", "default") * 5:
        assert fresh.run_panel.load(name).wait(WAIT).state == "done"
        assert fresh.wait_idle(WAIT)
        if name == "default":
            grown.append(resident_mb(os.getpid()) - before)
    assert np.median(grown) < 80, (
        f"resident memory (MB) after each default, over {before:.0f}: {grown}"
    )
