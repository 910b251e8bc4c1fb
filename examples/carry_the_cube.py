"""Pick and place the cube in the lab's scene, stage by stage, and say how each went.

    python examples/carry_the_cube.py [--seed N]

Grasp IK at the start and the goal; the task plan (approach, close, lift, the
grasp-constrained carry, set down, release, retreat); the timed trajectory of every phase;
then the torque-controlled run in pybullet (headless). Each stage's result is checked by
its own `verify_*` function before the stage reports it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import workbench as wb

SCENARIO = Path(__file__).resolve().parent.parent / "assets" / "scenarios" / "default.toml"


def main(seed: int) -> None:
    scenario = wb.load_scenario(SCENARIO)
    scene = wb.Scene(scenario, wb.ensure_assets().package_dir)

    start = wb.solve_grasp(scene, scenario.cube_start)
    goal = wb.solve_grasp(scene, scenario.cube_goal)
    print(f"grasps: start {start.reason} ({start.seconds * 1e3:.1f} ms), goal {goal.reason}")
    if not (start.ok and goal.ok):
        return

    plan = wb.plan_task(
        scene,
        scenario.cube_start,
        scenario.cube_goal,
        rng=np.random.default_rng(seed),
        grasp_hints=(start.q, goal.q),
    )
    print(f"plan: {plan.reason}: {plan.message} in {plan.seconds:.2f} s")
    for phase in plan.phases:
        print(f"  {phase.name:9s} {len(phase.path):3d} waypoints  {phase.message}")
    if not plan.ok:
        return

    timed = wb.build_task_trajectory(scene, plan)
    print(f"trajectory: {timed.reason}: {timed.duration_s:.2f} s long")
    if not timed.ok:
        return

    run = wb.simulate_task(scene, lambda: wb.SimWorld.for_scene(scene), timed.trajectory)
    metrics = run.metrics
    print(
        f"control: {run.reason}: {run.message}; {metrics.duration_s:.1f} s simulated in "
        f"{metrics.wall_s:.1f} s"
    )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    main(parser.parse_args().seed)
