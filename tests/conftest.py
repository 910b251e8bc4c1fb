"""Shared fixtures: the model files, the default scenario and its scene, the Baxter scenario
and its scene, a case file of two cases for the benchmark's tests, and the small two-arm
test robot's scenario and scene (each built once)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from workbench.assets import ensure_assets
from workbench.robot import RobotModelMissing, example_robot_data_share
from workbench.scenario import load_scenario
from workbench.scene import Scene

PROJECT = Path(__file__).resolve().parent.parent
TWO_CASES = """scenario = "scenario.toml"
[[case]]
name = "far"
start = { xyz = [0.33, -0.3, 0.93], yaw = 0.0 }
goal = { xyz = [1.2, 0.3, 0.93], yaw = 0.0 }
[[case]]
name = "lab-default"
start = { xyz = [0.33, -0.3, 0.93], yaw = 0.0 }
goal = { xyz = [0.4, 0.11, 0.93], yaw = 0.0 }
expect = "nothing"
"""
TWO_ARM = Path(__file__).resolve().parent / "models" / "two_arm"
"""The small test robot (the project's own URDF, profile and scenario): a lift and two
planar 3-joint arms with continuous wrists, on which the stages run in milliseconds."""


@pytest.fixture(scope="session")
def assets_dir() -> Path:
    """The model files, found the way the workbench finds them ($WORKBENCH_ASSETS, which
    CI points at ../shared/assets; assets/models/; the user cache), or fetched."""
    return ensure_assets().package_dir


@pytest.fixture(scope="session")
def default_scenario():
    return load_scenario(PROJECT / "assets" / "scenarios" / "default.toml")


@pytest.fixture(scope="session")
def scene(default_scenario, assets_dir) -> Scene:
    return Scene(default_scenario, assets_dir)


@pytest.fixture(scope="session")
def baxter_scenario():
    return load_scenario(PROJECT / "assets" / "scenarios" / "baxter.toml")


@pytest.fixture(scope="session")
def robots_extra() -> Path:
    """example-robot-data's share folder (the `robots` extra). Tests that need it are
    skipped where it is not installed, except in CI, which installs it: they must run there."""
    try:
        return example_robot_data_share()
    except RobotModelMissing as missing:
        if os.environ.get("CI"):
            raise
        pytest.skip(str(missing))


@pytest.fixture(scope="session")
def baxter_scene(robots_extra, baxter_scenario, assets_dir) -> Scene:
    """Baxter, from example-robot-data."""
    return Scene(baxter_scenario, assets_dir)


@pytest.fixture(scope="session")
def two_cases_file(tmp_path_factory) -> Path:
    """The lab's task and one whose goal is out of reach (the far one), in a case file
    beside a scenario file of their own (the default scenario's copy)."""
    folder = tmp_path_factory.mktemp("two_cases")
    shutil.copyfile(PROJECT / "assets" / "scenarios" / "default.toml", folder / "scenario.toml")
    (folder / "cases.toml").write_text(TWO_CASES, encoding="utf-8")
    return folder / "cases.toml"


@pytest.fixture(scope="session")
def two_arm_scenario():
    """The small robot's scenario: its profile by a relative path, its model in a folder."""
    return load_scenario(TWO_ARM / "scenario.toml")


@pytest.fixture(scope="session")
def two_arm_scene(two_arm_scenario, assets_dir) -> Scene:
    """The small robot's scene (the table is the lab's: `assets_dir`)."""
    return Scene(two_arm_scenario, assets_dir)


@pytest.fixture(scope="module")
def app(scene, tmp_path_factory):
    """A workbench server of the default scenario on a free port (the page's tests), with
    scenario and recording folders of its own; one per test module."""
    from page_support import WAIT

    from panels import WorkbenchApp

    workbench = WorkbenchApp(
        scene,
        port=0,
        scenario_dirs=[tmp_path_factory.mktemp("scenarios")],
        recordings_dir=tmp_path_factory.mktemp("recordings"),
    )
    assert workbench.wait_idle(WAIT)
    assert workbench.run_panel.replan_checkbox.value, "Replan on drop is on by default"
    yield workbench
    workbench.stop()


@pytest.fixture
def fresh(app, default_scenario):
    """The app back on the default scenario (its world loaded again if a test loaded
    another), both cubes at its placements, no results, the default planner options
    (`page_support.set_plan_options`) and seed 0."""
    from page_support import WAIT, set_plan_options

    app.scene_panel.edit_obstacles.value = False
    app.run_panel.record_checkbox.value = False
    app.run_panel.replan_checkbox.value = False  # the tests that drop a cube turn it on
    if app.state.snapshot().scenario.world_key() != default_scenario.world_key():
        app.edits.apply_scenario(default_scenario)  # a test before loaded another
        assert app.wait_idle(WAIT)
    set_plan_options(app, {})
    for which in ("start", "goal"):
        app.scene_panel.move_cube(which, getattr(default_scenario, f"cube_{which}"))
    assert app.wait_idle(WAIT)
    app.clear_results()
    assert app.wait_idle(WAIT)
    snapshot = app.state.snapshot()
    assert snapshot.start.ok and snapshot.goal.ok
    return app
