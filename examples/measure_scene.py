"""Time the scene's collision queries and the grasp IK on the lab's scenario.

    python examples/measure_scene.py

Prints the median cost of one `Scene.collides` call (a grasp that is free, one that
collides, and the exact pass over every pair that `collision_pairs` makes), and of
`solve_grasp` from the rest posture and warm-started 1 cm away.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pinocchio as pin

import workbench as wb

SCENARIO = Path(__file__).resolve().parent.parent / "assets" / "scenarios" / "default.toml"


def median_us(call, repeats: int = 2000) -> float:
    call()
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        call()
        times.append(time.perf_counter() - started)
    return float(np.median(times)) * 1e6


def main() -> None:
    scenario = wb.load_scenario(SCENARIO)
    scene = wb.Scene(scenario, wb.ensure_assets().package_dir)
    cube = scenario.cube_start.se3()
    q = wb.solve_grasp(scene, cube).q
    beside_wall = wb.Placement((0.43, 0.0, 0.93))
    q_wall = wb.solve_grasp(scene, beside_wall).q
    pairs = len(scene.collision_model.collisionPairs)
    print(f"{pairs} collision pairs")
    print(f"collides, free grasp:      {median_us(lambda: scene.collides(q, cube)):7.1f} us")
    hit = median_us(lambda: scene.collides(q_wall, beside_wall))
    print(f"collides, colliding grasp: {hit:7.1f} us")
    every_pair = median_us(lambda: scene.collision_pairs(q, cube), 300)
    print(f"collision_pairs (exact):   {every_pair:7.1f} us")
    near = pin.SE3(cube.rotation, cube.translation + np.array([0.0, 0.01, 0.0]))
    q_near = wb.solve_grasp(scene, near).q
    cold = median_us(lambda: wb.solve_grasp(scene, cube), 500)
    warm_options = wb.GraspOptions(restarts=0)
    warm = median_us(lambda: wb.solve_grasp(scene, cube, q_near, warm_options), 2000)
    print(f"solve_grasp from rest:     {cold:7.1f} us")
    print(f"solve_grasp, 1 cm warm:    {warm:7.1f} us")


if __name__ == "__main__":
    main()
