"""Case files (workbench/cases.py): the shipped files, rejected inputs, writing, random cases."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from workbench.cases import (
    Case,
    PlacementRegion,
    load_cases,
    random_cases,
    random_placement,
    save_cases,
    scenario_path,
)
from workbench.cli import EXIT_USAGE, main
from workbench.grasp import solve_grasp
from workbench.scenario import (
    Box,
    Placement,
    ScenarioError,
    load_scenario,
    scenario_to_toml,
)
from workbench.scene import Scene

PROJECT = Path(__file__).resolve().parent.parent
CASES = PROJECT / "assets" / "cases"
SCENARIOS = PROJECT / "assets" / "scenarios"
RANDOM_COMMAND = (
    "workbench cases random --scenario default --count 200 --seed 0 --out assets/cases/random.toml"
)
START = "start = { xyz = [0.33, -0.3, 0.93], yaw = 0.0 }\n"
GOAL = "goal = { xyz = [0.4, 0.11, 0.93], yaw = 0.0 }\n"


def case_text(*cases: str, top: str = 'scenario = "default"\n') -> str:
    return top + "".join(f"\n[[case]]\n{case}" for case in cases)


def good(name: str = "a") -> str:
    return f'name = "{name}"\n{START}{GOAL}'


# ------------------------------------------------------------------------ the shipped files


def test_lab_file_holds_the_lab_task_and_the_report_tables(default_scenario):
    cases = load_cases(CASES / "lab.toml").cases
    names = [case.name for case in cases]
    assert names == ["lab-default"] + [f"table2-{i:02d}" for i in range(1, 12)] + [
        f"table3-{i:02d}" for i in range(1, 8)
    ]
    assert cases[0].scenario == default_scenario
    assert {case.name for case in cases if case.expect} == {"table2-06", "table2-09"}
    assert all(case.expect in (None, "unreachable") for case in cases)
    assert all(case.note for case in cases)


def test_lab_file_decodes_the_report_matrices():
    lab = load_cases(CASES / "lab.toml")
    # Table 2 row 2: rotation [[-0.83907153, 0.54402111], [-0.54402111, -0.83907153]], i.e.
    # 10 rad, translation (0.44, -0.4, 0.93).
    row = lab.case("table2-02")
    assert row.start.xyz == (0.44, -0.4, 0.93)
    assert row.start.yaw == pytest.approx(10 - 4 * math.pi, abs=1e-7)
    # Table 2 row 8: its goal is [[0.40808206, 0.91294525], [-0.91294525, 0.40808206]].
    assert lab.case("table2-08").goal.yaw == pytest.approx(math.atan2(-0.91294525, 0.40808206))
    # Table 3 row 1: start [[0.79253398, -0.60982775], [0.60982775, 0.79253398]],
    # goal translation (0.4, 0.08729505, 0.93).
    row = lab.case("table3-01")
    assert row.start.yaw == pytest.approx(math.atan2(0.60982775, 0.79253398))
    assert row.goal.xyz == (0.4, 0.08729505, 0.93)
    starts = {case.start.xyz for case in lab.cases if case.name.startswith("table3")}
    assert starts == {(0.33, -0.4, 0.93)}


def test_obstacle_file_has_hard_cases_in_the_three_scenarios():
    cases = load_cases(CASES / "obstacles.toml").cases
    assert len(cases) >= 10
    assert {case.scenario.name for case in cases} == {"default", "tall_obstacle", "two_obstacles"}
    for case in cases:
        wall = next(o for o in case.scenario.obstacles if o.name == "wall")
        wall_y = wall.placement.xyz[1]
        assert case.start.xyz[1] < wall_y < case.goal.xyz[1], case.name  # across the wall
        assert abs(case.goal.yaw - case.start.yaw) <= 1.0 + 1e-12, case.name
    assert max(abs(case.goal.yaw - case.start.yaw) for case in cases) == pytest.approx(1.0)


def test_obstacle_cases_can_be_grasped_at_both_ends(assets_dir):
    scenes: dict[str, Scene] = {}
    for case in load_cases(CASES / "obstacles.toml").cases:
        if case.scenario.name not in scenes:
            scenes[case.scenario.name] = Scene(case.scenario, assets_dir)
        scene = scenes[case.scenario.name]
        for end, placement in (("start", case.start), ("goal", case.goal)):
            result = solve_grasp(scene, placement)
            assert result.ok, f"{case.name} {end}: {result.message}"


def test_new_scenarios_stand_on_the_table():
    tall = load_scenario(SCENARIOS / "tall_obstacle.toml")
    two = load_scenario(SCENARIOS / "two_obstacles.toml")
    default = load_scenario(SCENARIOS / "default.toml")
    for scenario in (tall, two):
        for obstacle in scenario.obstacles:
            bottom = obstacle.placement.xyz[2] - obstacle.size[2] / 2
            assert 0 < bottom - scenario.table_surface_z < 0.01, obstacle.name
    assert tall.obstacles[0].size[2] > default.obstacles[0].size[2]
    assert two.obstacles[0] == default.obstacles[0] and len(two.obstacles) == 2


def test_random_file_has_200_cases_in_the_default_region():
    case_file = load_cases(CASES / "random.toml")
    assert len(case_file.cases) == 200
    region = PlacementRegion()
    for case in case_file.cases:
        for placement in (case.start, case.goal):
            assert region.x[0] <= placement.xyz[0] <= region.x[1]
            assert region.y[0] <= placement.xyz[1] <= region.y[1]
            assert region.yaw[0] <= placement.yaw <= region.yaw[1]


def test_random_file_is_what_the_documented_command_writes(tmp_path):
    shipped = (CASES / "random.toml").read_text(encoding="utf-8")
    assert RANDOM_COMMAND in shipped.splitlines()[4]
    out = tmp_path / "random.toml"
    argv = RANDOM_COMMAND.split()[1:]
    argv[argv.index("--out") + 1] = str(out)
    assert main(argv) == 0
    produced = out.read_text(encoding="utf-8")
    assert produced.replace(str(out.resolve()), "assets/cases/random.toml") == shipped


def test_a_goal_region_of_its_own_is_said_in_the_header_and_rewritten_exactly(tmp_path):
    """baxter.toml: the goal's y range differs from the start's, grasps unchecked."""
    shipped = (CASES / "baxter.toml").read_text(encoding="utf-8")
    command = shipped.splitlines()[4].removeprefix("#   ")
    assert command.startswith("workbench cases random ") and "--goal-y" in command
    assert "start y in [-0.25, -0.15], goal y in [0.15, 0.25]" in shipped.splitlines()[1]
    out = tmp_path / "baxter.toml"
    argv = command.split()[1:]
    argv[argv.index("--out") + 1] = str(out)
    assert main(argv) == 0
    produced = out.read_text(encoding="utf-8")
    assert produced.replace(str(out.resolve()), "assets/cases/baxter.toml") == shipped


# ------------------------------------------------------------------------ reading


def test_cases_keep_unset_placements_and_take_their_own_scenario(tmp_path):
    path = tmp_path / "cases.toml"
    path.write_text(
        case_text(
            'name = "own"\nscenario = "two_obstacles"\n',
            'name = "moved"\ngoal = { xyz = [0.45, 0.2, 0.93], yaw = 0.5 }\n',
        ),
        encoding="utf-8",
    )
    own, moved = load_cases(path).cases
    assert own.scenario == load_scenario(SCENARIOS / "two_obstacles.toml")
    assert own.expect is None and own.note is None
    default = load_scenario(SCENARIOS / "default.toml")
    assert moved.start == default.cube_start
    assert moved.goal == Placement((0.45, 0.2, 0.93), 0.5)
    assert moved.scenario.obstacles == default.obstacles


def test_scenario_paths_are_relative_to_the_case_file(tmp_path):
    (tmp_path / "scenes").mkdir()
    text = scenario_to_toml(load_scenario(SCENARIOS / "default.toml")).replace(
        'name = "default"', 'name = "copy"'
    )
    (tmp_path / "scenes" / "copy.toml").write_text(text, encoding="utf-8")
    (tmp_path / "nested").mkdir()
    path = tmp_path / "nested" / "cases.toml"
    path.write_text(case_text(good(), top='scenario = "../scenes/copy.toml"\n'), encoding="utf-8")
    (case,) = load_cases(path).cases
    assert case.scenario.name == "copy"
    assert scenario_path("default", tmp_path) == SCENARIOS / "default.toml"
    assert scenario_path("x.toml", tmp_path) == tmp_path / "x.toml"


BAD_CASE_FILES = [
    pytest.param(case_text(good(), top="colour = 1\n"), "colour", "unknown key", id="top-key"),
    pytest.param(
        case_text(good(), good("b") + "colour = 1\n"), 'case[1] "b".colour', "unknown key", id="key"
    ),
    pytest.param(case_text(START + GOAL), "case[0].name", "is missing", id="no-name"),
    pytest.param(case_text(f"name = 3\n{START}"), "case[0].name", "non-empty string", id="name"),
    pytest.param(
        case_text(good(), good("b"), good("a")),
        'case[2] "a".name',
        "also the name of case[0]",
        id="duplicate-name",
    ),
    pytest.param(
        case_text('name = "a"\nstart = { xyz = [0.33, -0.3, 0.93], yaw = "0" }\n'),
        'case[0] "a".start.yaw',
        "must be a number",
        id="string-for-number",
    ),
    pytest.param(
        case_text('name = "a"\ngoal = { xyz = [0.4, 0.11] }\n'),
        'case[0] "a".goal.xyz',
        "list of 3 numbers",
        id="short-xyz",
    ),
    pytest.param(
        case_text('name = "a"\nstart = { xyz = [0.33, -0.3, 0.93], yaw = nan }\n'),
        'case[0] "a".start.yaw',
        "must be finite",
        id="nan",
    ),
    pytest.param(
        case_text('name = "a"\nstart = { xyz = [0.33, -0.3, 0.93], turn = 1.0 }\n'),
        'case[0] "a".start.turn',
        "unknown key",
        id="placement-key",
    ),
    pytest.param(
        case_text(good(), 'name = "b"\nstart = { xyz = [0.05, -0.3, 0.93] }\n'),
        'case[1] "b".start',
        "not over the table top",
        id="off-the-table",
    ),
    pytest.param(
        case_text('name = "a"\ngoal = { xyz = [0.4, 0.11, 1.0] }\n'),
        'case[0] "a".goal',
        "does not rest on the table",
        id="floating",
    ),
    pytest.param(
        case_text('name = "a"\ngoal = { xyz = [0.43, -0.1, 0.93] }\n'),
        'case[0] "a".goal',
        "overlaps obstacle 'wall'",
        id="in-the-wall",
    ),
    pytest.param(
        # Clear of the lab's wall, but inside the post of two_obstacles.
        case_text('name = "a"\nscenario = "two_obstacles"\ngoal = { xyz = [0.5, 0.04, 0.93] }\n'),
        'case[0] "a".goal',
        "overlaps obstacle 'post'",
        id="in-the-case-scenario-post",
    ),
    pytest.param(
        case_text(good(), top='scenario = "nowhere"\n'),
        "scenario",
        "no scenario named 'nowhere'",
        id="unknown-scenario",
    ),
    pytest.param(
        case_text(good() + 'scenario = "missing.toml"\n'),
        'case[0] "a".scenario',
        "cannot be read",
        id="missing-scenario-file",
    ),
    pytest.param(case_text(good(), top=""), 'case[0] "a".scenario', "is missing", id="no-scenario"),
    pytest.param('scenario = "default"\n', "case", "at least one", id="no-cases"),
    pytest.param('scenario = "default"\ncase = 3\n', "case", "at least one", id="case-not-array"),
    pytest.param(
        case_text(good() + 'expect = "Does not work!"\n'),
        'case[0] "a".expect',
        "lowercase word",
        id="bad-expect",
    ),
    pytest.param(
        case_text(good() + 'note = ""\n'), 'case[0] "a".note', "non-empty string", id="empty-note"
    ),
    pytest.param(case_text(good()) + "[[case]\n", "file", "not valid TOML", id="bad-toml"),
]


@pytest.mark.parametrize(("text", "field", "problem"), BAD_CASE_FILES)
def test_bad_case_file_names_file_case_and_field(tmp_path, text, field, problem):
    path = tmp_path / "cases.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ScenarioError) as caught:
        load_cases(path)
    error = caught.value
    assert (error.source, error.field) == (str(path), field), str(error)
    assert problem in error.problem, str(error)


def test_a_broken_scenario_is_reported_through_the_case_file(tmp_path):
    broken = tmp_path / "broken.toml"
    broken.write_text("name = 3\n", encoding="utf-8")
    path = tmp_path / "cases.toml"
    path.write_text(case_text(good(), top='scenario = "broken.toml"\n'), encoding="utf-8")
    with pytest.raises(ScenarioError) as caught:
        load_cases(path)
    assert (caught.value.source, caught.value.field) == (str(path), "scenario")
    assert str(broken) in caught.value.problem  # and the scenario's own error names its file


def test_missing_case_file_is_named(tmp_path):
    with pytest.raises(ScenarioError) as caught:
        load_cases(tmp_path / "none.toml")
    assert caught.value.field == "file" and "cannot be read" in caught.value.problem


def test_unknown_case_name_is_a_key_error():
    with pytest.raises(KeyError, match="no case named 'nope'"):
        load_cases(CASES / "lab.toml").case("nope")


# ------------------------------------------------------------------------ writing


@pytest.mark.parametrize("name", ["lab.toml", "obstacles.toml"])
def test_shipped_files_round_trip(tmp_path, name):
    cases = load_cases(CASES / name).cases
    path = save_cases(cases, tmp_path / name, header="copied\nfor a test")
    text = path.read_text(encoding="utf-8")
    assert text.startswith("# copied\n# for a test\n\nscenario = ")
    again = load_cases(path).cases
    assert again == cases
    assert (
        save_cases(again, tmp_path / "again.toml").read_text(encoding="utf-8")
        == (text.split("\n\n", 1)[1])
    )


def test_writing_refers_to_scenario_files_relative_to_the_case_file(tmp_path):
    default = load_scenario(SCENARIOS / "default.toml")
    local = tmp_path / "scenes" / "mine.toml"
    local.parent.mkdir()
    local.write_text(scenario_to_toml(default).replace('"default"', '"mine"'), encoding="utf-8")
    mine = load_scenario(local)
    cases = [
        Case("a", default, note='says "hi"\nand more'),
        Case("b", mine, expect="collision"),
        Case("c", mine.replace(cube_goal=Placement((0.45, 0.2, 0.93), 0.1))),
    ]
    (tmp_path / "out").mkdir()
    path = save_cases(cases, tmp_path / "out" / "cases.toml")
    text = path.read_text(encoding="utf-8")
    assert 'scenario = "../scenes/mine.toml"' in text.splitlines()[0]
    assert 'scenario = "default"' in text
    assert load_cases(path).cases == tuple(cases)


def test_writing_refuses_scenarios_that_are_not_their_files(tmp_path):
    default = load_scenario(SCENARIOS / "default.toml")
    edited = default.replace(obstacles=())
    with pytest.raises(ValueError, match="differs from"):
        save_cases([Case("a", edited)], tmp_path / "cases.toml")
    in_memory = dataclasses.replace(default, source="<scenario>")
    with pytest.raises(ValueError, match="not loaded from a file"):
        save_cases([Case("a", in_memory)], tmp_path / "cases.toml")
    with pytest.raises(ValueError, match="unique"):
        save_cases([Case("a", default), Case("a", default)], tmp_path / "cases.toml")
    assert not list(tmp_path.iterdir())


# ------------------------------------------------------------------------ random cases


def test_random_cases_are_deterministic_for_a_seed(default_scenario):
    first = random_cases(default_scenario, 20, np.random.default_rng(7))
    again = random_cases(default_scenario, 20, np.random.default_rng(7))
    other = random_cases(default_scenario, 20, np.random.default_rng(8))
    assert first == again
    assert [c.start for c in first] != [c.start for c in other]
    assert [c.name for c in first] == [f"random-{i:03d}" for i in range(20)]
    assert len({c.start for c in first} | {c.goal for c in first}) == 40  # independent draws


def test_random_placements_never_overlap_obstacles():
    scenario = load_scenario(SCENARIOS / "two_obstacles.toml")
    # A region around both obstacles: most draws land on them and must be redrawn.
    region = PlacementRegion(x=(0.3, 0.6), y=(-0.25, 0.1), yaw=(-0.8, 0.8))
    cases = random_cases(scenario, 150, np.random.default_rng(0), region)
    placements = [p for case in cases for p in (case.start, case.goal)]
    for placement in placements:
        assert placement.xyz[2] == pytest.approx(scenario.cube_rest_z, abs=1e-4)
        for obstacle in scenario.obstacles:
            assert not _footprints_overlap(placement, obstacle), (placement, obstacle.name)
    # Close calls happen, so the check above is not vacuous: some cubes are within 2 cm of
    # the wall's faces (its y extent is [-0.115, -0.085]).
    assert any(0.05 < abs(p.xyz[1] + 0.1) < 0.085 + 0.02 for p in placements)


def _footprints_overlap(cube: Placement, obstacle) -> bool:
    """Separating-axis test of the two rectangles seen from above (their heights overlap)."""

    def corners(center, size, yaw):
        c, s = math.cos(yaw), math.sin(yaw)
        half = np.array(size[:2]) / 2
        local = np.array([[sx * half[0], sy * half[1]] for sx in (-1, 1) for sy in (-1, 1)])
        return local @ np.array([[c, s], [-s, c]]) + np.array(center[:2])

    a = corners(cube.xyz, Box().size, cube.yaw)
    b = corners(obstacle.placement.xyz, obstacle.size, obstacle.placement.yaw)
    for yaw in (cube.yaw, obstacle.placement.yaw):
        for axis in ([math.cos(yaw), math.sin(yaw)], [-math.sin(yaw), math.cos(yaw)]):
            pa, pb = a @ axis, b @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


def test_random_placement_gives_up_on_a_region_inside_an_obstacle(default_scenario):
    inside_the_wall = PlacementRegion(x=(0.4, 0.45), y=(-0.1, -0.1), yaw=(0.0, 0.0))
    with pytest.raises(ValueError, match="no valid cube placement"):
        random_placement(default_scenario, np.random.default_rng(0), inside_the_wall, 50)
    with pytest.raises(ValueError, match="low <= high"):
        PlacementRegion(x=(0.6, 0.2))


def test_random_command_records_a_non_default_region(tmp_path, capsys):
    out = tmp_path / "r.toml"
    code = main(
        ["cases", "random", "--scenario", "tall_obstacle", "--count", "3", "--seed", "5"]
        + ["--out", str(out), "--x", "0.3", "0.5", "--prefix", "tall"]
    )
    assert code == 0
    text = out.read_text(encoding="utf-8")
    assert "--scenario tall_obstacle --count 3 --seed 5" in text
    assert "--prefix tall --x 0.3 0.5" in text
    cases = load_cases(out).cases
    assert [c.name for c in cases] == ["tall-000", "tall-001", "tall-002"]
    assert all(0.3 <= c.start.xyz[0] <= 0.5 for c in cases)
    assert cases[0].scenario.name == "tall_obstacle"
    assert (
        main(
            ["cases", "random", "--scenario", "nowhere", "--count", "3", "--seed", "0"]
            + [
                "--out",
                str(tmp_path / "x.toml"),
            ]
        )
        == EXIT_USAGE
    )
    assert "nowhere" in capsys.readouterr().err
