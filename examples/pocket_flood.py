"""Whether a held cube can leave one end of a case at all: a flood fill of the carry's states.

    python examples/pocket_flood.py assets/cases/anywhere.toml anywhere-048 start

Held by both hands, the cube's placement (x, y, z, yaw) and the angle of the Nextage's chest
(its redundant joint) fix the arms up to their families (each arm's discrete IK solutions):
those five numbers and a family are a state of the carry. From each grasp of the resting
cube that the task's ends would try (`EndPlanner.grasps`, with `--draws N` also those of N
IK attempts from uniform postures, as in examples/boxed_in.py), the fill steps 1 cm, 2
degrees and 0.02 rad along each of the five, in both directions, solving the arms from the
neighbouring state's with the chest held, and keeps a state whose arms stay in the family
(no joint turns more than `JUMP` in one step), within the limits and free of collisions.

It is generous where a verdict of "boxed in" needs it: collisions at zero clearance (the
carry keeps 1 mm), nothing checked between neighbouring states. So every state a carry
could reach from the grasp in steps of this size is in the fill, and a fill that closes
(no new state left, the cube never `ESCAPE_RISE` above where it rests nor at the case's
other end) says that no such carry leaves. Sliding along the table does not count as out:
close to the chest the cube slides where it cannot rise. It is a verdict at this
resolution, not a proof: a carry that passed between two grid states where the IK from
the neighbour fails could still get out.

The fill goes best first, toward up or the other end, so a way out is found in about as
many states as it has steps (across_wall.toml's across-013 goal: 87-113 states from the
grasps that escape). A pocket that the cube can slide along does not close within
`MOST_STATES` (`--states`), and the fill stops there: then it bounds what the states
nearest to out reach, which is evidence, not a verdict. For each grasp: the states filled, the
highest, farthest and nearest to the other end the cube got, and how the fill ended.
"""

from __future__ import annotations

import argparse
import collections
import heapq
import itertools
import math
import time
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

import workbench as wb
from workbench.cases import load_cases
from workbench.task import EndPlanner, TaskOptions, resting_placement

STEPS = np.array([0.01, 0.01, 0.01, math.radians(2.0), 0.02])
"""The fill's step along x, y, z (m), yaw and the chest (rad)."""
JUMP = 0.3
"""Most a joint may turn (rad) between neighbouring states of one family."""
SAME = 0.05
"""Two states of one grid point whose joints are all within this (rad) are one."""
ESCAPE_RISE = 0.10
"""How high (m) above where it rests the cube must get to count as out."""
AT_OTHER_END = np.array([1.0, 1.0, 3.0, 1.0])
"""Within how many steps (x, y, z, yaw) of the other end's resting placement the cube is
there: beside it and at most 3 cm up, where that end's lift would meet it."""
MOST_STATES = 20_000
"""States filled from one grasp before the fill stops (neither closed nor escaped)."""


@dataclass(frozen=True)
class Fill:
    """What one flood fill found."""

    states: int
    highest: float
    """How high (m) above where it rests the cube got."""
    farthest: float
    """How far (m) across the table the cube got."""
    nearest: float
    """How near (m, across the table) the cube got to the other end's resting placement."""
    verdict: str
    """"closed", "escaped" or "stopped" (at MOST_STATES)."""


def chest_index(scene) -> int:
    """The q index of the redundant joint (the Nextage's chest)."""
    return int(np.argmax(np.abs(scene.redundant_direction)))


def solve_arms(scene, cube: pin.SE3, q: np.ndarray, held: np.ndarray) -> np.ndarray | None:
    """q with both hands on the cube's hooks, the `held` joints (a mask) unchanged (damped
    least squares from q, within the limits), or None when it does not converge.
    `workbench.grasp`'s IK moves every joint that moves a hand; here the chest is a
    coordinate of the fill and must stay where the grid puts it."""
    model, data = scene.model, scene.data().model
    targets = scene.hook_placements(cube)
    frames = (scene.left_hand_id, scene.right_hand_id)
    error, jacobian = np.empty(12), np.empty((12, model.nv))
    diagonal = np.arange(12) * 13  # flat indices of a 12x12 diagonal
    for _ in range(30):
        pin.computeJointJacobians(model, data, scene.pin_q(q))
        for row, frame, target in zip((0, 6), frames, targets):
            current = pin.updateFramePlacement(model, data, frame)
            error[row : row + 6] = pin.log6(current.actInv(target)).vector
            jacobian[row : row + 6] = pin.getFrameJacobian(model, data, frame, pin.LOCAL)
        if error @ error < 1e-10:
            return q
        jacobian[:, held] = 0.0
        normal = jacobian @ jacobian.T
        normal.flat[diagonal] += 1e-6
        step = jacobian.T @ np.linalg.solve(normal, error)
        q = np.clip(q + np.clip(step, -0.2, 0.2), scene.lower, scene.upper)
    return None


def placement_at(resting: pin.SE3, offset: tuple[int, ...]) -> pin.SE3:
    """The cube at grid `offset` (x, y, z, yaw; the chest is not the cube's) from `resting`."""
    shift = np.asarray(offset[:3]) * STEPS[:3]
    turn = pin.utils.rotate("z", offset[3] * STEPS[3])
    return pin.SE3(turn @ resting.rotation, resting.translation + shift)


def grid_offset(resting: pin.SE3, other: pin.SE3) -> np.ndarray:
    """Where `other` is (x, y, z, yaw, in steps) on the grid of the fill from `resting`."""
    shift = (other.translation - resting.translation) / STEPS[:3]
    turn = pin.log3(other.rotation @ resting.rotation.T)[2] / STEPS[3]
    return np.array([*shift, turn])


def flood(
    scene, resting: pin.SE3, other: pin.SE3, q_grasp: np.ndarray, most_states: int = MOST_STATES
) -> Fill:
    """The flood fill from one grasp of the resting cube toward up or the `other` end,
    stopped at `most_states` (see the module docstring)."""
    target = grid_offset(resting, other)
    up = ESCAPE_RISE / STEPS[2]
    chest = chest_index(scene)
    held = ~scene.moves_a_hand
    held[chest] = True
    chest_rest = q_grasp[chest]
    origin = (0, 0, 0, 0, 0)
    found = {origin: [q_grasp]}
    # Best first: the state nearest to out is expanded next, so an escape is found in
    # about as many states as steps; a fill that closes holds the same states either way.
    queue = [(0.0, 0, origin, q_grasp)]
    highest = farthest = 0.0
    nearest = math.hypot(*(target[:2] * STEPS[:2]))
    moves = [
        tuple(sign if axis == index else 0 for index in range(5))
        for axis, sign in itertools.product(range(5), (1, -1))
    ]
    count = 1
    while queue:
        _, _, here, q_here = heapq.heappop(queue)
        for move in moves:
            there = tuple(a + b for a, b in zip(here, move))
            if there[2] < 0:  # below where it rests: in the table
                continue
            start = q_here.copy()
            start[chest] = chest_rest + there[4] * STEPS[4]
            if not scene.lower[chest] <= start[chest] <= scene.upper[chest]:
                continue
            cube = placement_at(resting, there)
            q = solve_arms(scene, cube, start, held)
            if q is None or np.abs(q - q_here)[scene.moves_a_hand].max() > JUMP:
                continue
            if any(np.abs(q - seen).max() <= SAME for seen in found.get(there, ())):
                continue
            if scene.collides(q, cube, clearance=0.0):
                continue
            found.setdefault(there, []).append(q)
            count += 1
            rise = there[2] * STEPS[2]
            slide = math.hypot(there[0] * STEPS[0], there[1] * STEPS[1])
            highest, farthest = max(highest, rise), max(farthest, slide)
            away = (np.asarray(there[:2]) - target[:2]) * STEPS[:2]
            nearest = min(nearest, math.hypot(*away))
            # Steps beyond "at the other end" along x, y, z and yaw.
            gap = np.abs(np.asarray(there[:4]) - target) - AT_OTHER_END
            gap[2] = there[2] - AT_OTHER_END[2]
            gap = np.maximum(gap, 0.0)
            if rise >= ESCAPE_RISE or not gap.any():
                return Fill(count, highest, farthest, nearest, "escaped")
            if count >= most_states:
                return Fill(count, highest, farthest, nearest, "stopped")
            # Nearest to out first: up, or the other end (steps, the yaw's counted too).
            heapq.heappush(queue, (min(up - there[2], gap.sum()), count, there, q))
    return Fill(count, highest, farthest, nearest, "closed")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cases", help="case file (TOML)")
    parser.add_argument("case", help="the case's name")
    parser.add_argument("end", choices=("start", "goal"))
    parser.add_argument("--grasp-restarts", type=int, default=TaskOptions().grasp_restarts)
    parser.add_argument(
        "--draws", type=int, default=0, help="also grasps from this many uniform IK draws"
    )
    parser.add_argument(
        "--states", type=int, default=MOST_STATES, help="states filled before a fill stops"
    )
    arguments = parser.parse_args()
    case = load_cases(arguments.cases).case(arguments.case)
    scene = wb.Scene(case.scenario, wb.ensure_assets().package_dir)
    placement, other = (
        (case.start, case.goal) if arguments.end == "start" else (case.goal, case.start)
    )
    resting = resting_placement(case.scenario, placement)
    other_resting = resting_placement(case.scenario, other)
    options = TaskOptions(grasp_restarts=arguments.grasp_restarts)
    ends = EndPlanner(scene, options, wb.CarryOptions(), np.random.default_rng(0), None, None)
    grasps = list(ends.grasps(arguments.end, resting, None))
    if arguments.draws:
        from boxed_in import drawn_grasps  # beside this script, on its sys.path

        grasps += drawn_grasps(scene, resting, arguments.draws, np.random.default_rng(0))
    print(f"{arguments.case} {arguments.end}: {len(grasps)} grasps")
    fills = []
    for index, q in enumerate(grasps):
        started = time.perf_counter()
        fill = flood(scene, resting, other_resting, q, arguments.states)
        fills.append(fill)
        print(
            f"  grasp {index:3d} (chest {q[chest_index(scene)]:+.2f}): {fill.verdict:7s} "
            f"{fill.states:6d} states, at most "
            f"{fill.highest * 100:4.1f} cm up, {fill.farthest * 100:4.1f} cm across and "
            f"{fill.nearest * 100:4.1f} cm from the other end "
            f"({time.perf_counter() - started:.1f} s)"
        )
    verdicts = collections.Counter(fill.verdict for fill in fills)
    print(
        ", ".join(f"{count} {verdict}" for verdict, count in sorted(verdicts.items()))
        + f"; the cube at most {max((f.highest for f in fills), default=0) * 100:.1f} cm up"
        + f" and {min((f.nearest for f in fills), default=0) * 100:.1f} cm from the other end"
    )


if __name__ == "__main__":
    main()
