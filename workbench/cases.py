"""Case files: named start and goal placements of the cube, for benchmarks and tests.

A case file (TOML) points at a scenario and lists cases that move the cube's start and
goal in it::

    scenario = "default"      # a name in assets/scenarios/, or a path relative to this file

    [[case]]
    name = "lab-default"
    start = { xyz = [0.33, -0.3, 0.93], yaw = 0.0 }
    goal = { xyz = [0.4, 0.11, 0.93], yaw = 0.0 }
    scenario = "two_obstacles"   # optional: this case's own scenario
    expect = "unreachable"       # optional: the reason this case is meant to fail with
    note = "report, Table 2"     # optional: a sentence for people

A scenario reference that ends in ``.toml`` or contains a ``/`` is a path; anything else
is the name of a file in the project's ``assets/scenarios/``. A case without ``start`` or
``goal`` keeps its scenario's. Loading checks everything, as scenario files do: errors are
`ScenarioError`s naming the case file, the case (index and name) and the field, and a
placement that does not rest on the table or overlaps an obstacle is an error at load
time, not a failure deep inside a benchmark.

`random_cases` draws placements for benchmarks; ``workbench cases random ...``
(`write_random_cases`) writes them to a file whose first lines say how to regenerate it.
"""

from __future__ import annotations

import collections
import dataclasses
import json
import math
import os
import re
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from workbench.files import PROJECT_ASSETS, PROJECT_DIR, write_text_atomically
from workbench.scenario import (
    Placement,
    Scenario,
    ScenarioError,
    cube_placement_problem,
    load_scenario,
    placement_from_dict,
    placement_to_toml,
    toml_string,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

SCENARIOS_DIR = PROJECT_ASSETS / "scenarios"
"""Where scenario names resolve: ``name`` -> ``SCENARIOS_DIR / f"{name}.toml"``."""
RANDOM_DIGITS = 4
"""Random placements are rounded to 0.1 mm and 0.1 mrad: readable files, exact reloads."""

_EXPECT = re.compile(r"[a-z][a-z_]*")
_CASE_KEYS = {"name", "start", "goal", "scenario", "expect", "note"}
_FILE_KEYS = {"scenario", "case"}


@dataclass(frozen=True)
class Case:
    """One planning task: a scenario whose cube start and goal are this case's."""

    name: str
    scenario: Scenario
    expect: str | None = None
    """None when the case should succeed; else the `reason` it is meant to fail with."""
    note: str | None = None

    @property
    def start(self) -> Placement:
        return self.scenario.cube_start

    @property
    def goal(self) -> Placement:
        return self.scenario.cube_goal


@dataclass(frozen=True)
class CaseFile:
    """The cases of one file, in file order (names are unique)."""

    path: Path
    cases: tuple[Case, ...]

    def case(self, name: str) -> Case:
        """The case called `name` (KeyError naming the file when there is none)."""
        for case in self.cases:
            if case.name == name:
                return case
        raise KeyError(f"{self.path}: no case named {name!r}")


@dataclass(frozen=True)
class PlacementRegion:
    """Where `random_cases` puts the cube: ranges (low, high) of x, y (m) and yaw (rad).

    The default is the part of the table in front of the robot that its arms can plausibly
    reach with both hands; grasps are not checked, since which ones fail is what a
    benchmark over random cases measures."""

    x: tuple[float, float] = (0.2, 0.6)
    y: tuple[float, float] = (-0.5, 0.5)
    yaw: tuple[float, float] = (-0.8, 0.8)

    def __post_init__(self):
        for name in ("x", "y", "yaw"):
            low, high = getattr(self, name)
            if not (math.isfinite(low) and math.isfinite(high) and low <= high):
                raise ValueError(f"region {name} must be finite with low <= high, got {low, high}")


# ---------------------------------------------------------------------------- loading


def scenario_path(reference: str, relative_to: str | Path) -> Path:
    """The file a scenario reference names: a path (it ends in .toml or contains a /)
    relative to the folder `relative_to`, else a name in `SCENARIOS_DIR`."""
    if reference.endswith(".toml") or "/" in reference:
        return Path(relative_to) / reference
    return SCENARIOS_DIR / f"{reference}.toml"


def load_cases(path: str | Path) -> CaseFile:
    """Read and validate a case file (the format in this module's docstring)."""
    path = Path(path)
    source = str(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise ScenarioError(source, "file", f"cannot be read ({error.strerror or error})") from None
    except UnicodeDecodeError as error:
        raise ScenarioError(source, "file", f"is not UTF-8 text ({error.reason})") from None
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError(source, "file", f"is not valid TOML ({error})") from None
    return _CaseReader(path).read(data)


class _CaseReader:
    """Reads one case file; loads each scenario file it references once."""

    def __init__(self, path: Path):
        self.path = path
        self.source = str(path)
        self.scenarios: dict[Path, Scenario] = {}

    def fail(self, field_name: str, problem: str):
        raise ScenarioError(self.source, field_name, problem)

    def read(self, data: dict) -> CaseFile:
        self.check_keys(data, "", _FILE_KEYS)
        default = None
        if "scenario" in data:
            default = self.scenario(data["scenario"], "scenario")
        raw_cases = data.get("case")
        if not isinstance(raw_cases, list) or not raw_cases:
            self.fail("case", "needs at least one [[case]] table")
        cases: list[Case] = []
        first_index: dict[str, int] = {}
        for index, raw in enumerate(raw_cases):
            case = self.case(raw, index, default)
            if case.name in first_index:
                self.fail(
                    f"{self.where(index, case.name)}.name",
                    f"{case.name!r} is also the name of case[{first_index[case.name]}]",
                )
            first_index[case.name] = index
            cases.append(case)
        return CaseFile(self.path, tuple(cases))

    def case(self, raw: object, index: int, default: Scenario | None) -> Case:
        if not isinstance(raw, dict):
            self.fail(f"case[{index}]", f"must be a table, got {type(raw).__name__}")
        name = self.text(raw.get("name"), f"case[{index}].name")
        where = self.where(index, name)
        self.check_keys(raw, where, _CASE_KEYS)
        if "scenario" in raw:
            scenario = self.scenario(raw["scenario"], f"{where}.scenario")
        elif default is not None:
            scenario = default
        else:
            self.fail(f"{where}.scenario", "is missing (and the file names no scenario)")
        placements = {}
        for key, attribute in (("start", "cube_start"), ("goal", "cube_goal")):
            if key not in raw:
                continue
            placement = placement_from_dict(raw[key], self.source, f"{where}.{key}")
            problem = cube_placement_problem(scenario, placement)
            if problem:
                self.fail(f"{where}.{key}", f"{problem} (scenario {scenario.source})")
            placements[attribute] = placement
        expect = raw.get("expect")
        if expect is not None and not (isinstance(expect, str) and _EXPECT.fullmatch(expect)):
            self.fail(
                f"{where}.expect",
                f"must be a lowercase word naming a failure reason, got {expect!r}",
            )
        note = raw.get("note")
        if note is not None:
            note = self.text(note, f"{where}.note")
        return Case(name, scenario.replace(**placements), expect, note)

    def scenario(self, reference: object, field_name: str) -> Scenario:
        reference = self.text(reference, field_name)
        path = scenario_path(reference, self.path.parent)
        key = path.resolve()
        if key not in self.scenarios:
            if path.parent == SCENARIOS_DIR and not path.is_file():
                known = ", ".join(sorted(p.stem for p in SCENARIOS_DIR.glob("*.toml")))
                self.fail(field_name, f"no scenario named {reference!r} (known: {known})")
            try:
                self.scenarios[key] = load_scenario(path)
            except ScenarioError as error:
                self.fail(field_name, f"scenario {reference!r} cannot be used: {error}")
        return self.scenarios[key]

    def check_keys(self, data: dict, where: str, allowed: set):
        prefix = f"{where}." if where else ""
        for key in data:
            if key not in allowed:
                known = ", ".join(sorted(allowed))
                self.fail(f"{prefix}{key}", f"unknown key (expected one of: {known})")

    def text(self, value: object, field_name: str) -> str:
        if value is None:
            self.fail(field_name, "is missing")
        if not isinstance(value, str) or not value.strip():
            self.fail(field_name, f"must be a non-empty string, got {value!r}")
        return value

    @staticmethod
    def where(index: int, name: str) -> str:
        return f"case[{index}] {json.dumps(name)}"


# ---------------------------------------------------------------------------- writing


def cases_to_toml(cases: Sequence[Case], path: str | Path, header: str = "") -> str:
    """The text of a case file at `path` holding `cases`; `load_cases` gives them back.

    Each case's scenario is written as a reference to the file it was loaded from (a name
    for the project's scenarios, else a path relative to `path`): the most common one at
    the top, the others per case. A scenario that was not loaded from a file, or that
    differs from its file in more than the cube's start and goal, raises ValueError:
    save it first. `header` becomes comment lines at the top."""
    if not cases:
        raise ValueError("a case file needs at least one case")
    directory = Path(path).parent
    files: dict[str, Scenario] = {}
    references = [_reference(case, directory, files) for case in cases]
    names = [case.name for case in cases]
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates:
        raise ValueError(f"case names must be unique: {', '.join(duplicates)} repeat")
    common = collections.Counter(references).most_common(1)[0][0]
    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    lines += [""] if lines else []
    lines += [f"scenario = {toml_string(common)}"]
    for case, reference in zip(cases, references):
        lines += ["", "[[case]]", f"name = {toml_string(case.name)}"]
        if reference != common:
            lines.append(f"scenario = {toml_string(reference)}")
        lines += [
            f"start = {placement_to_toml(case.start)}",
            f"goal = {placement_to_toml(case.goal)}",
        ]
        if case.expect is not None:
            lines.append(f"expect = {toml_string(case.expect)}")
        if case.note is not None:
            lines.append(f"note = {toml_string(case.note)}")
    return "\n".join(lines) + "\n"


def save_cases(cases: Sequence[Case], path: str | Path, header: str = "") -> Path:
    """Write a case file (atomically: a crash never leaves half a file)."""
    return write_text_atomically(path, cases_to_toml(cases, Path(path), header))


def _reference(case: Case, directory: Path, files: dict[str, Scenario]) -> str:
    source = Path(case.scenario.source)
    if not source.is_file():
        raise ValueError(f"case {case.name!r}: its scenario was not loaded from a file")
    if str(source) not in files:
        files[str(source)] = load_scenario(source)
    on_file = files[str(source)]
    if dataclasses.replace(on_file, cube_start=case.start, cube_goal=case.goal) != case.scenario:
        raise ValueError(
            f"case {case.name!r}: its scenario differs from {source} in more than the cube's "
            "start and goal: save the scenario first"
        )
    source = source.resolve()
    if scenario_path(source.stem, directory).resolve() == source:
        return source.stem  # one of the project's scenarios, by name
    reference = Path(os.path.relpath(source, directory.resolve())).as_posix()
    if scenario_path(reference, directory).resolve() == source:
        return reference
    return f"./{reference}"  # a bare file name would read as a scenario name


def random_placement(
    scenario: Scenario,
    rng: np.random.Generator,
    region: PlacementRegion = PlacementRegion(),
    max_attempts: int = 10_000,
    accept: Callable[[Placement], bool] | None = None,
) -> Placement:
    """A cube placement drawn uniformly in `region`, resting on the table top (at the
    scenario's resting height), clear of every obstacle and, with `accept`, accepted by it
    (e.g. graspable); rounded to `RANDOM_DIGITS`."""
    low = [region.x[0], region.y[0], region.yaw[0]]
    high = [region.x[1], region.y[1], region.yaw[1]]
    z = round(scenario.cube_rest_z, RANDOM_DIGITS)
    for _ in range(max_attempts):
        x, y, yaw = (round(float(v), RANDOM_DIGITS) for v in rng.uniform(low, high))
        placement = Placement((x, y, z), yaw)
        if cube_placement_problem(scenario, placement) is None and (
            accept is None or accept(placement)
        ):
            return placement
    raise ValueError(
        f"no valid cube placement found in {region} after {max_attempts} draws "
        f"(scenario {scenario.name!r}): the region is off the table or full of obstacles"
    )


def random_cases(
    scenario: Scenario,
    count: int,
    rng: np.random.Generator,
    region: PlacementRegion = PlacementRegion(),
    prefix: str = "random",
    goal_region: PlacementRegion | None = None,
    accept: Callable[[Placement], bool] | None = None,
) -> list[Case]:
    """`count` cases named ``{prefix}-000``...: start and goal drawn independently by
    `random_placement`, the start in `region`, the goal in `goal_region` (default the same:
    another, e.g. across an obstacle, makes every case cross it). The same scenario, count,
    regions and seed give the same cases."""
    width = max(3, len(str(count - 1)))
    goal_region = region if goal_region is None else goal_region
    cases = []
    for index in range(count):
        start = random_placement(scenario, rng, region, accept=accept)
        goal = random_placement(scenario, rng, goal_region, accept=accept)
        cases.append(
            Case(f"{prefix}-{index:0{width}d}", scenario.replace(cube_start=start, cube_goal=goal))
        )
    return cases


# ---------------------------------------------------------------------------- random files


def write_random_cases(
    scenario_reference: str,
    count: int,
    seed: int,
    out: str | Path,
    prefix: str = "random",
    region: PlacementRegion = PlacementRegion(),
    goal_region: PlacementRegion | None = None,
    graspable: bool = False,
) -> list[Case]:
    """What ``workbench cases random`` does: `count` random cases in the scenario
    `scenario_reference` (a name or a path, `scenario_path`), seeded by `seed`, written to
    `out` under a header that names the command that writes them again. `graspable` keeps
    only placements with a verified grasp (it needs the model files)."""
    if count < 1:
        raise ValueError("--count must be at least 1")
    if seed < 0:
        raise ValueError("--seed must be at least 0")
    goal_region = region if goal_region is None else goal_region
    scenario = load_scenario(scenario_path(scenario_reference, Path.cwd()))
    cases = random_cases(
        scenario,
        count,
        np.random.default_rng(seed),
        region,
        prefix,
        goal_region,
        _graspable(scenario) if graspable else None,
    )
    command = ["workbench cases random", f"--scenario {_shown(scenario_reference)}"]
    command += [f"--count {count}", f"--seed {seed}", f"--out {_shown(out)}"]
    if prefix != "random":
        command.append(f"--prefix {prefix}")
    save_cases(cases, out, _random_header(command, count, region, goal_region, graspable))
    return cases


def _graspable(scenario: Scenario) -> Callable[[Placement], bool]:
    """Whether the grasp IK (default options, its restarts seeded alike every time) finds
    a verified grasp of the cube at a placement."""
    from workbench.assets import ensure_assets
    from workbench.grasp import solve_grasp
    from workbench.scene import Scene
    from workbench.task import resting_placement

    scene = Scene(scenario, ensure_assets().package_dir)
    return lambda placement: (
        solve_grasp(scene, resting_placement(scenario, placement), rng=np.random.default_rng(0)).ok
    )


def _random_header(
    command: list[str],
    count: int,
    region: PlacementRegion,
    goal_region: PlacementRegion,
    graspable: bool,
) -> str:
    """The comment of a random case file: what it holds and the command that rewrites it."""
    for name in ("x", "y", "yaw"):
        if getattr(region, name) != getattr(PlacementRegion(), name):
            low, high = getattr(region, name)
            command.append(f"--{name} {low!r} {high!r}")
    where = f"x in {list(region.x)}, y in {list(region.y)}"
    if goal_region != region:
        command.append(f"--goal-y {goal_region.y[0]!r} {goal_region.y[1]!r}")
        where = (
            f"x in {list(region.x)}, start y in {list(region.y)}, goal y in {list(goal_region.y)}"
        )
    if graspable:
        command.append("--graspable")
    return "\n".join(
        [
            f"{count} random cube placements (start and goal drawn independently), resting",
            f"on the table clear of the obstacles: {where},",
            f"yaw in {list(region.yaw)}. "
            + ("Each has a verified grasp. " if graspable else "Grasps are not checked. ")
            + "Generated, do not edit; from the",
            "project root:",
            "  " + " ".join(command),
        ]
    )


def _shown(path: str | Path) -> str:
    """A path as the header shows it: relative to the project root when inside it."""
    text = str(path)
    if not (text.endswith(".toml") or "/" in text):
        return text  # a scenario name
    resolved = Path(path).resolve()
    if resolved.is_relative_to(PROJECT_DIR):
        return resolved.relative_to(PROJECT_DIR).as_posix()
    return str(resolved)
