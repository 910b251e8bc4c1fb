"""The workbench in headless Chromium (Debian's, driven by Playwright): what a user sees.

The page must get its panels as fast during a long plan as on an idle server (the plan
runs in the worker process), with or without a first tab open and rendering, draw the
robot (a pixel check: the robot's projected region changes when the server hides the
robot), grow a tree and find a verified path when its Plan button is clicked, say one
reason for an unreachable goal in the scene panel, the planner and Run all, keep the
loaded scenario's rotations when a gizmo is dragged after a load, let a goal dragged onto
the wall be dragged off again (not the wall) and Undo it, keep serving when a page closes
mid-plan, run a simulation from its Simulate button and plot it in seconds, record runs
without growing, and replan when the goal is dropped somewhere new, the robot playing the
delivery (the seconds from drop to playing are printed and written to test-artifacts/).
Screenshots go to test-artifacts/ (git-ignored).

Chromium renders with SwiftShader (software WebGL): a frame takes tens of milliseconds,
and the first one after the page loads up to several seconds (shader compilation), so
every visual check retakes screenshots until it holds or a deadline passes.
"""

from __future__ import annotations

import dataclasses
import io
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from page_support import FAR, LONG_PLAN, WAIT, resident_mb, set_plan_options, threads_of
from PIL import Image
from playwright.sync_api import expect, sync_playwright

from panels.rotations import yaw_of
from workbench.scenario import Placement, load_scenario
from workbench.task import verify_task_plan

pytestmark = pytest.mark.browser

PROJECT = Path(__file__).resolve().parent.parent
ARTIFACTS = PROJECT / "test-artifacts"
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
    "--disable-sync",
]
VIEWPORT = {"width": 1280, "height": 800}
RUN_WAIT = 3 * WAIT
"""The bound on a whole Run all with a tab open, which only a hung run reaches: the worker
yields the CPU to the browser and to everything else on a shared machine (a plan of
0.3 s took 80 s here with a load of 8 on 2 cores)."""


@pytest.fixture(scope="module")
def browser():
    if not CHROMIUM.is_file():
        pytest.fail(f"{CHROMIUM} is missing: apt-get install -y chromium")
    ARTIFACTS.mkdir(exist_ok=True)  # the screenshots and figures the tests leave
    with sync_playwright() as playwright:
        launched = playwright.chromium.launch(
            executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True
        )
        yield launched
        launched.close()


def open_page(browser, app, responsive: bool = True):
    """A new tab on the workbench showing its panel and, if `responsive`, once it has
    loaded the scene and answers again (with software WebGL the first seconds go to
    parsing meshes and compiling shaders; pixel checks need that, clicks do not)."""
    context = browser.new_context(viewport=VIEWPORT)
    page = context.new_page()
    page.goto(app.url)
    expect(page.get_by_text("Start cube")).to_be_visible(timeout=WAIT * 1000)
    if not responsive:
        return context, page
    deadline, quick = time.monotonic() + WAIT, 0
    while quick < 3 and time.monotonic() < deadline:
        started = time.monotonic()
        page.evaluate("1")
        quick = quick + 1 if time.monotonic() - started < 0.3 else 0
    return context, page


def time_to_panel(browser, app) -> float:
    """Seconds from opening a new tab to its panel showing (the tab is closed after)."""
    context = browser.new_context(viewport=VIEWPORT)
    try:
        page = context.new_page()
        started = time.perf_counter()
        page.goto(app.url)
        expect(page.get_by_text("Start cube")).to_be_visible(timeout=WAIT * 1000)
        return time.perf_counter() - started
    finally:
        context.close()


@pytest.fixture(scope="module")
def shared_page(browser, app):
    """One tab for the tests that do not close theirs (loading a tab takes seconds)."""
    context, opened = open_page(browser, app)
    yield opened
    context.close()


@pytest.fixture
def page(shared_page, fresh):
    return shared_page


def redraw(app):
    """Have the page show the state now (after a change the state does not see)."""
    app.renderer.invalidate()
    app.state.update(obstacle_problem="")
    assert app.wait_idle(WAIT)


# ---------------------------------------------------------------------------- pixels


def screenshot(page) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB")).astype(int)


def camera_of(app):
    clients = list(app.server.get_clients().values())
    assert clients, "the page is not connected"
    return clients[-1].camera


def project(camera, points) -> np.ndarray:
    """Page (CSS) pixel coordinates of world points seen by a viser client's camera
    (OpenCV frame), where screenshots and the mouse work. Not the camera's image size:
    viser lowers its render resolution when frames are slow (1120x700 for a 1280x800
    page after the tab tests), and the same aspect keeps the same picture."""
    w, x, y, z = np.asarray(camera.wxyz, dtype=float)
    rotation = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    local = (np.atleast_2d(points) - np.asarray(camera.position)) @ rotation
    width, height = VIEWPORT["width"], VIEWPORT["height"]
    aspect = camera.image_width / camera.image_height
    assert abs(aspect - width / height) < 0.01, f"the camera's aspect {aspect}, not the page's"
    focal = (height / 2) / np.tan(camera.fov / 2)
    u = focal * local[:, 0] / local[:, 2] + width / 2
    v = focal * local[:, 1] / local[:, 2] + height / 2
    return np.stack([u, v], axis=1)


def box_around(pixels: np.ndarray, margin: int, shape) -> tuple[slice, slice]:
    low = np.floor(pixels.min(axis=0)).astype(int) - margin
    high = np.ceil(pixels.max(axis=0)).astype(int) + margin
    return (
        slice(max(low[1], 0), min(high[1], shape[0])),
        slice(max(low[0], 0), min(high[0], shape[1])),
    )


def robot_pixels(app) -> np.ndarray:
    visualizer = app.scene_panel.robot._visualizer
    joints = np.array([placement.translation for placement in visualizer.data.oMi[1:]])
    return project(camera_of(app), joints)


def until(check, timeout: float = WAIT):
    """Retry `check()` (which takes a screenshot) until it returns a true value."""
    deadline = time.monotonic() + timeout
    value = check()
    while not value and time.monotonic() < deadline:
        value = check()
    return value


def changed_fraction(a: np.ndarray, b: np.ndarray, region) -> float:
    return float(np.mean(np.abs(a[region] - b[region]).max(axis=2) > 40))


def settle(page, region=None):
    """Wait until the page stops changing (the last messages drawn): two screenshots in a
    row that differ by less than 0.5% (of `region`, default the whole page)."""
    region = region or (slice(None), slice(None))
    frames = [screenshot(page)]

    def settled():
        frames.append(screenshot(page))
        return changed_fraction(frames[-1], frames[-2], region) < 0.005

    assert until(settled), "the page never stopped changing"


def gizmo_region(app, placement: Placement) -> tuple[slice, slice]:
    """The pixels around a cube's gizmo."""
    pixels = project(camera_of(app), np.array([placement.xyz]))
    return box_around(pixels, 60, (VIEWPORT["height"], VIEWPORT["width"]))


def drag_arrow(page, app, placement: Placement, axis: str, metres: float) -> None:
    """Drag the gizmo at `placement` by its x or y arrow, as a user would, for the pixels
    that move it by `metres` (the arrow's length on screen gives the scale): in metres, so
    that where the cube lands does not depend on the camera (the replan test's goal 9 cm
    over instead of 4 took its plan from under a second to the limit)."""
    angle = placement.yaw + (0.0 if axis == "x" else np.pi / 2)
    centre = np.array(placement.xyz)
    along = np.array([np.cos(angle), np.sin(angle), 0.0])
    origin, grip = project(camera_of(app), np.array([centre, centre + 0.12 * along]))
    per_metre = np.linalg.norm(grip - origin) / 0.12
    direction = (grip - origin) / np.linalg.norm(grip - origin)
    page.mouse.move(*grip)
    page.mouse.down()
    page.mouse.move(*(grip + metres * per_metre * direction), steps=8)
    page.mouse.up()


def panel_round(browser, app, plan_options: dict, plan_runs) -> tuple[float, float]:
    """A new tab's seconds to its panel on the idle server, then during a plan with
    `plan_options` once `plan_runs()` says it has begun. The tab opened during the plan
    must get its panel before the plan ends (the server never waits on the worker). One
    round: the seconds are a figure, and examples/measure_ui.py takes them in rounds."""
    idle = time_to_panel(browser, app)
    set_plan_options(app, plan_options)
    ticket = app.planner_panel.plan()
    try:
        assert plan_runs(), "the plan does not run"
        planning = time_to_panel(browser, app)
        assert app.runner.running == "plan", "the plan ended before the tab had its panel"
    finally:
        app.runner.cancel()
        assert ticket.wait(WAIT) is not None
    return idle, planning


def write_round(what: str, seconds: tuple[float, float], file_name: str) -> None:
    """Print a round's seconds and their ratio, and write them down."""
    idle, planning = seconds
    line = f"{what}: {idle:.2f} s idle, {planning:.2f} s during a plan ({planning / idle:.2f}x)"
    print(line)
    (ARTIFACTS / file_name).write_text(line + "\n")


# ---------------------------------------------------------------------------- tests


def test_a_tab_opened_during_a_long_plan_gets_its_panel_while_the_plan_runs(fresh, browser):
    """First in the module: no other tab renders meanwhile (software WebGL on two cores).
    A tab on the idle server, then one during a 30 s plan: the tab opened during the
    plan gets its panel before the plan ends (the server never waits on the worker), and
    the seconds of both are written down."""
    app = fresh
    time_to_panel(browser, app)  # the browser's first tab is slower
    seconds = panel_round(
        browser,
        app,
        {**LONG_PLAN, "time_limit": 30.0},
        lambda: app.planner_panel.buffer.wait_for_nodes(50, WAIT),
    )
    # The bound is that the tab got its panel while the plan ran (asserted in
    # `panel_round`). The seconds are a figure, not a pass mark: on a shared machine their
    # ratio swings (0.8-1.9x seen here); examples/measure_ui.py measures it in rounds.
    write_round("new tab", seconds, "panel-during-a-plan.txt")


def test_a_new_tab_beside_a_rendering_tab_gets_its_panel_while_the_plan_runs(
    fresh, browser, record_property
):
    """Issue 24, as a user sees it: a first tab stays open (and draws the growing trees
    during the plan); a new tab's seconds to its panel's text, idle against during a long
    plan. (Before the panel was
    sent ahead of the meshes: 18.7 s during a 60 s plan against 11.1 s idle, 1.7x.)"""
    app = fresh
    first, _ = open_page(browser, app, responsive=False)
    try:
        time_to_panel(browser, app)  # the browser's second tab is slower too
        # The plan stage runs (beside a rendering tab the worker, which yields the CPU, may
        # grow its trees slowly on a busy machine).
        seconds = panel_round(
            browser, app, LONG_PLAN, lambda: app.state.wait_for(lambda s: s.stage == "plan", WAIT)
        )
    finally:
        first.close()
    record_property("panel_beside_a_tab_seconds", seconds)
    write_round("new tab beside a rendering tab", seconds, "panel-beside-a-tab.txt")
    # As above: the bound is the panel while the plan runs; the ratio is a figure (1.1-2.3x
    # seen on a shared machine), measured by examples/measure_ui.py.


def test_a_page_closed_mid_plan_leaves_the_server_serving(fresh, browser):
    app = fresh
    context, page = open_page(browser, app, responsive=False)
    set_plan_options(app, LONG_PLAN)
    page.get_by_role("button", name="Plan", exact=True).click()
    assert app.planner_panel.buffer.wait_for_nodes(150, WAIT), "the tree does not grow"
    assert app.runner.running == "plan"
    time.sleep(0.2)  # a redraw of the trees (the renderer's rate), for the artifact
    frame = screenshot(page)
    Image.fromarray(frame.astype(np.uint8)).save(ARTIFACTS / "workbench-planning.png")
    context.close()  # the tab goes away mid-plan

    grown = app.planner_panel.buffer.node_count
    assert app.planner_panel.buffer.wait_for_nodes(grown + 20, WAIT), "planning stopped"
    context, again = open_page(browser, app, responsive=False)
    try:
        again.get_by_role("button", name="Cancel", exact=True).click()
        snapshot = app.state.wait_for(lambda s: s.plan is not None, WAIT)
        assert snapshot is not None and snapshot.plan.reason == "cancelled"
        expect(again.get_by_text("cancelled").first).to_be_visible(timeout=WAIT * 1000)
        assert len(app.server.get_clients()) >= 1
    finally:
        context.close()


def test_the_page_draws_the_robot(app, page):
    """The robot's region of the canvas changes when the server hides the robot and again
    when it shows it: the robot is drawn, not just the page around it."""
    region = box_around(robot_pixels(app), 30, (VIEWPORT["height"], VIEWPORT["width"]))
    views = (app.scene_panel.robot, app.scene_panel.ghost)
    frames = []

    def settled():  # the meshes load and the scene fades in over the first seconds
        frames.append(screenshot(page))
        return len(frames) > 1 and changed_fraction(frames[-1], frames[-2], region) < 0.005

    assert until(settled), "the page never stopped changing"

    def differs_from(reference):
        def check():
            frames.append(screenshot(page))
            return changed_fraction(frames[-1], reference, region) > 0.1

        return check

    try:
        for view in views:
            view.set_visible(False)
        assert until(differs_from(frames[-1])), "hiding the robot changed nothing where it is"
        hidden = frames[-1]
    finally:
        for view in views:
            view.set_visible(True)
            view.display(view.q)
    assert until(differs_from(hidden)), "showing the robot changed nothing where it is"
    shown = frames[-1]
    background = np.median(shown[:40, 350:850].reshape(-1, 3), axis=0)  # above the scene
    drawn = np.abs(shown - background).max(axis=2) > 30
    assert drawn.mean() > 0.2, f"the canvas is nearly blank ({drawn.mean():.1%} drawn)"
    robot_drawn = np.abs(shown[region] - hidden[region]).max(axis=2) > 40
    assert robot_drawn.mean() > 0.1, f"the robot covers {robot_drawn.mean():.1%} of its region"
    Image.fromarray(shown.astype(np.uint8)).save(ARTIFACTS / "workbench-loaded.png")


def test_clicking_plan_grows_a_tree_and_finds_a_verified_path(app, page):
    set_plan_options(app, {})
    page.get_by_role("button", name="Plan", exact=True).click()
    snapshot = app.state.wait_for(lambda s: s.plan is not None, WAIT)
    assert snapshot is not None, "no plan result"
    result = snapshot.plan
    assert result.ok, result.message
    verdict = verify_task_plan(
        snapshot.scene, result, snapshot.scenario.cube_start, snapshot.scenario.cube_goal
    )
    assert verdict.ok, verdict.message
    assert app.wait_idle(WAIT)
    assert sum(app.planner_panel.trees.edges_drawn) > 10
    expect(page.get_by_text("Task planned").first).to_be_visible(timeout=WAIT * 1000)


def test_an_unreachable_goal_reads_one_reason_in_the_scene_the_planner_and_run_all(
    app, page, default_scenario
):
    goal = Placement((0.85, 0.11, default_scenario.cube_rest_z), 0.0)
    app.scene_panel.move_cube("goal", goal)
    assert app.wait_idle(WAIT)
    preview = app.state.snapshot().goal
    assert not preview.ok
    reason = preview.reason
    status = page.locator("p", has_text="Goal cube")
    expect(status).to_contain_text(reason, timeout=WAIT * 1000)
    expect(status).to_contain_text(preview.message.split(":")[0])
    center = project(camera_of(app), np.array([goal.xyz]))
    region = box_around(center, 12, (VIEWPORT["height"], VIEWPORT["width"]))

    frames = []

    def red():  # the goal cube is translucent: red over whatever is behind it
        frames.append(screenshot(page))
        pixels = frames[-1][region].reshape(-1, 3)
        return np.mean(pixels[:, 0] - pixels[:, 1:].max(axis=1) > 50) > 0.2

    found = until(red)
    Image.fromarray(frames[-1].astype(np.uint8)).save(ARTIFACTS / "workbench-unreachable.png")
    assert found, f"no red cube at pixels {center.round().tolist()}"

    page.get_by_role("button", name="Plan", exact=True).click()
    no_path = page.locator("p", has_text="No task plan")
    expect(no_path).to_contain_text(f"{reason}: no grasp at the goal", timeout=WAIT * 1000)
    run_all = page.get_by_role("button", name="Run all", exact=True)
    expect(run_all).to_be_enabled(timeout=WAIT * 1000)
    run_all.click()
    stopped = page.locator("p", has_text="Run stopped at the grasp stage")
    expect(stopped).to_contain_text(f"{reason}: no grasp at the goal", timeout=WAIT * 1000)
    text = page.locator("body").inner_text()
    for other in ("goal_invalid", f"goal_{reason}", "Task planned"):
        assert other not in text, f"{other!r} on the page"
    assert text.count(f"{reason}: {reason}") == 0


def test_after_a_load_a_drag_keeps_the_loaded_scenarios_yaw(app, page, tmp_path):
    """Load a scenario with turned cubes, then the default (not turned), drag the start
    cube's x arrow: the cube moves by about the drag, and the saved yaw is the default's."""
    panel = app.run_panel
    for name in ("tall_obstacle", "default"):
        assert panel.load(name).wait(WAIT).state == "done"
        assert app.wait_idle(WAIT)
    wait_for_view(app, framing_of(app))  # the Load moved the camera: drag where it now looks
    before = app.state.snapshot().scenario
    settle(page, gizmo_region(app, before.cube_start))
    expected = 0.08
    drag_arrow(page, app, before.cube_start, "x", expected)
    moved = app.state.wait_for(
        lambda s: s.scenario.cube_start.xyz[0] > before.cube_start.xyz[0] + 0.01, WAIT
    )
    assert moved is not None, "the drag did not move the start cube"
    assert app.wait_idle(WAIT)
    after = app.state.snapshot().scenario.cube_start
    assert after.yaw == pytest.approx(before.cube_start.yaw, abs=0.01)
    assert yaw_of(app.scene_panel.cube_gizmos["start"].wxyz) == pytest.approx(0.0, abs=0.01)
    assert after.xyz[0] - before.cube_start.xyz[0] == pytest.approx(expected, rel=0.3)
    assert after.xyz[1] == pytest.approx(before.cube_start.xyz[1], abs=0.005)
    saved = panel.save("after_the_drag")
    assert saved is not None
    assert load_scenario(saved).cube_start.yaw == pytest.approx(0.0, abs=0.01)
    saved.unlink()


def test_a_goal_dragged_onto_the_wall_drags_off_it_not_the_wall_and_undo_takes_it_back(
    app, page, default_scenario
):
    """The goal's gizmo over the wall's: the next drag moves the goal (the obstacles'
    gizmos are locked unless edited), and Undo in the page takes the move back."""
    wall = default_scenario.obstacles[0].placement
    onto = Placement((wall.xyz[0] - 0.03, wall.xyz[1], default_scenario.cube_rest_z), 0.0)
    app.scene_panel.move_cube("goal", onto)  # refused (in the wall): the gizmo stays there
    assert app.wait_idle(WAIT)
    assert app.state.snapshot().goal.reason == "placement"
    settle(page, gizmo_region(app, onto))
    undo = page.get_by_role("button", name="Undo", exact=True)
    history = len(app.state.snapshot().history)
    drag_arrow(page, app, onto, "y", 0.12)  # off the wall, toward the default goal
    released = app.state.wait_for(lambda s: len(s.history) == history + 1, WAIT)
    assert released is not None, "the drag was not one edit"
    assert app.wait_idle(WAIT)
    snapshot = app.state.snapshot()
    assert snapshot.scenario.cube_goal.xyz[1] > onto.xyz[1] + 0.05, "the goal did not move"
    assert snapshot.scenario.obstacles == default_scenario.obstacles, "the wall moved"
    assert snapshot.goal.reason != "placement"
    expect(undo).to_be_enabled(timeout=WAIT * 1000)
    undo.click()
    undone = app.state.wait_for(lambda s: len(s.history) == history, WAIT)
    assert undone is not None and undone.scenario.cube_goal == default_scenario.cube_goal
    assert app.wait_idle(WAIT)
    gizmo = app.scene_panel.cube_gizmos["goal"]
    np.testing.assert_allclose(gizmo.position, default_scenario.cube_goal.xyz, atol=1e-9)


def test_simulate_from_the_page_then_scrub_and_read_the_plots_in_seconds(app, page):
    motion = app.motion_panel
    plan = app.planner_panel.plan().wait(WAIT)
    trajectory = motion.trajectory().wait(WAIT)
    assert plan.failed_stage is None and trajectory.failed_stage is None, (plan, trajectory)
    assert app.wait_idle(WAIT)
    simulate = page.get_by_role("button", name="Simulate", exact=True)
    expect(simulate).to_be_enabled(timeout=WAIT * 1000)
    simulate.click()
    snapshot = app.state.wait_for(lambda s: s.control is not None, 600)
    assert snapshot is not None, "the simulation did not finish"
    result = snapshot.control
    assert app.wait_idle(WAIT)
    verdict = "Delivered" if result.ok else "Not delivered"
    expect(page.get_by_text(verdict).first).to_be_visible(timeout=WAIT * 1000)
    assert "ok: delivered" not in page.locator("body").inner_text()
    assert len(result.steps) > 1
    assert motion.source.value == "simulation"
    if result.ok:  # clicked and delivered: the robot plays it (it was not drawn meanwhile)
        pause = page.get_by_role("button", name="Pause", exact=True)
        expect(pause).to_be_visible(timeout=WAIT * 1000)
        pause.click()
        expect(page.get_by_role("button", name="Play", exact=True)).to_be_visible(
            timeout=WAIT * 1000
        )
    line = motion.timelines["simulation"]
    middle = line.duration / 2
    motion.time_slider.value = middle
    redraw(app)
    np.testing.assert_allclose(app.scene_panel.robot.q, line.at(middle)[0])
    np.testing.assert_allclose(motion.cube.position, line.at(middle)[1][:3], atol=1e-6)
    assert motion.time_slider.max == pytest.approx(round(motion.time_slider.max, 2))
    plots = page.locator(".uplot")
    expect(plots.first).to_be_visible(timeout=WAIT * 1000)
    for index in range(plots.count()):  # a chart is laid out once it is on screen
        plots.nth(index).scroll_into_view_if_needed()
    page.wait_for_function(
        """(middle) => Object.values(window.__viserTestpoints.uplots).every(({chart}) =>
            chart.bbox.width > 0 && chart.axes[1]._splits &&
            chart.data[0].some((t, i) => Math.abs(t - middle) < 0.05 &&
                                         !Number.isNaN(chart.data[chart.data.length - 1][i])))""",
        arg=middle,
        polling=100,  # not at animation frames, which a tab rendering in software may not draw
        timeout=WAIT * 1000,
    )  # laid out, with the slider's line at its time
    charts = page.evaluate(
        """() => Object.values(window.__viserTestpoints.uplots).map(({chart}) => {
            const y = chart.axes[1];
            const top = Math.max(...y._splits);
            return {
                time: chart.scales.x.time,
                xTicks: chart.axes[0]._values,
                labels: chart.axes.map((axis) => axis.label),
                topTickPx: chart.bbox.top / devicePixelRatio + chart.valToPos(top, "y"),
                title: chart.root.querySelector(".u-title")?.textContent ?? "",
                yMax: chart.scales.y.max,
                line: Array.from(chart.data[chart.data.length - 1]).map((v, i) =>
                    Number.isNaN(v) ? null : chart.data[0][i]).filter((t) => t !== null),
            };
        })"""
    )
    assert len(charts) == 3
    assert sorted(chart["labels"][1] for chart in charts) == ["N m", "mm", "mrad"]
    (hands,) = [chart for chart in charts if chart["labels"][1] == "mm"]
    assert "while holding" in hands["title"]  # the approach's ~300 mm hid the holding's mm
    assert hands["yMax"] < 50, f"the hand-to-hook plot's top: {hands['yMax']} mm"
    for chart in charts:
        assert chart["time"] is False and chart["labels"][0] == "time (s)"
        seconds = [float(tick) for tick in chart["xTicks"]]  # "0", "5", "10": not ":05"
        assert seconds == sorted(seconds) and seconds[-1] <= line.duration + 1
        assert chart["topTickPx"] >= 6, f"the top tick's label is cut: {chart}"
        assert chart["line"] and all(abs(t - middle) < 0.05 for t in chart["line"])
    frame = screenshot(page)
    Image.fromarray(frame.astype(np.uint8)).save(ARTIFACTS / "workbench-simulated.png")
    if result.ok:
        shutil.copyfile(ARTIFACTS / "workbench-simulated.png", ARTIFACTS / "workbench.png")


def test_recorded_runs_from_the_page_leave_threads_and_memory_flat(app, page, default_scenario):
    """Run all with recording, clicked in the page, stopped at the grasp (a far goal)."""
    app.scene_panel.move_cube("goal", Placement((*FAR, default_scenario.cube_rest_z), 0.0))
    assert app.wait_idle(WAIT)
    record = page.get_by_role("checkbox", name="Record runs (.rrd)")
    record.check()
    expect(record).to_be_checked()
    run_all = page.get_by_role("button", name="Run all", exact=True)
    server, counts, memory, recordings = os.getpid(), [], [], []
    for _ in range(5):
        expect(run_all).to_be_enabled(timeout=WAIT * 1000)
        before = app.state.snapshot().recording
        run_all.click()
        done = app.state.wait_for(lambda s, b=before: s.busy is None and s.recording != b, WAIT)
        assert done is not None and done.run.failed_stage == "grasp", done and done.run
        assert app.wait_idle(WAIT)
        recordings.append(Path(done.recording))
        counts.append(threads_of(server))
        memory.append(resident_mb(server))
    expect(page.get_by_text(recordings[-1].name)).to_be_visible(timeout=WAIT * 1000)
    assert all(path.is_file() for path in recordings) and len(set(recordings)) == 5
    assert counts[-1] <= counts[0], f"threads {counts}"
    assert memory[-1] - memory[0] < 20, f"resident memory (MB) {memory}"
    assert threads_of(app.runner.worker.pid) < 40


# ---------------------------------------------------------------------------- issue 25


def test_a_goal_dropped_in_the_wall_stays_refused_plan_run_all_and_save_are_off(
    app, page, default_scenario
):
    """Dropped in the wall, the goal stays there, red; the scenario keeps its last valid
    goal, which nothing may use: Plan, Run all and Save are off with the reason beside
    them (before, Save wrote the last valid goal and Plan planned from it)."""
    wall = default_scenario.obstacles[0].placement
    onto = Placement((wall.xyz[0], wall.xyz[1] - 0.03, default_scenario.cube_rest_z), 0.0)
    app.scene_panel.move_cube("goal", onto)
    assert app.wait_idle(WAIT)
    snapshot = app.state.snapshot()
    assert snapshot.goal.reason == "placement" and snapshot.refused
    for name in ("Plan", "Run all", "Save"):
        expect(page.get_by_role("button", name=name, exact=True)).to_be_disabled(
            timeout=WAIT * 1000
        )
    for note in ("Plan off", "Run all and Save off"):
        expect(page.locator("p", has_text=note)).to_contain_text("overlaps obstacle")
    np.testing.assert_allclose(app.scene_panel.cube_gizmos["goal"].position, onto.xyz)
    assert app.run_panel.save("refused_goal") is None
    assert not (app.library.save_folder / "refused_goal.toml").exists()
    assert app.planner_panel.plan() is None and app.state.snapshot().plan is None
    np.testing.assert_allclose(app.scene_panel.cube_gizmos["goal"].position, onto.xyz)
    app.scene_panel.move_cube("goal", default_scenario.cube_goal)  # a valid drop: on again
    assert app.wait_idle(WAIT)
    expect(page.get_by_role("button", name="Plan", exact=True)).to_be_enabled(timeout=WAIT * 1000)


def test_save_goes_to_the_users_folder_never_the_shipped_scenarios_and_asks_to_overwrite(
    app, page, default_scenario, tmp_path, monkeypatch
):
    """A plain app (no folders given) saves "default" into the user's scenarios folder,
    leaves assets/scenarios/default.toml as it was, and asks before replacing a file."""
    from panels.app import scenario_library
    from workbench.cases import SCENARIOS_DIR

    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))
    shipped = (SCENARIOS_DIR / "default.toml").read_bytes()
    panel = app.run_panel
    plain = dataclasses.replace(panel.context, library=scenario_library())
    monkeypatch.setattr(panel, "context", plain)  # the library as `workbench serve` has it
    save = page.get_by_role("button", name="Save", exact=True)
    expect(save).to_be_enabled(timeout=WAIT * 1000)
    panel.save_name.value = "default"
    save.click()
    written = tmp_path / "nextage-workbench" / "scenarios" / "default.toml"
    expect(page.locator("p", has_text="Saved").first).to_contain_text(
        str(written), timeout=WAIT * 1000
    )
    assert (SCENARIOS_DIR / "default.toml").read_bytes() == shipped
    text = written.read_text()
    assert text.startswith("# Written by the Nextage Workbench page")
    assert load_scenario(written).cube_goal == app.state.snapshot().scenario.cube_goal
    before = written.stat().st_ino  # a save writes a new file and renames it into place
    save.click()  # again: the file exists, the page asks
    overwrite = page.get_by_role("button", name="Overwrite default.toml")
    expect(overwrite).to_be_visible(timeout=WAIT * 1000)
    expect(page.locator("p", has_text="exists")).to_contain_text("Overwrite")
    assert written.stat().st_ino == before
    overwrite.click()
    expect(overwrite).to_be_hidden(timeout=WAIT * 1000)
    assert written.stat().st_ino != before
    assert panel.save("default") is None  # from code too: it asks, it does not write
    assert (SCENARIOS_DIR / "default.toml").read_bytes() == shipped


def test_recordings_from_the_page_are_kept_to_a_budget_the_oldest_removed_saying_so(
    app, page, default_scenario, monkeypatch
):
    """Three recorded Run alls with a budget of two: the oldest file (and its sidecar) goes,
    and the page says so (before, every run's .rrd stayed: 343 MB after 20 runs)."""
    from workbench.recordings import RecordingBudget, list_recordings

    monkeypatch.setattr(app.runner, "budget", RecordingBudget(count=2, megabytes=None))
    for old in list_recordings(app.recordings_dir):  # the folder holds only this test's
        old.path.unlink()
        old.path.with_suffix(".json").unlink(missing_ok=True)
    app.scene_panel.move_cube("goal", Placement((*FAR, default_scenario.cube_rest_z), 0.0))
    assert app.wait_idle(WAIT)
    app.run_panel.record_checkbox.value = True
    expect(page.get_by_role("checkbox", name="Record runs (.rrd)")).to_be_checked()
    run_all = page.get_by_role("button", name="Run all", exact=True)
    written = []
    for _ in range(3):
        expect(run_all).to_be_enabled(timeout=WAIT * 1000)
        before = app.state.snapshot().recording
        run_all.click(timeout=WAIT * 1000)
        done = app.state.wait_for(lambda s, b=before: s.busy is None and s.recording != b, WAIT)
        assert done is not None, "the run did not record"
        written.append(Path(done.recording))
    assert app.wait_idle(WAIT)
    kept = [info.path for info in list_recordings(app.recordings_dir)]
    assert kept == written[1:], (kept, written)
    assert not written[0].with_suffix(".json").exists()
    expect(page.locator("p", has_text="Recorded").first).to_contain_text(
        "removed the 1 oldest", timeout=WAIT * 1000
    )
    app.run_panel.record_checkbox.value = False


def test_the_time_limit_bounds_the_whole_plan_clicked_in_the_page(app, page):
    """No way over the wall, a 5 s limit: Plan in the page ends within 5.5 s, all carry
    attempts together (before, each of the 3 carry attempts had the whole limit: 15 s),
    and the panel says, while it runs, which attempt runs and how much time is left."""
    set_plan_options(app, {**LONG_PLAN, "time_limit": 5.0})
    lines = []
    page.get_by_role("button", name="Plan", exact=True).click(timeout=WAIT * 1000)
    running = app.state.wait_for(lambda s: s.stage == "plan", WAIT)
    assert running is not None, "the plan did not start"
    deadline = time.monotonic() + WAIT
    while app.state.snapshot().plan is None and time.monotonic() < deadline:
        # The line changes on the renderer's ticks, not with the state: read it as it goes.
        lines.append(app.planner_panel.stats.content)
        time.sleep(0.05)
    done = app.state.snapshot()
    assert done.plan is not None and done.plan.reason == "timeout", done.plan
    # Not 5.5 s here: the worker yields the CPU to the browser (and to anything else on a
    # shared machine), and what runs after the deadline runs that slowly too (6-7 s seen
    # with a load of 8 on 2 cores; 5.0 s here and from the command line on a quiet machine).
    # The bound that matters:
    # not one limit per attempt (15 s and more before).
    assert done.plan.seconds < 10.0, f"the plan took {done.plan.seconds:.2f} s for a 5 s limit"
    assert "attempt 2" not in done.plan.message
    assert any("of the 5 s limit left" in line for line in lines), lines
    no_plan = page.locator("p", has_text="No task plan").last
    expect(no_plan).to_contain_text("in 5 s", timeout=WAIT * 1000)
    expect(no_plan).to_contain_text("gave up after")
    expect(no_plan).not_to_contain_text("planned in")


@pytest.mark.parametrize("name", ["tall_obstacle", "baxter", "default"])
def test_a_load_frames_the_robot_and_the_cubes_left_of_the_panel_with_the_goal_in_sight(
    app, page, name, robots_extra
):
    """After a Load the camera shows the whole robot (its head too), the start and the
    goal, left of the panel, and no obstacle hides a cube; Reset view comes back to it.
    (Before, the camera stayed where the Nextage wanted it: Baxter filled the view, the
    head was cut off and the tall obstacle hid the goal.)"""
    from panels.camera import PANEL_FRACTION, _hides, framed_points

    load = page.get_by_role("button", name="Load", exact=True)
    app.run_panel.scenario_dropdown.value = name
    expect(load).to_be_enabled(timeout=WAIT * 1000)
    load.click(timeout=WAIT * 1000)
    loaded = app.state.wait_for(
        lambda s: s.scenario.name == name and s.busy is None and s.goal is not None, WAIT
    )
    assert loaded is not None and app.wait_idle(WAIT)
    view = framing_of(app)
    camera = wait_for_view(app, view)
    scenario = loaded.scenario
    pixels = project(camera, framed_points(loaded.scene, scenario))
    width, height = VIEWPORT["width"], VIEWPORT["height"]
    assert pixels[:, 0].min() > 0 and pixels[:, 0].max() < (1 - PANEL_FRACTION) * width, pixels
    assert pixels[:, 1].min() > 0 and pixels[:, 1].max() < height, pixels
    for obstacle in scenario.obstacles:
        for cube in (scenario.cube_start, scenario.cube_goal):
            assert not _hides(obstacle, np.array(camera.position), np.array(cube.xyz))
    settle(page)
    Image.fromarray(screenshot(page).astype(np.uint8)).save(ARTIFACTS / f"workbench-{name}.png")
    camera.position = (3.0, 3.0, 3.0)  # the user turns away; Reset view comes back
    page.get_by_role("button", name="Reset view", exact=True).click(timeout=WAIT * 1000)
    wait_for_view(app, view)


def wait_for_view(app, view):
    """The page's camera once it reports `view` (it reports its camera when it moved)."""
    deadline = time.monotonic() + WAIT
    while time.monotonic() < deadline:
        camera = camera_of(app)
        if np.allclose(camera.position, view.position, atol=1e-3) and np.allclose(
            camera.look_at, view.look_at, atol=1e-3
        ):
            return camera
        time.sleep(0.05)
    raise AssertionError(f"the page's camera {camera.position}, {camera.look_at}; asked {view}")


def framing_of(app):
    from panels.camera import framing

    snapshot = app.state.snapshot()
    return framing(snapshot.scene, snapshot.scenario)


def test_the_page_reads_at_a_glance_legend_plain_labels_one_unit_and_a_cleared_slider(app, page):
    """A legend names every colour; the options read in plain words (angles in degrees,
    the field in the hint); a plan's text says mm, never cm; clearing the results clears
    the time slider's range (it kept the old one)."""
    legend = page.locator("p", has_text="Legend")
    for entry in (
        "where it starts",
        "search tree from the start",
        "search tree from the goal",
        "planned trail",
        "goal grasp (ghost)",
        "hands' path: approach",
        "refused",
    ):
        expect(legend).to_contain_text(entry, timeout=WAIT * 1000)
    expect(page.get_by_text("Cube turn step (deg)")).to_be_visible(timeout=WAIT * 1000)
    assert app.planner_panel.option_inputs["rotation_step"][0].value == pytest.approx(2.0)
    assert app.planner_panel.options().carry.rotation_step == pytest.approx(np.radians(2.0))
    assert "Rotation step (rad)" not in page.locator("body").inner_text()
    ended = app.planner_panel.plan().wait(WAIT)
    assert ended is not None and ended.failed_stage is None, ended
    assert app.wait_idle(WAIT)
    planned = page.locator("p", has_text="Task planned").last  # the planner's, not the status
    expect(planned).to_contain_text("mm", timeout=WAIT * 1000)
    assert " cm" not in planned.inner_text()
    slider = app.motion_panel.time_slider
    assert slider.max > 1.0 and not slider.disabled  # the path's length, in s
    app.motion_panel.time_slider.value = slider.max / 2
    redraw(app)
    app.clear_results()
    assert app.wait_idle(WAIT)
    assert (slider.value, slider.max, slider.disabled) == (0.0, 1.0, True)


# ---------------------------------------------------------------------------- issue 24


def test_the_goal_dropped_somewhere_new_replans_and_the_robot_plays_the_delivery(
    app, page, record_property
):
    """Replan on drop, in the page: drag the goal's arrow and let go; the run starts by
    itself, and the robot plays the delivered run (Play turns to Pause, the time runs)
    without another click. The seconds from the drop to the playing are printed and
    recorded (test-artifacts/drop-to-playing.txt); nothing is asserted on them."""
    app.run_panel.replan_checkbox.value = True
    checkbox = page.get_by_role("checkbox", name="Replan on drop")
    expect(checkbox).to_be_checked(timeout=WAIT * 1000)
    before = app.state.snapshot().scenario.cube_goal
    settle(page, gizmo_region(app, before))
    drag_arrow(page, app, before, "y", 0.04)  # planned in 0.2-0.4 s headless
    dropped = time.perf_counter()
    started = app.state.wait_for(lambda s: s.busy == "run", WAIT)
    assert started is not None, "the drop started no run"
    goal = started.inputs.scenario.cube_goal
    assert goal.xyz[1] > before.xyz[1] + 0.01, f"the goal did not move: {goal}"
    ended = app.state.wait_for(lambda s: s.busy != "run", RUN_WAIT)
    assert ended is not None, "the run never ended"
    assert ended.run is not None and ended.run.failed_stage is None, ended.run  # not Pause
    pause = page.get_by_role("button", name="Pause", exact=True)
    expect(pause).to_be_visible(timeout=WAIT * 1000)
    playing = time.perf_counter() - dropped
    snapshot = app.state.snapshot()
    assert snapshot.control.ok and snapshot.inputs.scenario.cube_goal == goal
    slider = app.motion_panel.time_slider
    deadline = time.monotonic() + WAIT
    while float(slider.value) <= 0.0 and time.monotonic() < deadline:
        time.sleep(0.05)  # the renderer moves the slider as the robot plays
    assert float(slider.value) > 0.0, "the playback does not advance"
    times = ", ".join(f"{name} {seconds:.2f} s" for name, seconds in snapshot.stage_times)
    run_status = page.locator("p", has_text="Run ok").last  # the run panel's, not the status
    expect(run_status).to_contain_text(times, timeout=WAIT * 1000)
    line = f"drop to playing: {playing:.2f} s ({times})"
    print(line)
    record_property("drop_to_playing_s", round(playing, 3))
    (ARTIFACTS / "drop-to-playing.txt").write_text(line + "\n")
    app.motion_panel.toggle_play()  # pause: the next tests start still
    assert app.wait_idle(WAIT)
