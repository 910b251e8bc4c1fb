"""Carry the cube in the lab's scene, stage by stage, and say how each stage went.

    python examples/carry_the_cube.py [--seed N]

Grasp IK at the start and the goal, a grasp-constrained plan between them, a timed
trajectory along it, then the torque-controlled carry in pybullet (headless). Each stage's
result is checked by its own `verify_*` function before the stage reports it.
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

    plan = wb.plan_transport(
        scene,
        scenario.cube_start,
        scenario.cube_goal,
        start.q,
        goal.q,
        rng=np.random.default_rng(seed),
    )
    print(f"plan: {plan.reason}: {plan.message} in {plan.stats.seconds:.2f} s")
    if not plan.ok:
        return

    timed = wb.build_trajectory(scene, plan.path)
    print(f"trajectory: {timed.reason}: {timed.duration_s:.2f} s long")
    if not timed.ok:
        return

    run = wb.simulate_transport(scene, lambda: wb.SimWorld.for_scene(scene), timed.trajectory)
    metrics = run.metrics
    print(
        f"control: {run.reason}: {run.message}; {metrics.duration_s:.1f} s simulated in "
        f"{metrics.wall_s:.1f} s"
    )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    main(parser.parse_args().seed)
