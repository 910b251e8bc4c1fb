"""The pipeline: grasp, plan (the whole task), trajectory, control, in order, on one scene.

`run_pipeline` runs the stages up to the last one asked for (a stage implies the stages
before it), stops at the first that fails, and returns a `RunReport` holding every
stage's result. Events go to `on_event` (`StageStarted`, `StageFinished` and whatever the
stages emit); `cancel` (anything with `is_set()`, e.g. a `threading.Event`) stops the run
soon after it is set. Nothing here prints: the CLI, the UI and the recorder are sinks.
"""

from __future__ import annotations

import dataclasses
import difflib
import threading
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from workbench.control import ControlOptions
from workbench.events import EventSink, StageFinished, StageStarted
from workbench.grasp import GraspOptions
from workbench.options import POSITIVE, OptionError, check_ranges
from workbench.planner import CarryOptions
from workbench.results import STAGES, StageResult, stages_through
from workbench.scenario import Scenario
from workbench.scene import Scene
from workbench.sim import SimOptions
from workbench.stages import STAGE
from workbench.task import TaskOptions
from workbench.trajectory import TrajectoryOptions


@dataclass(frozen=True)
class PipelineOptions:
    grasp: GraspOptions = GraspOptions()
    carry: CarryOptions = CarryOptions()
    """The carry's planner (the held motion between the lifted ends)."""
    task: TaskOptions = TaskOptions()
    """The task plan as a whole (its time limit) and the phases around the carry (lift
    height, pre-grasps, approach and retreat)."""
    trajectory: TrajectoryOptions = TrajectoryOptions()
    control: ControlOptions = ControlOptions()
    sim: SimOptions = SimOptions()
    stage_time_limit: float | None = None
    """Wall-clock bound (s) on each stage; a stage that runs over fails with `timeout`."""

    def __post_init__(self) -> None:
        check_ranges(self, stage_time_limit=POSITIVE)


def pipeline_options(settings: Sequence[tuple[str, str]], time_limit: float | None):
    """PipelineOptions with `settings` applied ("stage.field", "text value"). `time_limit`
    (`--time-limit`) bounds each stage and the task plan (`task.time_limit`), unless a
    setting gives the task plan another."""
    options = PipelineOptions(stage_time_limit=time_limit)
    if time_limit is not None:
        options = dataclasses.replace(
            options, task=dataclasses.replace(options.task, time_limit=time_limit)
        )
    for key, text in settings:
        options = apply_setting(options, key, text)
    return options


def apply_setting(options: PipelineOptions, key: str, text: str) -> PipelineOptions:
    """Set `stage.field` of the pipeline options from text (`stage.group.field` for nested
    options: task.approach.time_limit), converted to the field's type and checked by the
    options themselves. Raises `OptionError` naming `key`. An old name (`renamed_setting`)
    sets the new one, with a `FutureWarning` naming it (and errors name the new one)."""
    renamed = renamed_setting(key)
    if renamed is not None:
        warnings.warn(renamed_message(key, renamed), FutureWarning, stacklevel=2)
        key = renamed
    *groups, name = key.split(".")
    chain = [options]
    for part in groups:
        group = getattr(chain[-1], part) if part in _field_names(chain[-1]) else None
        if not dataclasses.is_dataclass(group):
            break
        chain.append(group)
    if not groups or len(chain) <= len(groups) or name not in _field_names(chain[-1]):
        raise OptionError(key, _unknown_setting(options, key, groups[: len(chain) - 1]))
    value = _convert(text, getattr(chain[-1], name), key)
    try:
        changed = dataclasses.replace(chain[-1], **{name: value})
    except OptionError as error:
        raise OptionError(key, error.problem) from None
    for parent, part in zip(reversed(chain[:-1]), reversed(groups)):
        changed = dataclasses.replace(parent, **{part: changed})
    return changed


RENAMED_GROUP = ("plan", "carry")
"""The old options group and its new name, accepted until the next release: the `plan.*`
options only ever tuned the carry, while the stage named plan plans the whole task."""
RENAMED_KEYS = {"plan.time_limit": "task.time_limit"}
"""Old keys whose new name is in another group: the limit bounds the whole task plan."""


def renamed_setting(key: str) -> str | None:
    """The key that replaced `key` when `key` is an old name (`RENAMED_KEYS`, else a field
    of the old group under the new one, `RENAMED_GROUP`); None for any other key."""
    if key in RENAMED_KEYS:
        return RENAMED_KEYS[key]
    old, new = RENAMED_GROUP
    group, _, name = key.partition(".")
    if group != old or name not in _field_names(getattr(PipelineOptions(), new)):
        return None
    return f"{new}.{name}"


def renamed_message(key: str, renamed: str) -> str:
    """What a user of an old key is told (`renamed_setting`)."""
    return (
        f"{key} is now {renamed}; the {RENAMED_GROUP[0]}.* keys are accepted until the next release"
    )


def settable_keys(options, prefix: str = "") -> list[str]:
    """Every ``stage.field`` (``stage.group.field``) that `apply_setting` can set."""
    keys = []
    for option in dataclasses.fields(options):
        value = getattr(options, option.name)
        if dataclasses.is_dataclass(value):
            keys += settable_keys(value, f"{prefix}{option.name}.")
        elif isinstance(value, (bool, int, float)):
            keys.append(prefix + option.name)
    return keys


def _unknown_setting(options: PipelineOptions, key: str, found: list[str]) -> str:
    """The message for a key that names no setting: the nearest keys, and the settings of
    the stage (or group) it reached, or the stages when it reached none. A key of the old
    group is matched as one of the new group's (`RENAMED_GROUP`)."""
    keys = settable_keys(options)
    old, new = RENAMED_GROUP
    group, _, name = key.partition(".")
    if group == old:
        key, found = f"{new}.{name}", [new]
    nearest = difflib.get_close_matches(key, keys, n=3, cutoff=0.6)
    guess = f"; did you mean {' or '.join(nearest)}?" if nearest else ""
    if found:
        where = ".".join(found)
        mine = [k for k in keys if k.startswith(where + ".")]
        return f"unknown setting{guess} ({where} has {', '.join(mine)})"
    stages = ", ".join(
        field.name
        for field in dataclasses.fields(options)
        if dataclasses.is_dataclass(getattr(options, field.name))
    )
    return f"unknown setting{guess} (expected stage.field, a stage one of {stages})"


def _field_names(options) -> set[str]:
    return {field.name for field in dataclasses.fields(options)}


def _convert(text: str, current, key: str):
    try:
        if isinstance(current, bool):
            if text.lower() not in ("true", "false", "1", "0", "yes", "no"):
                raise ValueError
            return text.lower() in ("true", "1", "yes")
        if isinstance(current, int):
            return int(text)
        if isinstance(current, float):
            return float(text)
    except ValueError:
        raise OptionError(key, f"cannot use {text!r} for a {type(current).__name__}") from None
    raise OptionError(key, "cannot be set from the command line")


@dataclass(frozen=True)
class RunReport:
    """What a run did: each stage's result, in order, up to the first failure."""

    scenario_name: str
    seed: int
    stages: tuple[str, ...]
    """The stages asked for (with the ones they imply)."""
    results: dict[str, StageResult] = field(default_factory=dict)
    seconds: float = 0.0
    options: PipelineOptions = PipelineOptions()
    """The options the stages ran with (their verifiers need the same)."""

    @property
    def ok(self) -> bool:
        return all(name in self.results and self.results[name].ok for name in self.stages)

    @property
    def failed_stage(self) -> str | None:
        for name in self.stages:
            if name not in self.results or not self.results[name].ok:
                return name
        return None

    @property
    def reason(self) -> str:
        stage = self.failed_stage
        if stage is None:
            return "ok"
        return self.results[stage].reason if stage in self.results else "not_run"


class _Deadline:
    """A cancel token that also trips when a stage's time is up."""

    def __init__(self, cancel, seconds: float | None):
        self.cancel = cancel
        self.deadline = None if seconds is None else time.perf_counter() + seconds

    def expired(self) -> bool:
        return self.deadline is not None and time.perf_counter() > self.deadline

    def is_set(self) -> bool:
        return (self.cancel is not None and self.cancel.is_set()) or self.expired()


def run_pipeline(
    scene: Scene,
    stages: str | list[str] | tuple[str, ...] = STAGES,
    options: PipelineOptions = PipelineOptions(),
    seed: int | None = None,
    on_event: EventSink | None = None,
    cancel: threading.Event | None = None,
    scenario: Scenario | None = None,
) -> RunReport:
    """Run the stages through the last of `stages` on the scene's scenario.

    `seed` (default: the scenario's) seeds the one random generator the stages share, so
    a run is reproducible from its scenario and seed. `scenario` moves the cube's start
    and goal without rebuilding the scene (its robot, table and obstacles must be the
    scene's).
    """
    started = time.perf_counter()
    stages = stages_through(stages)
    if scenario is not None:
        scene = scene.with_cube(scenario.cube_start, scenario.cube_goal)
    seed = scene.scenario.seed if seed is None else seed
    rng = np.random.default_rng(seed)
    emit = on_event or (lambda event: None)
    results: dict[str, StageResult] = {}
    for name in stages:
        emit(StageStarted(name))
        token = _Deadline(cancel, options.stage_time_limit)
        result = STAGE[name].run(scene, results, options, rng, emit, token)
        if not result.ok and result.reason == "cancelled" and token.expired():
            result = dataclasses.replace(
                result, reason="timeout", message=f"over {options.stage_time_limit:g} s"
            )
        results[name] = result
        emit(StageFinished(name, result))
        if not result.ok:
            break
    return RunReport(
        scene.scenario.name, seed, stages, results, time.perf_counter() - started, options
    )
