"""Options that check themselves (workbench/options.py) and the stages' declared ranges."""

from __future__ import annotations

import dataclasses
import math

import pytest

from workbench.bench import BenchOptions
from workbench.control import ControlOptions
from workbench.grasp import GraspOptions
from workbench.joint_path import JointPathOptions
from workbench.options import OptionError, Range
from workbench.pipeline import PipelineOptions, apply_setting, pipeline_options
from workbench.planner import CarryOptions
from workbench.sim import SimOptions
from workbench.task import TaskOptions
from workbench.trajectory import TrajectoryOptions, TrajectoryTolerances
from workbench.workers import LocalProcesses, RayCluster

EVERY_OPTIONS_CLASS = (
    TrajectoryTolerances,
    GraspOptions,
    CarryOptions,
    TaskOptions,
    JointPathOptions,
    TrajectoryOptions,
    ControlOptions,
    SimOptions,
    PipelineOptions,
    BenchOptions,
    LocalProcesses,
    RayCluster,
)


def test_ranges_say_what_they_accept():
    assert str(Range(1)) == "at least 1"
    assert str(Range(0.0, low_open=True)) == "more than 0"
    assert str(Range(0.0, 1.0, low_open=True, high_open=True)) == "more than 0 and less than 1"
    assert Range(0.0, 1.0).contains(1.0) and not Range(0.0, 1.0, high_open=True).contains(1.0)


@pytest.mark.parametrize("options", EVERY_OPTIONS_CLASS, ids=lambda c: c.__name__)
def test_the_defaults_are_in_range_and_nan_is_refused_everywhere(options):
    options()  # the defaults pass their own checks
    for field in dataclasses.fields(options):
        default = field.default
        if isinstance(default, (int, float)) and not isinstance(default, bool):
            with pytest.raises(OptionError, match=f"{options.__name__}.{field.name}: .*finite"):
                options(**{field.name: math.nan})


@pytest.mark.parametrize(
    ("options", "field", "value", "problem"),
    [
        (CarryOptions, "max_iterations", -5, "must be at least 1, not -5"),
        (TaskOptions, "time_limit", -1.0, "must be more than 0, not -1.0"),
        (CarryOptions, "goal_bias", 1.5, "must be at least 0 and at most 1, not 1.5"),
        (GraspOptions, "restarts", -1, "must be at least 0, not -1"),
        (TrajectoryOptions, "velocity_scale", 1.5, "more than 0 and at most 1"),
        (ControlOptions, "batch_steps", 0, "must be at least 1, not 0"),
        (SimOptions, "dt", 0.0, "must be more than 0, not 0.0"),
        (PipelineOptions, "stage_time_limit", math.inf, "must be a finite number, not inf"),
        (BenchOptions, "seeds", 0, "must be at least 1, not 0"),
        (LocalProcesses, "jobs", 0, "must be at least 1, not 0"),
        (RayCluster, "cpus", 0, "must be at least 1, not 0"),
    ],
)
def test_a_value_out_of_range_is_refused_naming_the_field(options, field, value, problem):
    with pytest.raises(OptionError) as error:
        options(**{field: value})
    assert error.value.name == f"{options.__name__}.{field}"
    assert problem in error.value.problem


def test_no_limit_stays_allowed():
    assert PipelineOptions(stage_time_limit=None).stage_time_limit is None
    assert BenchOptions(time_limit=None).time_limit is None


def test_settings_go_through_the_same_checks_and_name_the_setting():
    options = apply_setting(PipelineOptions(), "carry.max_iterations", "200")
    assert options.carry.max_iterations == 200
    with pytest.raises(OptionError) as error:
        apply_setting(PipelineOptions(), "carry.max_iterations", "-5")
    assert error.value.name == "carry.max_iterations"
    assert error.value.problem == "must be at least 1, not -5"
    with pytest.raises(OptionError, match="task.time_limit: must be a finite number"):
        apply_setting(PipelineOptions(), "task.time_limit", "nan")
    with pytest.raises(OptionError, match="carry.no_such: unknown setting"):
        apply_setting(PipelineOptions(), "carry.no_such", "1")


@pytest.mark.parametrize(
    ("old", "new", "value"),
    [
        ("plan.max_iterations", "carry.max_iterations", 200),
        ("plan.bidirectional", "carry.bidirectional", False),
        ("plan.time_limit", "task.time_limit", 5.0),
    ],
)
def test_an_old_plan_key_sets_its_new_name_with_a_deprecation_naming_it(old, new, value):
    with pytest.warns(FutureWarning) as warned:
        options = apply_setting(PipelineOptions(), old, str(value))
    assert [str(w.message) for w in warned] == [
        f"{old} is now {new}; the plan.* keys are accepted until the next release"
    ]
    assert options == apply_setting(PipelineOptions(), new, str(value))
    group, name = new.split(".")
    assert getattr(getattr(options, group), name) == value


def test_an_unknown_old_plan_key_is_matched_against_the_carrys_new_names():
    with pytest.raises(OptionError) as error:
        apply_setting(PipelineOptions(), "plan.max_iteratons", "1")
    assert "did you mean carry.max_iterations" in error.value.problem
    assert "(carry has carry.max_iterations," in error.value.problem


def test_the_time_limit_bounds_each_stage_and_the_task_plan_unless_set():
    options = pipeline_options((), 20.0)
    assert options.stage_time_limit == 20.0 and options.task.time_limit == 20.0
    options = pipeline_options((("task.time_limit", "5"),), 20.0)
    assert options.stage_time_limit == 20.0 and options.task.time_limit == 5.0
