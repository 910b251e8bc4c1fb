"""Scenarios: where the robot, the table, the obstacles and the cube are.

A scenario is a small TOML file (see `assets/scenarios/default.toml`)::

    name = "default"
    seed = 0

    [robot]
    profile = "nextage"       # a robot profile in assets/robots/ (default: nextage), or the
                              # path of a profile file (.toml), relative to this file
    base = { xyz = [0.0, 0.0, 0.85], yaw = 0.0 }   # default: the profile's

    [table]
    placement = { xyz = [0.8, 0.0, 0.0], yaw = -1.5707963267948966 }

    [[obstacle]]
    name = "wall"
    size = [0.3, 0.03, 0.12]
    placement = { xyz = [0.43, -0.1, 0.94], yaw = 0.0 }

    [cube]
    size = [0.1, 0.1, 0.1]    # the box to carry: edges (m), default the lab's 10 cm cube
    mass = 0.14               # kg, default the lab's cube's
    start = { xyz = [0.33, -0.3, 0.93], yaw = 0.0 }
    goal = { xyz = [0.4, 0.11, 0.93], yaw = 0.0 }

The box (called the cube, as the lab's is one) is held by two hooks at the centres of its
faces across its y axis (`Box.hooks`); a robot with long arms and wide grippers carries a
box that suits it. Placements in files are a position and a yaw about the vertical: the robot, the
table, the obstacles and the cube all stand upright. Loading checks everything and
raises `ScenarioError` naming the file, the field and the problem, so that a bad file
never reaches the planner.

Words, the same in every module: a *placement* is where a body is, a `pin.SE3` (a
`Placement` in files: xyz and yaw, upright), or the same as a 7-array in pinocchio's
layout x, y, z, qx, qy, qz, qw (`pin.SE3ToXYZQUAT`), called *xyzquat*; a *pose* is the
planner's cube as a 4-array x, y, z, yaw (upright: workbench/planner.py searches over
them); a *configuration* is the robot's q.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from workbench.files import write_text_atomically
from workbench.placement import Placement
from workbench.robot import DEFAULT_PROFILE, is_profile_path, load_profile, profile_names
from workbench.toml_fields import ScenarioError, TomlFields

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

# The lab's table (table_tallerscaled.urdf): the scenario checks placements against it, the
# scene builds its collision box from it. tests/test_scenario.py checks that the file agrees.
TABLE_TOP_SIZE = (2.099, 1.4, 0.07)
"""Table top box edges (x, y, z) in the table's own frame (m)."""
TABLE_TOP_CENTER_Z = 0.84
"""Height of the table top's centre above the table placement (m)."""
CUBE_REST_GAP = 0.005
"""The lab's cube rests 5 mm above the table top (centre at 0.93 m, surface at 0.875 m)."""
CUBE_REST_TOLERANCE = 0.01
"""How far (m) a cube's centre may be from its resting height and still count as resting."""


@dataclass(frozen=True)
class Box:
    """The box to carry: edge lengths (m, along its own x, y, z) and mass (kg). The default
    is the lab's cube (cube_small.urdf: 10 cm, 0.14 kg)."""

    size: tuple[float, float, float] = (0.1, 0.1, 0.1)
    mass: float = 0.14

    def hooks(self) -> tuple[pin.SE3, pin.SE3]:
        """The left and right hooks in the box's frame: at the centres of its +y and -y
        faces, each with its +y axis out of its face and its z axis up (the right one is
        the left one turned by a half turn about z). The robot profile says where each
        hand frame holds its hook (`robot.Hand.grasp`)."""
        half = self.size[1] / 2
        left = pin.SE3(np.eye(3), np.array([0.0, half, 0.0]))
        right = pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, math.pi), np.array([0.0, -half, 0.0]))
        return left, right


@dataclass(frozen=True)
class Obstacle:
    """A box obstacle: full edge lengths (m) and the placement of its centre."""

    name: str
    size: tuple[float, float, float]
    placement: Placement


@dataclass(frozen=True)
class Scenario:
    """Everything that defines one task. Immutable: change it with `dataclasses.replace`."""

    name: str
    robot_base: Placement
    table: Placement
    cube_start: Placement
    cube_goal: Placement
    obstacles: tuple[Obstacle, ...] = ()
    seed: int = 0
    robot: str = "nextage"
    """The robot profile (`workbench.robot`: a name in assets/robots/, or a profile file's
    absolute path)."""
    cube: Box = Box()
    source: str = field(default="<scenario>", compare=False)

    @property
    def table_top(self) -> pin.SE3:
        """The placement of the table top box's centre (edges `TABLE_TOP_SIZE`)."""
        return self.table.se3() * pin.SE3(np.eye(3), np.array([0.0, 0.0, TABLE_TOP_CENTER_Z]))

    @property
    def table_surface_z(self) -> float:
        return self.table.xyz[2] + TABLE_TOP_CENTER_Z + TABLE_TOP_SIZE[2] / 2

    @property
    def cube_rest_z(self) -> float:
        """Height of the cube's centre when it rests on the table."""
        return self.table_surface_z + self.cube.size[2] / 2 + CUBE_REST_GAP

    def world_key(self) -> tuple:
        """What a `Scene` is built from: the robot and its base, the table, the obstacles
        and the box (its size and hooks), not the box's placements, the name or the seed.
        Scenarios with the same key share one Scene's models (`Scene.for_scenario`)."""
        return (self.robot, self.robot_base, self.table, self.obstacles, self.cube)

    def replace(self, **changes) -> Scenario:
        """A copy with some fields changed, validated."""
        scenario = dataclasses.replace(self, **changes)
        validate_scenario(scenario)
        return scenario


# ---------------------------------------------------------------------------- loading


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file."""
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise ScenarioError(source, "file", f"cannot be read ({error.strerror or error})") from None
    except UnicodeDecodeError as error:
        raise ScenarioError(source, "file", f"is not UTF-8 text ({error.reason})") from None
    return scenario_from_toml(text, source=source, default_name=path.stem)


def scenario_from_toml(
    text: str, source: str = "<scenario>", default_name: str = "scenario"
) -> Scenario:
    """Parse and validate a scenario's TOML text (`source` names it in errors)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError(source, "file", f"is not valid TOML ({error})") from None
    return scenario_from_dict(data, source=source, default_name=default_name)


def scenario_from_dict(data: dict, source: str = "<scenario>", default_name: str = "scenario"):
    """Build and validate a Scenario from parsed TOML (the format in this module's docstring)."""
    reader = TomlFields(source)
    reader.keys(
        data, "", required={"table", "cube"}, optional={"name", "seed", "obstacle", "robot"}
    )
    name = reader.string(data.get("name", default_name), "name")
    seed = reader.integer(data.get("seed", 0), "seed")
    robot = reader.table(data.get("robot", {}), "robot")
    reader.keys(robot, "robot", required=set(), optional={"profile", "base"})
    profile_name = reader.string(robot.get("profile", DEFAULT_PROFILE), "robot.profile")
    if is_profile_path(profile_name):  # a file of the user's, relative to the scenario
        folder = Path(source).parent if Path(source).is_file() else Path.cwd()
        profile_name = str((folder / Path(profile_name).expanduser()).resolve())
        if not Path(profile_name).is_file():
            reader.fail("robot.profile", f"no robot profile file {profile_name}")
    elif profile_name not in profile_names():
        known = ", ".join(profile_names())
        reader.fail("robot.profile", f"no robot profile named {profile_name!r} (known: {known})")
    profile = load_profile(profile_name)
    table = reader.table(data["table"], "table")
    reader.keys(table, "table", required={"placement"})
    cube = reader.table(data["cube"], "cube")
    reader.keys(cube, "cube", required={"start", "goal"}, optional={"size", "mass"})
    box = Box(
        size=reader.vector3(cube["size"], "cube.size") if "size" in cube else Box().size,
        mass=reader.number(cube.get("mass", Box().mass), "cube.mass"),
    )
    obstacles = []
    raw_obstacles = data.get("obstacle", [])
    if not isinstance(raw_obstacles, list):
        raise ScenarioError(source, "obstacle", "must be an array of tables ([[obstacle]])")
    for index, raw in enumerate(raw_obstacles):
        where = f"obstacle[{index}]"
        raw = reader.table(raw, where)
        reader.keys(raw, where, required={"size", "placement"}, optional={"name"})
        obstacles.append(
            Obstacle(
                name=reader.string(raw.get("name", f"obstacle{index}"), f"{where}.name"),
                size=reader.vector3(raw["size"], f"{where}.size"),
                placement=reader.placement(raw["placement"], f"{where}.placement"),
            )
        )
    scenario = Scenario(
        name=name,
        seed=seed,
        robot=profile_name,
        cube=box,
        robot_base=(
            reader.placement(robot["base"], "robot.base") if "base" in robot else profile.base
        ),
        table=reader.placement(table["placement"], "table.placement"),
        cube_start=reader.placement(cube["start"], "cube.start"),
        cube_goal=reader.placement(cube["goal"], "cube.goal"),
        obstacles=tuple(obstacles),
        source=source,
    )
    validate_scenario(scenario)
    return scenario


def placement_from_dict(data: object, source: str, field_name: str) -> Placement:
    """Parse one `{ xyz = [...], yaw = ... }` table (used by case files too)."""
    return TomlFields(source).placement(data, field_name)


# ---------------------------------------------------------------------------- validation


def validate_scenario(scenario: Scenario) -> None:
    """Raise ScenarioError unless the scenario is physically sensible.

    Checks numbers are finite, obstacle and box sizes and the box's mass positive, names
    unique, and that the cube's start and goal rest on the table top without overlapping
    any obstacle.
    """
    source = scenario.source
    if not all(math.isfinite(s) and s > 0 for s in scenario.cube.size):
        raise ScenarioError(source, "cube.size", f"must be positive, got {scenario.cube.size}")
    if not (math.isfinite(scenario.cube.mass) and scenario.cube.mass > 0):
        raise ScenarioError(source, "cube.mass", f"must be positive, got {scenario.cube.mass}")
    for name in ("robot_base", "table", "cube_start", "cube_goal"):
        _check_finite(getattr(scenario, name), source, _field_name(name))
    names = set()
    for index, obstacle in enumerate(scenario.obstacles):
        where = f"obstacle[{index}]"
        _check_finite(obstacle.placement, source, f"{where}.placement")
        if not all(math.isfinite(s) and s > 0 for s in obstacle.size):
            raise ScenarioError(source, f"{where}.size", f"must be positive, got {obstacle.size}")
        if obstacle.name in names:
            raise ScenarioError(source, f"{where}.name", f"{obstacle.name!r} is used twice")
        names.add(obstacle.name)
    for name in ("cube_start", "cube_goal"):
        problem = cube_placement_problem(scenario, getattr(scenario, name))
        if problem:
            raise ScenarioError(source, _field_name(name), problem)


def cube_placement_problem(scenario: Scenario, cube: Placement) -> str | None:
    """Why the cube cannot rest at `cube` in this scenario, or None when it can."""
    if not all(math.isfinite(v) for v in (*cube.xyz, cube.yaw)):
        return f"must be finite, got xyz={cube.xyz}, yaw={cube.yaw}"
    rest_z = scenario.cube_rest_z
    if abs(cube.xyz[2] - rest_z) > CUBE_REST_TOLERANCE:
        return (
            f"the cube does not rest on the table: its centre is at z={cube.xyz[2]:.3f} m, "
            f"resting height is {rest_z:.3f} m"
        )
    if not _cube_on_table_top(scenario.table, cube, scenario.cube.size):
        return f"the cube at xy=({cube.xyz[0]:.3f}, {cube.xyz[1]:.3f}) is not over the table top"
    for obstacle in scenario.obstacles:
        if boxes_overlap(scenario.cube.size, cube.se3(), obstacle.size, obstacle.placement.se3()):
            return f"the cube overlaps obstacle {obstacle.name!r}"
    return None


def boxes_overlap(size_a, placement_a: pin.SE3, size_b, placement_b: pin.SE3) -> bool:
    """Whether two boxes (full edge lengths, centre placements) intersect."""
    request, result = coal.CollisionRequest(), coal.CollisionResult()
    return bool(
        coal.collide(
            coal.Box(*size_a),
            _transform(placement_a),
            coal.Box(*size_b),
            _transform(placement_b),
            request,
            result,
        )
    )


def _transform(placement: pin.SE3) -> coal.Transform3s:
    return coal.Transform3s(placement.rotation, placement.translation)


def _cube_on_table_top(table: Placement, cube: Placement, size) -> bool:
    half = np.array(size[:2]) / 2
    corners = np.array([[sx * half[0], sy * half[1], 0.0] for sx in (-1, 1) for sy in (-1, 1)])
    in_table = table.se3().inverse() * cube.se3()
    points = corners @ in_table.rotation.T + in_table.translation
    limits = np.array(TABLE_TOP_SIZE[:2]) / 2
    return bool(np.all(np.abs(points[:, :2]) <= limits))


def _check_finite(placement: Placement, source: str, where: str):
    if not all(math.isfinite(v) for v in (*placement.xyz, placement.yaw)):
        raise ScenarioError(source, where, f"must be finite, got {placement}")


def _field_name(attribute: str) -> str:
    return {
        "robot_base": "robot.base",
        "table": "table.placement",
        "cube_start": "cube.start",
        "cube_goal": "cube.goal",
    }[attribute]


# ---------------------------------------------------------------------------- saving


def scenario_to_toml(scenario: Scenario) -> str:
    """The TOML text of a scenario; `scenario_from_dict(tomllib.loads(text))` gives it back."""

    lines = [
        f"name = {toml_string(scenario.name)}",
        f"seed = {scenario.seed}",
        "",
        "[robot]",
        f"profile = {toml_string(scenario.robot)}",
        f"base = {placement_to_toml(scenario.robot_base)}",
        "",
        "[table]",
        f"placement = {placement_to_toml(scenario.table)}",
        "",
        "[cube]",
        f"size = [{', '.join(repr(float(v)) for v in scenario.cube.size)}]",
        f"mass = {float(scenario.cube.mass)!r}",
        f"start = {placement_to_toml(scenario.cube_start)}",
        f"goal = {placement_to_toml(scenario.cube_goal)}",
    ]
    for obstacle in scenario.obstacles:
        lines += [
            "",
            "[[obstacle]]",
            f"name = {toml_string(obstacle.name)}",
            f"size = [{', '.join(repr(float(v)) for v in obstacle.size)}]",
            f"placement = {placement_to_toml(obstacle.placement)}",
        ]
    return "\n".join(lines) + "\n"


def save_scenario(scenario: Scenario, path: str | Path) -> Path:
    """Validate and write a scenario file (atomically: a crash never leaves half a file)."""
    validate_scenario(scenario)
    return write_text_atomically(path, scenario_to_toml(scenario))


def placement_to_toml(placement: Placement) -> str:
    """A placement as the inline TOML table the files use (exact floats)."""
    xyz = ", ".join(repr(float(v)) for v in placement.xyz)
    return f"{{ xyz = [{xyz}], yaw = {float(placement.yaw)!r} }}"


def toml_string(text: str) -> str:
    """A TOML basic string holding `text`."""
    # A JSON string is a valid TOML basic string, once DEL is escaped too.
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")
