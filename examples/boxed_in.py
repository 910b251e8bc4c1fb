"""How far the cube gets from one end of a case, held by each grasp the task would try.

    python examples/boxed_in.py assets/cases/anywhere.toml anywhere-061 goal

For every grasp that the task's ends produce at that end (`EndPlanner.grasps`, the same
lazy list the task plan walks), the cube lifted 2 and 3 cm straight up, then slid up to
10 cm along each of 8 horizontal directions, then raised straight up from every other
point of each slide: the highest the cube gets above where it rests, and which grasp,
slide and point give it. Straight lines of verified grasps (`plan_straight`, the lift's
own motion), so a verdict of "boxed in" is evidence, not a proof: a carry that winds
(several turns of direction, the chest turning on the way) could still get out. Close in
front of the chest, the arms meet it first (anywhere-039's and -048's starts, -061's goal).
With `--draws N` the grasps are also sought beyond what the task tries: N IK attempts from
postures drawn uniformly within the limits, and the self-motions of those that collide.

    python examples/boxed_in.py assets/cases/anywhere.toml anywhere-061 goal --draws 2000
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

import workbench as wb
from workbench.cases import load_cases
from workbench.grasp import SELF_MOTION_SPACING, GraspOptions, self_motion_grasps, solve_grasp
from workbench.task import EndPlanner, TaskOptions, raised, resting_placement

LIFTS = (0.02, 0.03)
"""Heights (m) of the straight lifts tried first: the least a lift may stop at, and the
task's lift height."""
SLIDE = 0.10
"""Length (m) of each horizontal slide."""
RISE = 0.08
"""Height (m) of each straight rise tried from the slides."""
FOLLOWED = 150
"""Most colliding draws whose self-motion `--draws` follows."""
DISTINCT = 0.05
"""Grasps closer than this (rad, every joint) to one already listed are left out."""


@dataclass(frozen=True)
class Escape:
    """The highest the cube got above its resting placement, and how."""

    rise: float = 0.0
    how: str = "no grasp lifts it"


def highest_rise(scene, resting: pin.SE3, grasps, options=None) -> tuple[Escape, int]:
    """The best `Escape` over `grasps` (configurations holding the resting cube), and how
    many grasps there were; `options` the carry's (`CarryOptions`, its step and clearance)."""
    options = options if options is not None else wb.CarryOptions()
    directions = [(math.cos(a), math.sin(a), 0.0) for a in np.arange(8) * math.pi / 4]
    best, count = Escape(), 0

    def line(placement, q, offset):
        target = pin.SE3(placement.rotation, placement.translation + np.asarray(offset))
        return wb.plan_straight(scene, placement, target, q, options)

    for count, q_grasp in enumerate(grasps, start=1):
        for height in LIFTS:
            lift = wb.plan_straight(scene, resting, raised(resting, height), q_grasp, options)
            if not lift.ok:
                continue
            top, q_top = lift.path.placements[-1], lift.path.q[-1]
            for index, direction in enumerate(directions):
                slide = line(top, q_top, SLIDE * np.array(direction))
                if slide.path is None or len(slide.path) < 2:
                    continue
                for point in range(0, len(slide.path), 2):
                    placement, q = slide.path.placements[point], slide.path.q[point]
                    up = line(placement, q, (0.0, 0.0, RISE))
                    if up.path is None or not len(up.path):
                        continue
                    rise = float(up.path.placements[-1].translation[2] - resting.translation[2])
                    if rise > best.rise:
                        moved = np.linalg.norm(placement.translation - top.translation)
                        best = Escape(
                            rise,
                            f"grasp {count - 1} lifted {height * 100:.0f} cm, slid "
                            f"{moved * 100:.1f} cm toward {index * 45} deg, then up",
                        )
    return best, count


def drawn_grasps(scene, resting: pin.SE3, draws: int, rng) -> list[np.ndarray]:
    """Distinct verified grasps of the resting cube from `draws` single IK attempts, each
    from a posture drawn uniformly within the limits of the joints that move a hand, and
    from the self-motions of up to FOLLOWED of those attempts that collide."""
    low, high = scene.sampling_bounds
    single = GraspOptions(restarts=0, explain=False)
    grasps, followed = [], 0

    def add(q):
        if all(np.abs(q - other).max() > DISTINCT for other in grasps):
            grasps.append(q)

    for _ in range(draws):
        start = np.where(scene.moves_a_hand, rng.uniform(low, high), scene.q_rest)
        result = solve_grasp(scene, resting, start, single)
        if result.ok:
            add(result.q)
        elif result.reason == "collision" and followed < FOLLOWED:
            followed += 1
            for q in self_motion_grasps(scene, resting, result.q, spacing=SELF_MOTION_SPACING):
                add(q)
    return grasps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cases", help="case file (TOML)")
    parser.add_argument("case", help="the case's name")
    parser.add_argument("end", choices=("start", "goal"))
    parser.add_argument("--grasp-restarts", type=int, default=TaskOptions().grasp_restarts)
    parser.add_argument(
        "--draws", type=int, default=0, help="also grasps from this many uniform IK draws"
    )
    arguments = parser.parse_args()
    case = load_cases(arguments.cases).case(arguments.case)
    scene = wb.Scene(case.scenario, wb.ensure_assets().package_dir)
    placement = case.start if arguments.end == "start" else case.goal
    resting = resting_placement(case.scenario, placement)
    options = TaskOptions(grasp_restarts=arguments.grasp_restarts)
    ends = EndPlanner(scene, options, wb.CarryOptions(), np.random.default_rng(0), None, None)
    best, count = highest_rise(scene, resting, ends.grasps(arguments.end, resting, None))
    print(
        f"{arguments.case} {arguments.end}: {count} grasps; the cube gets at most "
        f"{best.rise * 100:.1f} cm above where it rests ({best.how})"
    )
    if arguments.draws:
        grasps = drawn_grasps(scene, resting, arguments.draws, np.random.default_rng(0))
        best, count = highest_rise(scene, resting, grasps)
        print(
            f"  from {arguments.draws} uniform draws: {count} distinct grasps; at most "
            f"{best.rise * 100:.1f} cm ({best.how})"
        )


if __name__ == "__main__":
    main()
