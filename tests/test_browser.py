"""The workbench in headless Chromium (Debian's, driven by Playwright): what a user sees.

The page must draw the robot (a pixel check: the robot's projected region changes when the
server hides the robot), grow a tree and find a verified path when its Plan button is
clicked, show an unreachable goal in red with the reason in the page, keep serving when a
page closes mid-plan, and run a simulation from its Simulate button. Screenshots go to
test-artifacts/ (git-ignored).

Chromium renders with SwiftShader (software WebGL): a frame takes tens of milliseconds,
and the first one after the page loads up to several seconds (shader compilation), so
every visual check retakes screenshots until it holds or a deadline passes.
"""

from __future__ import annotations

import io
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from playwright.sync_api import expect, sync_playwright

from panels import WorkbenchApp
from workbench.planner import verify_path
from workbench.scenario import Placement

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
WAIT = 60.0
LONG_PLAN = {"lift": 0.0, "margin_xy": 0.3, "time_limit": 300.0, "max_iterations": 1_000_000}
"""Planner options with no way over the wall: the planner searches until cancelled."""


@pytest.fixture(scope="module")
def browser():
    if not CHROMIUM.is_file():
        pytest.fail(f"{CHROMIUM} is missing: apt-get install -y chromium")
    with sync_playwright() as playwright:
        launched = playwright.chromium.launch(
            executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True
        )
        yield launched
        launched.close()


@pytest.fixture(scope="module")
def app(scene, tmp_path_factory):
    workbench = WorkbenchApp(scene, port=0, scenario_dirs=[tmp_path_factory.mktemp("scenarios")])
    assert workbench.wait_idle(WAIT)
    ARTIFACTS.mkdir(exist_ok=True)
    yield workbench
    workbench.stop()


@pytest.fixture
def fresh(app, default_scenario):
    """The app with the default cubes, no plan, default planner options."""
    for which in ("start", "goal"):
        app.scene_panel.move_cube(which, getattr(default_scenario, f"cube_{which}"))
    assert app.wait_idle(WAIT)
    set_plan_options(app, {})
    return app


def open_page(browser, app):
    """A new tab on the workbench, once it has loaded the scene and answers again (with
    software WebGL the first seconds go to parsing meshes and compiling shaders)."""
    context = browser.new_context(viewport=VIEWPORT)
    page = context.new_page()
    page.goto(app.url)
    expect(page.get_by_text("Start cube")).to_be_visible(timeout=WAIT * 1000)
    deadline, quick = time.monotonic() + WAIT, 0
    while quick < 3 and time.monotonic() < deadline:
        started = time.monotonic()
        page.evaluate("1")
        quick = quick + 1 if time.monotonic() - started < 0.3 else 0
    return context, page


@pytest.fixture(scope="module")
def shared_page(browser, app):
    """One tab for the tests that do not close theirs (loading a tab takes seconds)."""
    context, opened = open_page(browser, app)
    yield opened
    context.close()


@pytest.fixture
def page(shared_page, fresh):
    return shared_page


def set_plan_options(app, values: dict):
    """Set the planner panel's inputs (defaults for the fields not in `values`)."""
    panel = app.planner_panel
    defaults = panel.planner.PlanOptions()
    for name, (handle, _) in panel.option_inputs.items():
        handle.value = values.get(name, getattr(defaults, name))
    panel.seed_input.value = 0


# ---------------------------------------------------------------------------- pixels


def screenshot(page) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB")).astype(int)


def camera_of(app):
    clients = list(app.server.get_clients().values())
    assert clients, "the page is not connected"
    return clients[-1].camera


def project(camera, points) -> np.ndarray:
    """Pixel coordinates of world points seen by a viser client's camera (OpenCV frame)."""
    w, x, y, z = np.asarray(camera.wxyz, dtype=float)
    rotation = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    local = (np.atleast_2d(points) - np.asarray(camera.position)) @ rotation
    focal = (camera.image_height / 2) / np.tan(camera.fov / 2)
    u = focal * local[:, 0] / local[:, 2] + camera.image_width / 2
    v = focal * local[:, 1] / local[:, 2] + camera.image_height / 2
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


# ---------------------------------------------------------------------------- tests


def test_a_page_closed_mid_plan_leaves_the_server_serving(fresh, browser):
    """First in the module: no other tab renders meanwhile (software WebGL on two cores)."""
    app = fresh
    context, page = open_page(browser, app)
    set_plan_options(app, LONG_PLAN)
    page.get_by_role("button", name="Plan", exact=True).click()
    assert app.planner_panel.buffer.wait_for_nodes(150, WAIT), "the tree does not grow"
    assert app.jobs.running == "plan"
    app.planner_panel.tick(time.monotonic() + 1.0)  # draw now, not at the next tick
    frame = screenshot(page)
    Image.fromarray(frame.astype(np.uint8)).save(ARTIFACTS / "workbench-planning.png")
    context.close()  # the tab goes away mid-plan

    grown = app.planner_panel.buffer.node_count
    assert app.planner_panel.buffer.wait_for_nodes(grown + 20, WAIT), "planning stopped"
    context, again = open_page(browser, app)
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
    shown = robot_drawn(app, page)
    Image.fromarray(shown.astype(np.uint8)).save(ARTIFACTS / "workbench-loaded.png")


def robot_drawn(app, page) -> np.ndarray:
    """Check that the page draws the app's robot (see test_the_page_draws_the_robot);
    returns the last screenshot."""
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
    covered = np.abs(shown[region] - hidden[region]).max(axis=2) > 40
    assert covered.mean() > 0.1, f"the robot covers {covered.mean():.1%} of its region"
    return shown


def test_clicking_plan_grows_a_tree_and_finds_a_verified_path(app, page):
    page.get_by_role("button", name="Plan", exact=True).click()
    snapshot = app.state.wait_for(lambda s: s.plan is not None, WAIT)
    assert snapshot is not None, "no plan result"
    result = snapshot.plan
    assert result.ok, result.message
    verdict = verify_path(
        snapshot.scene, result.path, snapshot.scenario.cube_start, snapshot.scenario.cube_goal
    )
    assert verdict.ok, verdict.message
    assert sum(app.planner_panel.trees.edges_drawn) > 10
    expect(page.get_by_text("Path found").first).to_be_visible(timeout=WAIT * 1000)


def test_an_unreachable_goal_turns_red_with_the_reason_in_the_page(app, page, default_scenario):
    goal = Placement((0.85, 0.11, default_scenario.cube_rest_z), 0.0)
    app.scene_panel.move_cube("goal", goal)
    assert app.wait_idle(WAIT)
    preview = app.state.snapshot().goal
    assert not preview.ok
    status = page.locator("p", has_text="Goal cube")
    expect(status).to_contain_text(preview.reason, timeout=WAIT * 1000)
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


def test_simulate_from_the_page_then_scrub_the_simulated_run(app, page):
    motion = app.motion_panel
    tried = []
    for seed in range(6):  # the first seeds whose path also times into a trajectory
        app.planner_panel.seed_input.value = seed
        plan = app.planner_panel.plan().wait(WAIT)
        trajectory = motion.trajectory().wait(WAIT)
        tried.append((seed, plan.result.reason, trajectory.result.reason))
        if trajectory.state == "done" and trajectory.result.ok:
            break
    else:
        pytest.fail(f"no seed gave a trajectory to simulate: {tried}")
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
    if len(result.steps) > 1:
        assert motion.source.value == "simulation"
        line = motion.timelines["simulation"]
        middle = line.duration / 2
        motion.time_slider.value = middle
        np.testing.assert_allclose(app.scene_panel.robot.q, line.at(middle)[0])
        np.testing.assert_allclose(motion.cube.position, line.at(middle)[1][:3], atol=1e-6)
        expect(page.locator(".uplot").first).to_be_visible(timeout=WAIT * 1000)
    frame = screenshot(page)
    Image.fromarray(frame.astype(np.uint8)).save(ARTIFACTS / "workbench-simulated.png")
    if result.ok:
        shutil.copyfile(ARTIFACTS / "workbench-simulated.png", ARTIFACTS / "workbench.png")


def test_serving_baxter_draws_it_with_its_meshes(browser, baxter_scene, tmp_path):
    """`workbench serve baxter`: Baxter's Collada meshes (example-robot-data's) in the page."""
    meshes = [g.meshPath for g in baxter_scene.visual_model.geometryObjects if g.meshPath]
    assert sum(path.lower().endswith(".dae") for path in meshes) >= 20
    baxter = WorkbenchApp(baxter_scene, port=0, scenario_dirs=[tmp_path])
    try:
        assert baxter.wait_idle(WAIT)
        context, page = open_page(browser, baxter)
        try:
            shown = robot_drawn(baxter, page)
            Image.fromarray(shown.astype(np.uint8)).save(ARTIFACTS / "workbench-baxter.png")
        finally:
            context.close()
    finally:
        baxter.stop()
