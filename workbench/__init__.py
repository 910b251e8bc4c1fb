"""Nextage Workbench: plan and control coordinated dual-arm manipulation.

The Nextage grasps a cube with both hands and carries it from a start to a goal placement
on a table, around obstacles. Each stage is a function from inputs to a frozen result that
says whether it worked and, when not, why; each has a `verify_*` function that checks its
result independently::

    import numpy as np
    import workbench as wb

    scenario = wb.load_scenario("assets/scenarios/default.toml")
    scene = wb.Scene(scenario, wb.ensure_assets().package_dir)
    plan = wb.plan_task(scene, scenario.cube_start, scenario.cube_goal,
                        rng=np.random.default_rng(0))
    timed = wb.build_task_trajectory(scene, plan)
    run = wb.simulate_task(scene, lambda: wb.SimWorld.for_scene(scene), timed.trajectory)
    print(run.ok, run.message)

or all of it at once: `wb.run_pipeline(scene)`. The recorder (rerun) is in
`workbench.record`, imported on its own (rerun takes a while to import).

The names are imported when first used (PEP 562), so that `import workbench.cli` and
`workbench --help` do not wait for pinocchio, coal and pybullet.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the names, for type checkers and readers
    from workbench.assets import (
        Assets,
        AssetsNotFound,
        ensure_assets,
        fetch_assets,
        find_assets,
    )
    from workbench.control import (
        ControlOptions,
        ControlResult,
        DeliveryTolerances,
        DeliveryVerdict,
        simulate_task,
        verify_delivery,
    )
    from workbench.curves import Bezier, PiecewiseBezier
    from workbench.grasp import (
        GraspOptions,
        GraspResult,
        GraspTolerances,
        GraspVerdict,
        solve_grasp,
        verify_grasp,
    )
    from workbench.joint_path import JointPathOptions, JointPathResult, plan_joint_path
    from workbench.path import Path
    from workbench.pipeline import PipelineOptions, RunReport, run_pipeline
    from workbench.planner import (
        PathVerdict,
        PlanOptions,
        PlanResult,
        plan_straight,
        plan_transport,
        verify_path,
    )
    from workbench.results import STAGES, StageResult
    from workbench.scenario import (
        Obstacle,
        Placement,
        Scenario,
        ScenarioError,
        load_scenario,
        save_scenario,
    )
    from workbench.scene import Scene
    from workbench.sim import SimOptions, SimWorld
    from workbench.task import (
        PHASES,
        Phase,
        TaskOptions,
        TaskPlan,
        TaskVerdict,
        plan_task,
        verify_task_plan,
    )
    from workbench.task_trajectory import (
        TaskTrajectory,
        TaskTrajectoryResult,
        build_task_trajectory,
        verify_task_trajectory,
    )
    from workbench.trajectory import (
        Trajectory,
        TrajectoryOptions,
        TrajectoryResult,
        TrajectoryTolerances,
        build_trajectory,
        joint_motion,
        verify_trajectory,
    )

_MODULES = {
    "Assets": "workbench.assets",
    "AssetsNotFound": "workbench.assets",
    "ensure_assets": "workbench.assets",
    "fetch_assets": "workbench.assets",
    "find_assets": "workbench.assets",
    "ControlOptions": "workbench.control",
    "ControlResult": "workbench.control",
    "DeliveryTolerances": "workbench.control",
    "DeliveryVerdict": "workbench.control",
    "simulate_task": "workbench.control",
    "verify_delivery": "workbench.control",
    "Bezier": "workbench.curves",
    "PiecewiseBezier": "workbench.curves",
    "GraspOptions": "workbench.grasp",
    "GraspResult": "workbench.grasp",
    "GraspTolerances": "workbench.grasp",
    "GraspVerdict": "workbench.grasp",
    "solve_grasp": "workbench.grasp",
    "verify_grasp": "workbench.grasp",
    "JointPathOptions": "workbench.joint_path",
    "JointPathResult": "workbench.joint_path",
    "plan_joint_path": "workbench.joint_path",
    "Path": "workbench.path",
    "PipelineOptions": "workbench.pipeline",
    "RunReport": "workbench.pipeline",
    "run_pipeline": "workbench.pipeline",
    "PathVerdict": "workbench.planner",
    "PlanOptions": "workbench.planner",
    "PlanResult": "workbench.planner",
    "plan_straight": "workbench.planner",
    "plan_transport": "workbench.planner",
    "verify_path": "workbench.planner",
    "STAGES": "workbench.results",
    "StageResult": "workbench.results",
    "Obstacle": "workbench.scenario",
    "Placement": "workbench.scenario",
    "Scenario": "workbench.scenario",
    "ScenarioError": "workbench.scenario",
    "load_scenario": "workbench.scenario",
    "save_scenario": "workbench.scenario",
    "Scene": "workbench.scene",
    "SimOptions": "workbench.sim",
    "SimWorld": "workbench.sim",
    "PHASES": "workbench.task",
    "Phase": "workbench.task",
    "TaskOptions": "workbench.task",
    "TaskPlan": "workbench.task",
    "TaskVerdict": "workbench.task",
    "plan_task": "workbench.task",
    "verify_task_plan": "workbench.task",
    "TaskTrajectory": "workbench.task_trajectory",
    "TaskTrajectoryResult": "workbench.task_trajectory",
    "build_task_trajectory": "workbench.task_trajectory",
    "verify_task_trajectory": "workbench.task_trajectory",
    "Trajectory": "workbench.trajectory",
    "TrajectoryOptions": "workbench.trajectory",
    "TrajectoryResult": "workbench.trajectory",
    "TrajectoryTolerances": "workbench.trajectory",
    "build_trajectory": "workbench.trajectory",
    "joint_motion": "workbench.trajectory",
    "verify_trajectory": "workbench.trajectory",
}
"""Where each name of the public API lives."""

__all__ = [
    "Assets",
    "AssetsNotFound",
    "Bezier",
    "ControlOptions",
    "ControlResult",
    "DeliveryTolerances",
    "DeliveryVerdict",
    "GraspOptions",
    "GraspResult",
    "GraspTolerances",
    "GraspVerdict",
    "JointPathOptions",
    "JointPathResult",
    "Obstacle",
    "PHASES",
    "Path",
    "PathVerdict",
    "Phase",
    "PiecewiseBezier",
    "PipelineOptions",
    "Placement",
    "PlanOptions",
    "PlanResult",
    "RunReport",
    "STAGES",
    "Scenario",
    "ScenarioError",
    "Scene",
    "StageResult",
    "SimOptions",
    "SimWorld",
    "TaskOptions",
    "TaskPlan",
    "TaskTrajectory",
    "TaskTrajectoryResult",
    "TaskVerdict",
    "Trajectory",
    "TrajectoryOptions",
    "TrajectoryResult",
    "TrajectoryTolerances",
    "build_task_trajectory",
    "build_trajectory",
    "ensure_assets",
    "fetch_assets",
    "find_assets",
    "joint_motion",
    "load_scenario",
    "plan_joint_path",
    "plan_straight",
    "plan_task",
    "plan_transport",
    "run_pipeline",
    "save_scenario",
    "simulate_task",
    "solve_grasp",
    "verify_delivery",
    "verify_grasp",
    "verify_path",
    "verify_task_plan",
    "verify_task_trajectory",
    "verify_trajectory",
]


def __getattr__(name: str):
    module = _MODULES.get(name)
    if module is None:
        raise AttributeError(f"module 'workbench' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


def __dir__() -> list[str]:
    return list(__all__)
