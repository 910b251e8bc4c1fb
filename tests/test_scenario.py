"""Scenario files (workbench/scenario.py): the lab's values, every rejected input, saving.

Bad inputs are made by editing the shipped default.toml one field at a time, so each test
shows exactly which change the loader must catch, and which field its error must name.
"""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import trimesh

from workbench.scenario import (
    TABLE_TOP_CENTER_Z,
    TABLE_TOP_SIZE,
    Box,
    Obstacle,
    Placement,
    ScenarioError,
    load_scenario,
    save_scenario,
    scenario_to_toml,
)

PROJECT = Path(__file__).resolve().parent.parent
DEFAULT = PROJECT / "assets" / "scenarios" / "default.toml"
DEFAULT_TEXT = DEFAULT.read_text(encoding="utf-8")

START = "start = { xyz = [0.33, -0.3, 0.93], yaw = 0.0 }"
GOAL = "goal = { xyz = [0.4, 0.11, 0.93], yaw = 0.0 }"
WALL_SIZE = "size = [0.3, 0.03, 0.12]"
TABLE_SECTION = "[table]\nplacement = { xyz = [0.8, 0.0, 0.0], yaw = -1.5707963267948966 }\n"
SECOND_WALL = '\n[[obstacle]]\nname = "wall"\nsize = [0.1, 0.1, 0.1]\n' + (
    "placement = { xyz = [0.6, 0.3, 0.93], yaw = 0.0 }\n"
)


def edited(old: str, new: str) -> str:
    """default.toml with its one occurrence of `old` replaced by `new`."""
    assert DEFAULT_TEXT.count(old) == 1, f"default.toml no longer contains {old!r} once"
    return DEFAULT_TEXT.replace(old, new)


# ------------------------------------------------------------------------ the lab's values


def test_default_scenario_has_the_lab_values():
    scenario = load_scenario(DEFAULT)
    assert scenario.name == "default"
    assert scenario.source == str(DEFAULT)
    assert scenario.robot_base == Placement((0.0, 0.0, 0.85), 0.0)
    assert scenario.table.xyz == (0.8, 0.0, 0.0)
    assert scenario.table.yaw == pytest.approx(-math.pi / 2, abs=1e-15)
    assert scenario.obstacles == (
        Obstacle("wall", (0.3, 0.03, 0.12), Placement((0.43, -0.1, 0.94))),
    )
    assert scenario.cube_start == Placement((0.33, -0.3, 0.93), 0.0)
    assert scenario.cube_goal == Placement((0.4, 0.11, 0.93), 0.0)
    assert scenario.table_surface_z == pytest.approx(0.875)
    assert scenario.cube_rest_z == pytest.approx(0.93)


def test_placement_se3_round_trips_position_and_yaw():
    placement = Placement((0.1, -0.2, 0.93), -2.5)
    se3 = placement.se3()
    np.testing.assert_allclose(se3.rotation[2], [0.0, 0.0, 1.0], atol=1e-15)
    back = Placement.from_se3(se3)
    np.testing.assert_allclose(back.xyz, placement.xyz)
    assert back.yaw == pytest.approx(placement.yaw)


def test_constants_agree_with_the_model_files(assets_dir):
    table = ET.parse(assets_dir / "table" / "table_tallerscaled.urdf").getroot()
    (collision,) = table.iter("collision")  # the top is the table's only collision body
    origin = collision.find("origin")
    box = collision.find("geometry/box")
    assert [float(v) for v in box.get("size").split()] == pytest.approx(TABLE_TOP_SIZE)
    assert [float(v) for v in origin.get("xyz").split()] == pytest.approx(
        [0.0, 0.0, TABLE_TOP_CENTER_Z]
    )
    assert [float(v) for v in origin.get("rpy").split()] == [0.0, 0.0, 0.0]


def test_the_default_box_is_the_labs_cube(assets_dir):
    """Size and mass from cube_small.urdf; its hooks where the Nextage profile's hands hold
    the lab's hook frames (the right one turned by -3.14, not -pi: the profile's grasp)."""
    cube_urdf = assets_dir / "cubes" / "cube_small.urdf"
    link = ET.parse(cube_urdf).getroot().find("link")
    (cube_collision,) = link.iter("collision")
    assert cube_collision.find("origin").get("xyz").split() == ["0", "0", "0"]
    mesh = cube_collision.find("geometry/mesh")
    vertices = trimesh.load(cube_urdf.parent / mesh.get("filename"), force="mesh").vertices
    np.testing.assert_allclose(vertices.max(axis=0) - vertices.min(axis=0), Box().size)
    np.testing.assert_allclose(vertices.max(axis=0) + vertices.min(axis=0), 0.0, atol=1e-12)
    assert float(link.find("inertial/mass").get("value")) == Box().mass

    from workbench.robot import load_profile

    lab = pin.buildModelFromUrdf(str(cube_urdf))
    nextage = load_profile("nextage")
    for hook, hand, name in zip(Box().hooks(), nextage.hands, ("LARM_HOOK", "RARM_HOOK")):
        expected = lab.frames[lab.getFrameId(name)].placement
        held = hook * hand.grasp().inverse()  # where the hand frame goes
        np.testing.assert_allclose(held.homogeneous, expected.homogeneous, atol=1e-15)


# ------------------------------------------------------------------------ rejected inputs

BAD_FILES = [
    pytest.param(
        "colour = 'red'\n" + DEFAULT_TEXT, "colour", "unknown key", id="unknown-top-level-key"
    ),
    pytest.param(
        edited("[robot]\n", "[robot]\nspeed = 1.0\n"),
        "robot.speed",
        "unknown key",
        id="unknown-key-in-section",
    ),
    pytest.param(
        edited(START, START.replace("yaw = 0.0", "yaw = 0.0, roll = 0.1")),
        "cube.start.roll",
        "unknown key",
        id="unknown-key-in-placement",
    ),
    pytest.param(
        edited(WALL_SIZE, WALL_SIZE + "\ncolor = 'red'"),
        "obstacle[0].color",
        "unknown key",
        id="unknown-key-in-obstacle",
    ),
    pytest.param(
        edited(GOAL, GOAL.replace("yaw = 0.0", 'yaw = "0.0"')),
        "cube.goal.yaw",
        "must be a number",
        id="string-for-number",
    ),
    pytest.param(
        edited(START, START.replace("-0.3", "true")),
        "cube.start.xyz[1]",
        "must be a number",
        id="bool-for-number",
    ),
    pytest.param(
        edited(START, START.replace("[0.33, -0.3, 0.93]", "[0.33, -0.3]")),
        "cube.start.xyz",
        "list of 3 numbers",
        id="list-of-2-for-xyz",
    ),
    pytest.param(
        edited("base = { xyz", "base = 3\nbasis = { xyz"),
        "robot.basis",
        "unknown key",
        id="misspelt-key-reported-first",
    ),
    pytest.param(
        edited("base = { xyz = [0.0, 0.0, 0.85], yaw = 0.0 }", "base = 0.85"),
        "robot.base",
        "must be a table",
        id="number-for-placement",
    ),
    pytest.param(
        edited(START, START.replace("yaw = 0.0", "yaw = nan")),
        "cube.start.yaw",
        "must be finite",
        id="nan",
    ),
    pytest.param(
        edited(WALL_SIZE, "size = [inf, 0.03, 0.12]"),
        "obstacle[0].size[0]",
        "must be finite",
        id="inf",
    ),
    pytest.param(
        edited("0.85]", "-inf]"), "robot.base.xyz[2]", "must be finite", id="negative-inf"
    ),
    pytest.param(edited(TABLE_SECTION, ""), "table", "is missing", id="missing-section"),
    pytest.param(edited(GOAL + "\n", ""), "cube.goal", "is missing", id="missing-nested-field"),
    pytest.param(
        edited(START, START.replace("0.93", "0.95")),
        "cube.start",
        "does not rest on the table",
        id="cube-too-high",
    ),
    pytest.param(
        edited(GOAL, GOAL.replace("0.93", "0.91")),
        "cube.goal",
        "does not rest on the table",
        id="cube-too-low",
    ),
    pytest.param(
        # The table top spans x from 0.1 m: this cube's near half hangs over the edge.
        edited(START, START.replace("0.33", "0.12")),
        "cube.start",
        "not over the table top",
        id="cube-over-the-edge",
    ),
    pytest.param(
        edited(GOAL, GOAL.replace("0.11", "1.2")),
        "cube.goal",
        "not over the table top",
        id="cube-beside-the-table",
    ),
    pytest.param(
        edited(GOAL, GOAL.replace("[0.4, 0.11, 0.93]", "[0.43, -0.1, 0.93]")),
        "cube.goal",
        "overlaps obstacle 'wall'",
        id="cube-inside-obstacle",
    ),
    pytest.param(
        edited(START, START.replace("-0.3", "-0.14")),
        "cube.start",
        "overlaps obstacle 'wall'",
        id="cube-touching-obstacle",
    ),
    pytest.param(
        DEFAULT_TEXT + SECOND_WALL, "obstacle[1].name", "'wall' is used twice", id="duplicate-names"
    ),
    pytest.param(
        edited(WALL_SIZE, "size = [0.3, 0.0, 0.12]"),
        "obstacle[0].size",
        "must be positive",
        id="zero-obstacle-size",
    ),
    pytest.param(
        edited(WALL_SIZE, "size = [0.3, 0.03, -0.12]"),
        "obstacle[0].size",
        "must be positive",
        id="negative-obstacle-size",
    ),
    pytest.param(
        edited("[[obstacle]]", "[obstacle]"), "obstacle", "array of tables", id="obstacle-not-array"
    ),
    pytest.param(edited("seed = 0", "seed = -1"), "seed", "non-negative integer", id="bad-seed"),
    pytest.param(edited('name = "default"', 'name = ""'), "name", "non-empty", id="empty-name"),
    pytest.param(edited('name = "default"', "name = "), "file", "not valid TOML", id="bad-toml"),
    pytest.param(DEFAULT_TEXT + "[robot]\n", "file", "not valid TOML", id="section-twice"),
]


@pytest.mark.parametrize(("text", "field", "problem"), BAD_FILES)
def test_bad_file_names_file_field_and_problem(tmp_path, text, field, problem):
    path = tmp_path / "bad.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    error = caught.value
    assert (error.source, error.field) == (str(path), field), str(error)
    assert problem in error.problem, str(error)
    assert str(error) == f"{path}: {field}: {error.problem}"


def test_missing_file_is_named(tmp_path):
    path = tmp_path / "nowhere.toml"
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    assert (caught.value.source, caught.value.field) == (str(path), "file")
    assert "cannot be read" in caught.value.problem


def test_file_that_is_not_utf8_is_a_scenario_error(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(DEFAULT_TEXT.replace("default", "d\xe9faut").encode("latin-1"))
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    assert caught.value.field == "file"


def test_replace_validates_the_new_placement():
    scenario = load_scenario(DEFAULT)
    with pytest.raises(ScenarioError) as caught:
        scenario.replace(cube_goal=Placement((0.43, -0.1, 0.93)))
    assert caught.value.field == "cube.goal"
    moved = scenario.replace(cube_goal=Placement((0.45, 0.2, 0.93), 0.3))
    assert moved.cube_goal.yaw == 0.3
    assert moved.obstacles == scenario.obstacles


# ------------------------------------------------------------------------ saving


def test_save_round_trips_the_default(tmp_path):
    scenario = load_scenario(DEFAULT)
    path = save_scenario(scenario, tmp_path / "copy.toml")
    assert load_scenario(path) == scenario
    assert not list(tmp_path.glob("*.part"))


def test_saved_text_is_stable(tmp_path):
    scenario = load_scenario(DEFAULT)
    first = save_scenario(scenario, tmp_path / "first.toml").read_text(encoding="utf-8")
    second = save_scenario(load_scenario(tmp_path / "first.toml"), tmp_path / "second.toml")
    assert second.read_text(encoding="utf-8") == first == scenario_to_toml(scenario)


def test_save_round_trips_awkward_values_exactly(tmp_path):
    scenario = load_scenario(DEFAULT)
    awkward = dataclasses.replace(
        scenario,
        name='lab "copy" \\ 2',
        seed=12345,
        cube_goal=Placement((0.1 + 0.3, 0.2 / 3, 0.93 + 1e-9), -2.0 / 3),
        obstacles=(
            *scenario.obstacles,
            Obstacle("post", (0.05, 0.05, 0.2), Placement((0.7, 0.3, 0.98), math.pi / 7)),
        ),
    )
    loaded = load_scenario(save_scenario(awkward, tmp_path / "awkward.toml"))
    assert loaded == awkward  # floats are written with repr: bit-exact
    assert [o.name for o in loaded.obstacles] == ["wall", "post"]


def test_save_refuses_an_invalid_scenario(tmp_path):
    bad = dataclasses.replace(load_scenario(DEFAULT), cube_start=Placement((0.43, -0.1, 0.93)))
    with pytest.raises(ScenarioError):
        save_scenario(bad, tmp_path / "bad.toml")
    assert not list(tmp_path.iterdir())


def test_save_round_trips_a_name_with_a_newline(tmp_path):
    scenario = dataclasses.replace(load_scenario(DEFAULT), name="two\nlines")
    assert load_scenario(save_scenario(scenario, tmp_path / "newline.toml")).name == "two\nlines"
