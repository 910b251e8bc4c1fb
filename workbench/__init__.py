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
`workbench --help` do not wait for pinocchio, coal and pybullet; each is written once, in
`_EXPORTS`, under the module it lives in.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "workbench.assets": (
        "Assets",
        "AssetsNotFound",
        "ensure_assets",
        "fetch_assets",
        "find_assets",
    ),
    "workbench.control": (
        "ControlOptions",
        "ControlResult",
        "DeliveryTolerances",
        "DeliveryVerdict",
        "simulate_task",
        "verify_delivery",
    ),
    "workbench.curves": (
        "Bezier",
        "PiecewiseBezier",
    ),
    "workbench.grasp": (
        "GraspOptions",
        "GraspResult",
        "GraspTolerances",
        "GraspVerdict",
        "solve_grasp",
        "verify_grasp",
    ),
    "workbench.joint_path": (
        "JointPathOptions",
        "JointPathResult",
        "plan_joint_path",
    ),
    "workbench.path": ("GraspPath",),
    "workbench.pipeline": (
        "PipelineOptions",
        "RunReport",
        "run_pipeline",
    ),
    "workbench.planner": (
        "CarryOptions",
        "PathVerdict",
        "PlanResult",
        "plan_straight",
        "plan_transport",
        "verify_path",
    ),
    "workbench.results": (
        "STAGES",
        "StageResult",
    ),
    "workbench.placement": ("Placement",),
    "workbench.toml_fields": ("ScenarioError",),
    "workbench.scenario": (
        "Obstacle",
        "Scenario",
        "load_scenario",
        "save_scenario",
    ),
    "workbench.scene": ("Scene",),
    "workbench.sim": (
        "SimOptions",
        "SimWorld",
    ),
    "workbench.task": (
        "PHASES",
        "Phase",
        "TaskOptions",
        "TaskPlan",
        "TaskVerdict",
        "plan_task",
        "verify_task_plan",
    ),
    "workbench.task_trajectory": (
        "TaskTrajectory",
        "TaskTrajectoryResult",
        "build_task_trajectory",
        "verify_task_trajectory",
    ),
    "workbench.trajectory": (
        "Trajectory",
        "TrajectoryOptions",
        "TrajectoryResult",
        "TrajectoryTolerances",
        "build_trajectory",
        "joint_motion",
        "verify_trajectory",
    ),
}
"""The public API, by the module each name lives in (imported on first use)."""

_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}
__all__ = sorted(_MODULE_OF)


def __getattr__(name: str):
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module 'workbench' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


def __dir__() -> list[str]:
    return list(__all__)
