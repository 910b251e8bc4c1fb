"""`verify_task_plan`: the independent check of a task plan, phase by phase."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from workbench.grasp import (
    verify_grasp,
)
from workbench.joint_path import (
    coarse_to_fine,
    segment_is_free,
)
from workbench.path import GraspPath
from workbench.placement import Placement
from workbench.planner import (
    verify_path,
)
from workbench.scene import Scene, format_pairs
from workbench.task.plan import (
    HELD_PHASES,
    PHASES,
    Phase,
    TaskPlan,
    TaskTolerances,
    TaskVerdict,
    resting_placement,
)


def verify_task_plan(
    scene: Scene,
    phases: tuple[Phase, ...] | TaskPlan,
    start: Placement,
    goal: Placement,
    q_rest: np.ndarray | None = None,
    tolerances: TaskTolerances = TaskTolerances(),
) -> TaskVerdict:
    """Check a task plan independently of how it was made, phase by phase:

    - the phases are PHASES, in order, the held ones holding the cube and the others not;
    - the robot starts and ends at `q_rest`; each phase starts where the last ended;
    - the cube rests on the table at the start until the lift and at the goal after the
      set-down (`resting_placement`);
    - held phases (lift, carry, set down) pass `verify_path` (dense verified grasps);
    - free phases: every waypoint within limits, and every straight line between two
      checked every `collision_step` rad, free of the table, the obstacles and the robot
      itself; the hands keep `hands_clearance` off the cube in the approach and retreat,
      and touch it only at the grasp while closing or releasing, moving on straight lines.
    """
    if isinstance(phases, TaskPlan):
        phases = phases.phases
    q_rest = scene.q_rest if q_rest is None else np.asarray(q_rest, dtype=float)
    names = tuple(p.name for p in phases)
    if names != PHASES:
        return TaskVerdict(False, "phases", f"phases {names}, expected {PHASES}")
    for phase in phases:
        if phase.held != (phase.name in HELD_PHASES) or len(phase.path) < 2:
            return TaskVerdict(False, "phases", f"{phase.name}: malformed", phase.name)

    scenario = scene.scenario
    pick, place = resting_placement(scenario, start), resting_placement(scenario, goal)
    ends = [("approach", 0, q_rest), ("retreat", -1, q_rest)]
    for name, row, q in ends:
        phase = phases[PHASES.index(name)]
        if np.abs(phase.path.q[row] - q).max() > tolerances.continuity:
            return TaskVerdict(False, "wrong_end", f"{name} does not meet the rest posture", name)
    for before, after in zip(phases, phases[1:]):
        q_jump = np.abs(after.path.q[0] - before.path.q[-1]).max()
        cube_jump = np.abs(
            pin.log6(before.path.placements[-1].actInv(after.path.placements[0])).vector
        ).max()
        if max(q_jump, cube_jump) > tolerances.continuity:
            return TaskVerdict(
                False,
                "discontinuous",
                f"{after.name} starts {q_jump:.3g} rad / {cube_jump:.3g} from where "
                f"{before.name} ended",
                after.name,
                0,
            )

    for phase in phases:
        resting = pick if PHASES.index(phase.name) < PHASES.index("carry") else place
        if phase.held:
            first, last = phase.path.placements[0], phase.path.placements[-1]
            if phase.name == "lift" and not _same(first, pick):
                return TaskVerdict(
                    False, "wrong_end", "the lift does not start at the start", "lift"
                )
            if phase.name == "set_down" and not _same(last, place):
                return TaskVerdict(
                    False, "wrong_end", "the set-down does not end at the goal", "set_down"
                )
            if phase.name in ("lift", "set_down"):
                problem = _not_straight_up(phase.path, tolerances.lift)
                if problem:
                    return TaskVerdict(False, "lift", f"{phase.name}: {problem}", phase.name)
            verdict = verify_path(scene, phase.path, first, last, tolerances.path)
            if not verdict.ok:
                return TaskVerdict(
                    False, "held", f"{phase.name}: {verdict.message}", phase.name, verdict.index
                )
            if not path_interpolation_is_free(
                scene, phase.path, tolerances.collision_step, tolerances.held_clearance
            ):
                return TaskVerdict(
                    False,
                    "collision",
                    f"{phase.name}: touches something between two waypoints",
                    phase.name,
                )
            continue
        verdict = _verify_free(scene, phase, resting, tolerances)
        if not verdict.ok:
            return verdict
    return TaskVerdict(True, "ok", "every phase verified")


def _not_straight_up(path: GraspPath, rise: float) -> str:
    """What is wrong with a lift (or a set-down) that should carry the cube straight up (or
    down) by at least `rise`: "" when nothing is."""
    first, last = path.placements[0], path.placements[-1]
    for index, placement in enumerate(path.placements):
        offset = first.actInv(placement)
        if (
            np.abs(offset.translation[:2]).max() > 1e-6
            or np.abs(pin.log3(offset.rotation)).max() > 1e-6
        ):
            return f"waypoint {index} is off the vertical line"
    height = abs(float(last.translation[2] - first.translation[2]))
    if height < rise - 1e-9:
        return f"the cube rises {height * 100:.1f} cm, less than {rise * 100:.1f} cm"
    return ""


def _verify_free(scene: Scene, phase: Phase, resting: pin.SE3, tolerances: TaskTolerances):
    name, q = phase.name, phase.path.q
    if not all(_same(p, resting) for p in phase.path.placements):
        return TaskVerdict(False, "wrong_end", f"{name}: the cube is not at rest", name)
    # Closing and releasing, the hands touch the cube at the grasp only, and keep clear of
    # it at the pre-grasp; the approach and the retreat keep them clear all the way.
    hands_on = name in ("close", "release")
    grasp_row = len(q) - 1 if name == "close" else 0
    pregrasp_row = len(q) - 1 - grasp_row
    for index, configuration in enumerate(q):
        if not scene.within_limits(configuration):
            joints = ", ".join(scene.limit_violations(configuration))
            return TaskVerdict(False, "limits", f"{name} {index}: outside {joints}", name, index)
        if hands_on and index == grasp_row:
            grasp = verify_grasp(scene, configuration, resting, tolerances.path.grasp)
            if not grasp.ok:
                return TaskVerdict(False, "not_grasped", f"{name}: {grasp.message}", name, index)
            continue
        hands = 0.0 if hands_on and index != pregrasp_row else tolerances.hands_clearance
        if scene.collides(configuration, resting, tolerances.clearance, hands):
            pairs = format_pairs(
                scene.collision_pairs(configuration, resting, tolerances.clearance, hands)
            )
            reason = "hands_on_cube" if "cube" in pairs else "collision"
            return TaskVerdict(False, reason, f"{name} waypoint {index}: {pairs}", name, index)

    def is_free(c) -> bool:
        hands = None if hands_on else tolerances.hands_clearance
        return not scene.collides(c, resting, tolerances.clearance, hands)

    for index in range(1, len(q)):
        if not segment_is_free(is_free, q[index - 1], q[index], tolerances.collision_step):
            return TaskVerdict(
                False,
                "collision",
                f"{name}: collides between waypoints {index - 1} and {index}",
                name,
                index,
            )
    if hands_on:
        hands = scene.hand_positions(q)
        for side in range(2):
            line = _distance_to_line(hands[:, side], hands[0, side], hands[-1, side])
            if line.max() > tolerances.line:
                index = int(np.argmax(line))
                return TaskVerdict(
                    False,
                    "off_line",
                    f"{name}: a hand {line.max() * 1e3:.1f} mm off its straight line",
                    name,
                    index,
                )
    return TaskVerdict(True, "ok", f"{name} verified", name)


def path_interpolation_is_free(
    scene: Scene, path: GraspPath, step: float, clearance: float
) -> bool:
    """Whether the motion between each two waypoints of a held path (joints and cube
    interpolated) keeps `clearance` from the table and the obstacles (and touches nothing
    else), checked every `step` rad of the joint that moves most, coarse to fine."""
    for index in range(1, len(path)):
        q_a, q_b = path.q[index - 1], path.q[index]
        before = path.placements[index - 1]
        twist = pin.log6(before.actInv(path.placements[index]))
        count = max(1, math.ceil(np.abs(q_b - q_a).max() / step))
        for fraction in coarse_to_fine(count):
            if fraction == 1.0:
                continue  # the waypoint itself is verified
            q = q_a + fraction * (q_b - q_a)
            if scene.collides(q, before * pin.exp6(fraction * twist), clearance):
                return False
    return True


def _distance_to_line(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    direction = b - a
    length2 = max(float(direction @ direction), 1e-30)
    along = np.clip((points - a) @ direction / length2, 0.0, 1.0)
    return np.linalg.norm(points - (a + along[:, None] * direction), axis=1)


def _same(a: pin.SE3, b: pin.SE3, tolerance: float = 1e-6) -> bool:
    return bool(np.abs(pin.log6(a.actInv(b)).vector).max() <= tolerance)
