"""Each stage of the pipeline, described once: how it runs, how its result is checked
again, and how its figures read.

The pipeline runs `STAGE[name].run`, the benchmark's "verified" column is
`STAGE[name].verified`, and ``workbench run`` prints `STAGE[name].describe`: adding a stage
is one `Stage` here and its name in `workbench.results.STAGES` (which stays free of numpy
for the command line's light commands).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from workbench.control import DeliveryTolerances, simulate_task, verify_delivery
from workbench.grasp import GraspResult, solve_grasp, verify_grasp
from workbench.results import StageResult, said_once
from workbench.scene import Scene
from workbench.sim import SimWorld
from workbench.task import TaskTolerances, plan_task, resting_placement, verify_task_plan
from workbench.task_trajectory import build_task_trajectory, verify_task_trajectory

if TYPE_CHECKING:
    import pinocchio as pin

    from workbench.pipeline import PipelineOptions, RunReport
    from workbench.scenario import Scenario


@dataclass(frozen=True)
class GraspStageResult:
    """The grasps of the cube's start and goal placements, from the rest posture."""

    ok: bool
    reason: str
    message: str
    start: GraspResult
    goal: GraspResult
    seconds: float

    def figures(self) -> dict:
        """Each end's verdict and figures (`GraspResult.figures`), under "start" and "goal"."""
        return {
            end: {"ok": grasp.ok, "reason": grasp.reason, "message": grasp.message}
            | grasp.figures()
            for end, grasp in (("start", self.start), ("goal", self.goal))
        }


@dataclass(frozen=True)
class Stage:
    """One stage: what it runs, its independent check, and its figures for people."""

    name: str
    run: Callable[..., StageResult]
    """(scene, the results so far by stage, `PipelineOptions`, rng, emit, cancel) -> result."""
    verified: Callable[[Scene, StageResult, RunReport], bool | dict[str, bool]]
    """The result checked again by the stage's verify function, with the options it ran
    with: a bool, or one per end for the grasp stage (``{"start": ..., "goal": ...}``)."""
    describe: Callable[[StageResult], list[str]]
    """The result's figures as the lines ``workbench run`` prints under its verdict."""


# ---------------------------------------------------------------------------- grasp


def grasped_placements(scenario: Scenario) -> tuple[pin.SE3, pin.SE3]:
    """Where the grasp stage grasps the cube: the start and the goal where the task picks
    and places it (`resting_placement`: on the table top, not the scenario's 5 mm gap), so
    that a verified grasp is one the task can use (beside the wall, 4 mm decide it)."""
    return (
        resting_placement(scenario, scenario.cube_start),
        resting_placement(scenario, scenario.cube_goal),
    )


def _run_grasp(scene: Scene, results, options: PipelineOptions, rng, emit, cancel):
    started = time.perf_counter()
    pick, place = grasped_placements(scene.scenario)
    start = solve_grasp(scene, pick, options=options.grasp, rng=rng)
    goal = solve_grasp(scene, place, options=options.grasp, rng=rng)
    failed = [(name, r) for name, r in (("start", start), ("goal", goal)) if not r.ok]
    if failed:  # the grasp's own reason word; the message says where, and the word once
        name, result = failed[0]
        reason = result.reason
        message = f"no grasp at the {name}: {said_once(reason, result.message)}"
    else:
        reason, message = "ok", "verified grasps at the start and the goal"
    return GraspStageResult(not failed, reason, message, start, goal, time.perf_counter() - started)


def _grasps_verified(scene: Scene, result: GraspStageResult, report: RunReport) -> dict:
    return {
        end: grasp.ok and verify_grasp(scene, grasp.q, placement).ok
        for end, grasp, placement in zip(
            ("start", "goal"), (result.start, result.goal), grasped_placements(scene.scenario)
        )
    }


def _describe_grasps(result: GraspStageResult) -> list[str]:
    figures = result.figures()
    lines = []
    for end in ("start", "goal"):
        grasp = figures[end]
        errors = grasp["hand_errors"]
        position = max(errors["left_position"], errors["right_position"])
        rotation = max(errors["left_rotation"], errors["right_rotation"])
        lines.append(
            f"{end:5s} {'verified' if grasp['ok'] else grasp['reason']:13s} "
            f"{grasp['iterations']:3d} iterations, {grasp['seconds'] * 1e3:6.2f} ms, "
            f"hands off hooks by {position * 1e3:.3f} mm / {rotation * 1e3:.3f} mrad"
        )
    return lines


# ---------------------------------------------------------------------------- plan


def _run_plan(scene: Scene, results, options: PipelineOptions, rng, emit, cancel):
    grasps = results["grasp"]
    return plan_task(
        scene,
        scene.scenario.cube_start,
        scene.scenario.cube_goal,
        scene.q_rest,
        options.task,
        rng,
        emit,
        cancel,
        carry=options.carry,
        grasp_hints=(grasps.start.q, grasps.goal.q),
    )


def _plan_verified(scene: Scene, plan, report: RunReport) -> bool:
    scenario = scene.scenario
    tolerances = TaskTolerances.for_task(report.options.task)
    return (
        plan.ok
        and verify_task_plan(
            scene, plan, scenario.cube_start, scenario.cube_goal, tolerances=tolerances
        ).ok
    )


def _describe_plan(plan) -> list[str]:
    figures = plan.figures()
    lines = [
        f"{phase:9s} {done['waypoints']:4d} waypoints {done['seconds']:7.3f} s  {done['message']}"
        for phase, done in figures["phases"].items()
    ]
    if figures["nodes"]:  # the carry's search ran (its trees have their roots at least)
        first = figures["first_path_seconds"]
        lines.append(
            f"carry: {figures['iterations']} iterations, {figures['nodes']} nodes, "
            f"{figures['ik_calls']} IK calls, {figures['collision_checks']} collision "
            f"checks; first path {'-' if first is None else f'{first:.3f} s'}, search "
            f"{figures['search_seconds']:.3f} s, shortcut {figures['shortcut_seconds']:.3f} "
            f"s, densify {figures['densify_seconds']:.3f} s"
        )
    # Only a plan that worked was "planned"; a failed one says how long it searched.
    verb = "task planned in" if plan.ok else "task planning stopped after"
    lines.append(f"{verb} {figures['seconds']:.3f} s")
    return lines


# ---------------------------------------------------------------------------- trajectory


def _run_trajectory(scene: Scene, results, options: PipelineOptions, rng, emit, cancel):
    return build_task_trajectory(scene, results["plan"], options.trajectory)


def _trajectory_verified(scene: Scene, result, report: RunReport) -> bool:
    return (
        result.trajectory is not None
        and verify_task_trajectory(
            scene, result.trajectory, report.results["plan"], report.options.trajectory
        ).ok
    )


def _describe_trajectory(result) -> list[str]:
    figures = result.figures()
    if not math.isfinite(figures["duration_s"]):
        return []
    phases = ", ".join(f"{k} {v:.2f}" for k, v in figures["phase_durations_s"].items())
    return [
        f"{figures['duration_s']:.2f} s long ({phases} s), hands within "
        f"{figures['max_hand_deviation_m'] * 1e3:.2f} mm of the grasp, peak velocity "
        f"{figures['max_velocity_ratio']:.0%} and acceleration "
        f"{figures['max_acceleration_ratio']:.0%} of the limits; built in "
        f"{figures['seconds']:.2f} s"
    ]


# ---------------------------------------------------------------------------- control


def _run_control(scene: Scene, results, options: PipelineOptions, rng, emit, cancel):
    return simulate_task(
        scene,
        lambda: SimWorld.for_scene(scene, options.sim),
        results["trajectory"].trajectory,
        options.control,
        emit,
        cancel,
        DeliveryTolerances.for_task(options.task),
    )


def _control_verified(scene: Scene, result, report: RunReport) -> bool:
    tolerances = DeliveryTolerances.for_task(report.options.task)
    return len(result.steps) > 0 and verify_delivery(scene.scenario, result, scene, tolerances).ok


def _describe_control(result) -> list[str]:
    f = result.figures()
    if f["duration_s"] <= 0:  # it simulated no step
        return []
    return [
        f"cube {f['final_position_error_m'] * 1e3:.1f} mm / "
        f"{f['final_yaw_error_rad']:.3f} rad from the goal, lifted {f['lifted_m'] * 1e3:.0f} "
        f"mm, slipped {f['max_slip_m'] * 1e3:.1f} mm, {f['obstacle_contacts']} steps "
        "touching an obstacle",
        f"tracking RMS {f['tracking_rms_rad'] * 1e3:.2f} mrad, max "
        f"{f['tracking_max_rad'] * 1e3:.2f} mrad; {f['duration_s']:.1f} s simulated in "
        f"{f['simulation_wall_s']:.1f} s ({f['real_time_factor']:.1f}x real time; the "
        f"stage {f['wall_s']:.1f} s)",
    ]


STAGE = {
    stage.name: stage
    for stage in (
        Stage("grasp", _run_grasp, _grasps_verified, _describe_grasps),
        Stage("plan", _run_plan, _plan_verified, _describe_plan),
        Stage("trajectory", _run_trajectory, _trajectory_verified, _describe_trajectory),
        Stage("control", _run_control, _control_verified, _describe_control),
    )
}
"""Every stage by name, in the order they run (`workbench.results.STAGES`)."""
