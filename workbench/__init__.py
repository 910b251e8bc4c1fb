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
"""

from workbench.assets import Assets, AssetsNotFound, ensure_assets, fetch_assets, find_assets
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
from workbench.pipeline import STAGES, PipelineOptions, RunReport, run_pipeline
from workbench.planner import (
    PathVerdict,
    PlanOptions,
    PlanResult,
    plan_straight,
    plan_transport,
    verify_path,
)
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

__all__ = [
    "Assets",
    "AssetsNotFound",
    "Bezier",
    "PiecewiseBezier",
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
    "PipelineOptions",
    "Placement",
    "PlanOptions",
    "PlanResult",
    "RunReport",
    "STAGES",
    "Scenario",
    "ScenarioError",
    "Scene",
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
