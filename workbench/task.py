"""The pick-and-place task as one plan: approach, close, lift, carry, set down, release, retreat.

`plan_task` plans every motion of the robot before anything moves, so what the page and
the recording show is what the simulated robot does (the controller only tracks it):

- approach (rest posture -> pre-grasp at the start): free, in joint space
  (`joint_path.plan_joint_path`: the straight line when it is free, else RRT-Connect);
- close (pre-grasp -> grasp): both hands on straight lines onto their hooks;
- lift: the cube straight up by `lift_height` (verified grasps every step, like the carry),
  or by at least `lift_height - LIFT_MARGIN` where the arms stop it (`_TaskPlanner.ends`);
- carry: the grasp-constrained RRT-Connect (`planner.plan_transport`) between the lifted
  start and the lifted goal;
- set_down, release, retreat: the goal's lift, close and approach, run backwards.

The cube is picked and placed where it lies on the table: at the scenario's placement,
`RESTING_MARGIN` above the table top (the simulator's resting height), not the lab's 5 mm
gap. The planner works out both ends first (they are small and can fail for simple
reasons), then the carry between them. Close in front of the chest, a grasp can lift the
cube into a pocket of placements that its arms cannot leave (the upper arms against the
chest) while another grasp of the same placement, on another stretch of the chest's
self-motion, carries it away: when the carry's search finds an end's tree boxed in, that end
is planned again from its next grasp outside the pocket (`TaskOptions.carry_attempts`).

Pre-grasps are candidates, not one guess. For each grasp of the cube (the IK's first, then
the redundant joints turned: the Nextage's chest), the hands open from their hooks along
several directions (outward, against the hands' approach directions, raised, tilted toward or away
from the robot) and standoffs; a candidate is kept when the hands reach it on straight lines
free of collisions (and of the cube once off it). The approach planner is tried on the kept
candidates in order of cost (the straight line from rest on all of them first, the search on
the best few). When every candidate fails, the reason says, for each, what failed.

Yaw is an angle: the goal's yaw is taken as the turn nearest the start's, so a goal at
yaw + 2 pi k plans exactly as at yaw. The cube is symmetric under a half turn, but its hooks
are not interchangeable here: an end graspable only with the hands swapped is reported as
`swapped_hands`.

`verify_task_plan` checks a plan independently, phase by phase; `plan_task` reports `ok`
only when it passes.
"""

from __future__ import annotations

import collections
import dataclasses
import itertools
import math
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from workbench.events import EventSink, PathFound, PhaseStarted
from workbench.grasp import (
    SELF_MOTION_SPACING,
    GraspOptions,
    arm_indices,
    joints_at_limits,
    self_motion_grasps,
    solve_grasp,
    solve_hands,
    verify_grasp,
)
from workbench.joint_path import (
    JointPathOptions,
    coarse_to_fine,
    plan_joint_path,
    segment_is_free,
)
from workbench.options import AT_LEAST_ONE, NON_NEGATIVE, POSITIVE, OptionError, check_ranges
from workbench.path import Path
from workbench.placement import Placement, nearest_yaws
from workbench.planner import (
    PathTolerances,
    PlanOptions,
    PlanResult,
    PlanStats,
    plan_straight,
    plan_transport,
    verify_path,
)
from workbench.scenario import Scenario
from workbench.scene import Scene, format_pairs
from workbench.trajectory import TrajectoryTolerances

PHASES = ("approach", "close", "lift", "carry", "set_down", "release", "retreat")
"""The phases of a task, in order."""
HELD_PHASES = frozenset({"lift", "carry", "set_down"})
"""The phases during which the hands hold the cube."""
_END_OF_PHASE = {
    **dict.fromkeys(("approach", "close", "lift"), "start"),
    **dict.fromkeys(("set_down", "release", "retreat"), "goal"),
}
"""The end of the task (`_TaskPlanner.ends`) that plans each phase but the carry."""

REASONS = (
    "ok",
    "rest_in_collision",
    "unreachable",
    "joint_limits",
    "collision",
    "not_converged",
    "swapped_hands",
    "lift_blocked",
    "set_down_blocked",
    "no_pregrasp",
    "approach_blocked",
    "retreat_blocked",
    "timeout",
    "max_iterations",
    "cancelled",
    "not_verified",
)
"""Why a task plan fails: the grasp's own words at either end (the message says which),
the phases around the carry, the carry planner's own reasons, or the final check."""

RESTING_MARGIN = 0.001
"""Height (m) of a resting cube's bottom above the table top in the simulator (pybullet's
collision margins; measured 0.99 mm): where the hands take and leave it."""

BOXED_IN_RISE = 0.05
"""A tree of a failed carry that never rose this much (m) above its root is boxed in: the
task plans its end again from another grasp (`_TaskPlanner.replace_boxed`), and a final
failure's message names each such tree, with what stops the cube straight above its root."""

LIFT_MARGIN = 0.01
"""How much short of `TaskOptions.lift_height` (m) a lift may stop, and the cube still count
as lifted (`verify_task_plan`, `control.verify_delivery`)."""

_STEP_GRASP = GraspOptions(restarts=0, explain=False)
_POCKET = 0.1
"""A grasp is in the pocket of a boxed-in tree when each of its moving joints is within this
(rad, two joint steps) of one of the tree's grasps."""
_LATER_SEARCHES = 2
"""Grasps after an end's first searched one that get a search each (on their cheapest
pre-grasp) when its searches all fail: near the chest the first grasp can be one with no
free retreat (the arms folded in) while a later one has one (across-013: 9 of seeds 0-9
plan, against 7 when the first grasp took every search)."""
_DISTINCT_GRASP = 0.05
"""Two grasps of one placement are different pre-grasp candidates when some joint differs
by more than this (rad, the planner's default joint step): closer ones would plan the same
motions again."""


@dataclass(frozen=True)
class TaskOptions:
    """The phases around the carry (the carry's own options are `planner.PlanOptions`)."""

    lift_height: float = 0.03
    """How far (m) the cube is lifted straight up after the grasp (and lowered before the
    release): the carry runs between the lifted start and the lifted goal."""
    standoffs: tuple[float, ...] = (0.03, 0.05, 0.02)
    """Distances (m) of the pre-grasp from the hooks, in order of preference."""
    raise_angles: tuple[float, ...] = tuple(math.radians(a) for a in (0.0, 30.0, 60.0, 85.0))
    """Elevations (rad) of the opening direction above the horizontal line between the
    hooks: an obstacle beside a hand can leave room above it (the lab's goal leaves the
    right wrist 2.5 mm above the wall: its hands can only slide up the cube's faces)."""
    tilt_angles: tuple[float, ...] = tuple(math.radians(a) for a in (0.0, 30.0, -30.0, 60.0))
    """Turns (rad) of the opening direction toward the robot (positive) or away from it:
    at the edge of the reach, the hands can only open drawn back toward the body."""
    redundant_turns: tuple[float, ...] = (0.3, -0.3, 0.6, -0.6)
    """Turns (rad) of the robot's redundant joints (the Nextage's chest) that give the other
    grasps of the same placement, tried when the first grasp cannot be lifted or opened (a
    wrist at its limit cannot open)."""
    grasp_restarts: int = 600
    """Random postures (the grasp IK's restarts: around the rest posture, anywhere within
    the limits, and a grasp found with one arm drawn again, in turn) tried after the
    redundant turns and the other free stretches of their self-motions, lazily, each new
    grasp's self-motion followed too: the IK turns the Nextage's chest back toward the
    first grasp's, a random start finds the other families. An end is refused
    (lift_blocked, no_pregrasp) only once its grasps are all tried: near the chest, few
    grasps lift the cube (anywhere-061's goal: 3 of 117)."""
    clearance: float = 0.001
    """Clearance (m) that the free phases keep from the table and obstacles. Less than the
    carry's: the hands leave the cube beside the wall, where the lab's goal grasp leaves
    the right wrist 2.5 mm from it."""
    hands_clearance: float = 0.003
    """How far (m) the hands keep from the cube when they are not holding it."""
    hand_step: float = 0.005
    """Spacing (m) of the IK samples on the hands' straight lines (close, release)."""
    via_heights: tuple[float, ...] = (0.1, 0.2)
    """Heights (m) above the pre-grasp of the hands' posture that a direct approach may go
    through (from the rest posture up and over, then down), before any search."""
    approach: JointPathOptions = JointPathOptions()
    """The joint-space search of the approach and retreat (its `step` is also the spacing of
    the collision checks of every free motion)."""
    searched_candidates: int = 3
    """How many searches (on the pre-grasps in order of cost) the first grasp of an end may
    run when no direct motion from the rest posture reaches a pre-grasp; the next grasps
    run one each (`_LATER_SEARCHES` of them), and as many again each time the carry asks
    the end for another grasp."""
    carry_attempts: int = 3
    """Carries planned in turn: again while the path found touches something between two
    waypoints (checked every `approach.step` rad; the planner checks a few points), and
    from another grasp of an end whose tree the search found boxed in (`BOXED_IN_RISE`)."""

    def __post_init__(self) -> None:
        check_ranges(
            self,
            lift_height=NON_NEGATIVE,
            grasp_restarts=NON_NEGATIVE,
            clearance=NON_NEGATIVE,
            hands_clearance=NON_NEGATIVE,
            hand_step=POSITIVE,
            searched_candidates=NON_NEGATIVE,
            carry_attempts=AT_LEAST_ONE,
        )
        if not self.standoffs or min(self.standoffs) <= 0:
            raise OptionError("TaskOptions.standoffs", "must be positive distances, at least one")
        for name in ("raise_angles", "tilt_angles"):
            if not getattr(self, name):
                raise OptionError(f"TaskOptions.{name}", "must hold at least one angle")


@dataclass(frozen=True)
class TaskTolerances:
    """What `verify_task_plan` accepts."""

    path: PathTolerances = PathTolerances()
    """The held phases (lift, carry, set down), as `planner.verify_path` checks paths."""
    clearance: float = 0.001
    """Clearance (m) the free phases must keep from the table and obstacles."""
    held_clearance: float = TrajectoryTolerances.clearance
    """Clearance (m) the held phases keep between waypoints (`path_interpolation_is_free`):
    the trajectory's, which runs close to those lines."""
    hands_clearance: float = 0.003
    """How far (m) the hands must keep from the cube while they do not hold it."""
    collision_step: float = 0.003
    """Largest joint change (rad) between the checks of the free motions."""
    line: float = 0.001
    """Largest distance (m) of a hand from its straight line while closing or releasing."""
    continuity: float = 1e-9
    """Largest jump (rad, m) between the end of a phase and the start of the next."""
    lift: float = TaskOptions().lift_height - LIFT_MARGIN
    """Smallest rise (m) of the lift and of the set-down, both straight up (`for_task`)."""

    @staticmethod
    def for_task(options: TaskOptions) -> TaskTolerances:
        """The tolerances for a task planned with `options` (its lift height)."""
        return TaskTolerances(lift=max(0.0, options.lift_height - LIFT_MARGIN))


@dataclass(frozen=True)
class Phase:
    """One phase of a task plan: waypoints of the robot (`path.q`) and of the cube
    (`path.placements`, the resting placement when it is not held). Consecutive waypoints
    are joined by straight joint-space lines (free phases) or are dense grasps (held)."""

    name: str
    path: Path
    held: bool
    seconds: float
    """Planning time."""
    message: str = ""
    """How it was found (e.g. "straight line", "4 vertices after 31 iterations")."""


@dataclass(frozen=True)
class Candidate:
    """A pre-grasp tried at one end of the task, and what became of it."""

    end: str
    """"start" or "goal"."""
    grasp: int
    """Which grasp of the placement, in the order `_TaskPlanner.grasps` tries them (0: the
    IK's first)."""
    standoff: float
    raise_angle: float
    tilt_angle: float
    reason: str
    """"ok" (used), "collision", "joint_limits", "ik" (the hands cannot follow the line),
    "approach_blocked", "not_tried"."""
    message: str = ""
    """What failed, in words (collision pairs, joints at their limits); filled in when
    every candidate of the end failed."""
    q: np.ndarray | None = field(default=None, repr=False, compare=False)
    """Where the opening failed."""
    hands_clearance: float | None = field(default=None, repr=False, compare=False)

    def describe(self) -> str:
        return (
            f"grasp {self.grasp}, {self.standoff * 100:.0f} cm out, raised "
            f"{math.degrees(self.raise_angle):.0f} deg, "
            f"tilted {math.degrees(self.tilt_angle):.0f} deg"
        )


@dataclass(frozen=True)
class TaskVerdict:
    ok: bool
    reason: str
    """"ok", "phases" (missing or out of order), "discontinuous", "wrong_end", "held"
    (a held phase fails `verify_path`), "limits", "collision", "hands_on_cube",
    "off_line", "not_grasped"."""
    message: str
    phase: str | None = None
    index: int | None = None
    """The offending waypoint of that phase."""


@dataclass(frozen=True)
class TaskPlan:
    """The outcome of `plan_task`: `ok` only when `verify_task_plan` accepted the phases."""

    ok: bool
    reason: str
    """One of REASONS."""
    message: str
    phases: tuple[Phase, ...] = ()
    """In task order; all of PHASES when ok, those planned so far otherwise."""
    carry: PlanResult | None = field(default=None, repr=False)
    """The carry planner's result (its trees and statistics), when it ran."""
    candidates: tuple[Candidate, ...] = field(default=(), repr=False)
    seconds: float = 0.0

    def phase(self, name: str) -> Phase | None:
        return next((p for p in self.phases if p.name == name), None)

    def figures(self) -> dict:
        """The task's time and waypoints, each phase's, the pre-grasp candidates' verdicts
        (counted by reason), and the carry's search figures (`PlanResult.figures`) under
        the names the benchmark reports have always had (``carry_seconds``...)."""
        searched = self.carry or PlanResult(False, "not_run", "", None, (), PlanStats())
        carry = searched.figures()
        candidates = collections.Counter(candidate.reason for candidate in self.candidates)
        return {
            "seconds": self.seconds,
            "carry_ok": self.carry is not None and self.carry.ok,
            "carry_seconds": carry["seconds"],
            "first_path_seconds": carry["first_path_seconds"],
            "search_seconds": carry["search_seconds"],
            "shortcut_seconds": carry["shortcut_seconds"],
            "densify_seconds": carry["densify_seconds"],
            "iterations": carry["iterations"],
            "waypoints": self.waypoints,
            "carry_waypoints": carry["waypoints"],
            "path_length_m": carry["path_length_m"],
            "nodes": carry["nodes"],
            "ik_calls": carry["ik_calls"],
            "collision_checks": carry["collision_checks"],
            "phases": {
                phase.name: {
                    "seconds": phase.seconds,
                    "waypoints": len(phase.path),
                    "message": phase.message,
                }
                for phase in self.phases
            },
            "pregrasp_candidates": dict(candidates),
        }

    @property
    def waypoints(self) -> int:
        """Waypoints of all the phases (each phase's first is the previous one's last)."""
        return sum(len(p.path) for p in self.phases)

    @property
    def path(self) -> Path | None:
        """Every waypoint of the task, phase after phase, each once (a phase's first
        waypoint is the one before's last): the whole motion, for display."""
        if not self.phases:
            return None
        return Path(
            tuple(x for i, p in enumerate(self.phases) for x in p.path.placements[(i > 0) :]),
            np.concatenate([p.path.q[(i > 0) :] for i, p in enumerate(self.phases)]),
        )

    def phase_starts(self) -> list[int]:
        """Index in `path` of each phase's first waypoint."""
        return np.cumsum([0] + [len(p.path) - 1 for p in self.phases[:-1]]).tolist()


def resting_placement(scenario: Scenario, placement: Placement) -> pin.SE3:
    """The cube at `placement`'s position and yaw, lying on the table top (`RESTING_MARGIN`)."""
    x, y, _ = placement.xyz
    z = scenario.table_surface_z + scenario.cube.size[2] / 2 + RESTING_MARGIN
    return Placement((x, y, z), placement.yaw).se3()


def raised(placement: pin.SE3, height: float) -> pin.SE3:
    return pin.SE3(placement.rotation, placement.translation + np.array([0.0, 0.0, height]))


def plan_task(
    scene: Scene,
    start: Placement,
    goal: Placement,
    q_rest: np.ndarray | None = None,
    options: TaskOptions = TaskOptions(),
    rng: np.random.Generator | None = None,
    on_event: EventSink | None = None,
    cancel: threading.Event | None = None,
    carry: PlanOptions = PlanOptions(),
    grasp_hints: tuple[np.ndarray | None, np.ndarray | None] = (None, None),
) -> TaskPlan:
    """Plan the whole task (see the module docstring), from the rest posture `q_rest`
    (default the scene's) back to it. `grasp_hints` are grasps near the start and goal
    (the grasp stage's) to start the IK from; `carry` tunes the carry planner."""
    planner = _TaskPlanner(
        scene,
        options,
        carry,
        rng if rng is not None else np.random.default_rng(0),
        on_event,
        cancel,
    )
    q_rest = scene.q_rest if q_rest is None else np.asarray(q_rest, dtype=float)
    return planner.run(start, goal, q_rest, grasp_hints)


class _Failed(Exception):
    """A phase cannot be planned: the task's reason and message."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason, self.message = reason, message


@dataclass
class _End:
    """One end of the task as planned, in the pick's direction (rest -> pre-grasp ->
    grasp -> lifted); the goal's end is run backwards."""

    free: Phase
    close: Phase
    lift: Phase

    def phases(self, end: str) -> dict[str, Phase]:
        """The task's phases of this end (the goal's run backwards), by name."""
        if end == "start":
            return {"approach": self.free, "close": self.close, "lift": self.lift}
        return {
            "set_down": _reversed(self.lift, "set_down"),
            "release": _reversed(self.close, "release"),
            "retreat": _reversed(self.free, "retreat"),
        }


class _TaskPlanner:
    def __init__(self, scene, options: TaskOptions, carry: PlanOptions, rng, on_event, cancel):
        self.scene, self.options, self.carry_options = scene, options, carry
        self.rng, self.cancel = rng, cancel
        self.emit = on_event or (lambda event: None)
        self.candidates: list[Candidate] = []
        self.carry_result: PlanResult | None = None
        self.direct_seconds = 0.0
        """Time spent on the direct motions while choosing pre-grasps (the free phase's)."""
        self.moving = np.ones(scene.model.nv, dtype=bool)
        self.moving[scene.still_indices] = False  # e.g. a head: moves nothing that collides
        self.pockets: dict[str, list[np.ndarray]] = {"start": [], "goal": []}
        """Per end, the grasps of each of its trees found boxed in."""

    def run(self, start: Placement, goal: Placement, q_rest, hints) -> TaskPlan:
        started = time.perf_counter()
        scene, options = self.scene, self.options
        scenario = scene.scenario
        start_yaw, goal_yaw = nearest_yaws(start.yaw, goal.yaw)
        pick = resting_placement(scenario, Placement(start.xyz, start_yaw))
        place = resting_placement(scenario, Placement(goal.xyz, goal_yaw))
        phases: dict[str, Phase] = {}

        def finish(reason: str, message: str) -> TaskPlan:
            ordered = tuple(phases[name] for name in PHASES if name in phases)
            return TaskPlan(
                reason == "ok",
                reason,
                message,
                ordered,
                self.carry_result,
                tuple(self.candidates),
                time.perf_counter() - started,
            )

        try:
            if scene.collides(q_rest, pick, options.clearance, options.hands_clearance):
                pairs = format_pairs(scene.collision_pairs(q_rest, pick, options.clearance))
                raise _Failed("rest_in_collision", f"the rest posture collides: {pairs}")
            ends = {
                "start": self.ends("start", pick, q_rest, hints[0]),
                "goal": self.ends("goal", place, q_rest, hints[1]),
            }
            chosen = {}
            for end, planned in ends.items():
                chosen[end] = next(planned)
                phases.update(chosen[end].phases(end))
            self.emit(PhaseStarted("carry"))
            tolerances = TaskTolerances.for_task(options)
            for _ in range(options.carry_attempts):
                carry, carry_seconds = self.carry(ends, chosen, phases)
                phases["carry"] = Phase("carry", carry.path, True, carry_seconds, carry.message)
                plan = finish("ok", "")
                verdict = verify_task_plan(scene, plan.phases, start, goal, q_rest, tolerances)
                if verdict.ok:
                    summary = ", ".join(f"{p.name} {len(p.path)}" for p in plan.phases)
                    return finish("ok", f"{plan.waypoints} waypoints ({summary})")
                # A check that fails is a reason to plan that end (or the carry) again.
                end = _END_OF_PHASE.get(verdict.phase)
                if end is not None:
                    other = next(ends[end], None)
                    if other is None:
                        break
                    chosen[end] = other
                    phases.update(other.phases(end))
        except _Failed as failure:
            return finish(failure.reason, failure.message)
        return finish(
            "not_verified",
            f"the task plan failed its check ({verdict.phase}, {verdict.reason}) however often "
            f"it was planned again: {verdict.message}. This is a bug: please report it with "
            "the scenario and the seed",
        )

    def carry(self, ends, chosen, phases) -> tuple[PlanResult, float]:
        """The carry between the `chosen` ends' lifted grasps, planned again (up to
        `carry_attempts` times, the generator running on) while its path grazes something
        between two waypoints (the planner checks each step at a few points, the task every
        `collision_step` rad: `path_interpolation_is_free`), or from the next of an end's
        planned `ends` when the search found that end's tree boxed in (near the chest, a
        grasp's arms can hold the cube in a pocket of placements it cannot leave, while
        another grasp of the same placement carries it away). `chosen` and `phases` follow
        the ends replaced. Returns the result and the time of all the attempts."""
        options = self.options
        seconds = 0.0
        replaced: list[str] = []  # the ends planned again, in turn

        def note(attempt: int) -> str:
            if not attempt:
                return ""
            again = f"; another grasp at the {', then the '.join(replaced)}" if replaced else ""
            return f" (attempt {attempt + 1}{again})"

        for attempt in range(options.carry_attempts):
            lifted_start, lifted_goal = chosen["start"].lift.path, chosen["goal"].lift.path
            result = plan_transport(
                self.scene,
                lifted_start.placements[-1],
                lifted_goal.placements[-1],
                lifted_start.q[-1],
                lifted_goal.q[-1],
                self.carry_options,
                self.rng,
                self.emit,
                self.cancel,
            )
            seconds += result.stats.seconds
            self.carry_result = result  # kept on failure too: its trees
            if not result.ok:
                if attempt + 1 < options.carry_attempts:
                    again = self.replace_boxed(result, ends, chosen, phases)
                    if again:
                        replaced.append(" and the ".join(again) + "'s end")
                        continue
                boxed = self.boxed_in(result, (lifted_start, lifted_goal))
                raise _Failed(result.reason, f"carry: {result.message}{boxed}{note(attempt)}")
            if path_interpolation_is_free(
                self.scene, result.path, options.approach.step, TaskTolerances.held_clearance
            ):
                message = result.message + note(attempt)
                return dataclasses.replace(result, message=message), seconds
        raise _Failed(
            "not_verified",
            f"carry: each of {options.carry_attempts} paths touches something between two of "
            f"its waypoints (checked every {options.approach.step * 1e3:.0f} mrad)",
        )

    def replace_boxed(self, result: PlanResult, ends, chosen, phases) -> list[str]:
        """Replace each chosen end whose tree the failed search left boxed in by the next
        of its planned `ends`, which leave out the grasps lifted into that tree's pocket
        (`in_pocket`); the names of the ends replaced."""
        replaced = []
        for end, tree in _boxed_trees(result):
            self.pockets[end].append(tree.q)
            other = next(ends[end], None)
            if other is not None:
                chosen[end] = other
                phases.update(other.phases(end))
                replaced.append(end)
        return replaced

    def in_pocket(self, end: str, q: np.ndarray) -> bool:
        """Whether the lifted grasp q is in the pocket of one of the end's boxed-in trees."""
        return any(self.gaps(q, pocket).min() <= _POCKET for pocket in self.pockets[end])

    def gaps(self, q: np.ndarray, others) -> np.ndarray:
        """The largest difference (rad) of a moving joint between q and each of `others`:
        the still joints (a head) change nothing that the task plans."""
        return np.abs(np.asarray(others) - q)[:, self.moving].max(axis=1)

    def boxed_in(self, result: PlanResult, lifted: tuple[Path, Path]) -> str:
        """When the carry's search failed: each tree that never rose `BOXED_IN_RISE` above
        its root (the lifted start or goal), with what stops its grasp straight above the
        root, so that a person can check why (near the chest, the upper arms)."""
        notes = []
        for end, tree in _boxed_trees(result):
            path = lifted[0] if end == "start" else lifted[1]
            root = path.placements[-1]
            up = plan_straight(
                self.scene, root, raised(root, BOXED_IN_RISE), path.q[-1], self.carry_options
            )
            above = "" if up.ok else f" (straight up, its grasp {up.message})"
            notes.append(
                f"the {end}'s tree ({len(tree)} nodes) rose at most {_rise(tree) * 100:.1f} cm "
                f"above the lifted {end}{above}"
            )
        return "; " + "; ".join(notes) if notes else ""

    # ------------------------------------------------------------------ one end

    def ends(self, end: str, resting: pin.SE3, q_rest, hint) -> Iterator[_End]:
        """Grasp, lift, pre-grasp and free motion at one end (see `_End`), lazily, one
        grasp after another: for each grasp in turn, the lift, then its pre-grasps by cost,
        then the free motion to one. Raises `_Failed` (why) when no grasp gives any."""
        options = self.options
        planned = 0
        names = (
            ("lift", "close", "approach") if end == "start" else ("set_down", "release", "retreat")
        )
        lift_name, close_name, free_name = names
        self.emit(PhaseStarted(lift_name))
        lifted = raised(resting, options.lift_height)
        lift_failures, search_failures, started_phases = [], [], set()
        budgets = self.search_budgets()
        for index, q_grasp in enumerate(self.grasps(end, resting, hint)):
            clock = time.perf_counter()
            lift = plan_straight(
                self.scene, resting, lifted, q_grasp, self.carry_options, self.cancel
            )
            if lift.reason == "cancelled":
                raise _Failed("cancelled", "cancelled")
            lift = self.stopped_short(lift)
            lift_seconds = time.perf_counter() - clock
            if not lift.ok:
                lift_failures.append(lift.message)
                continue
            if self.in_pocket(end, lift.path.q[-1]):
                continue
            for name in (close_name, free_name):
                if name not in started_phases:
                    started_phases.add(name)
                    self.emit(PhaseStarted(name))
            clock, self.direct_seconds = time.perf_counter(), 0.0
            kept, direct = self.pregrasps(end, index, resting, q_grasp, q_rest)
            close_seconds = time.perf_counter() - clock - self.direct_seconds
            if not kept:
                continue
            clock = time.perf_counter() - self.direct_seconds  # the direct motions' checks too
            if direct is not None:
                chosen, vertices = direct
                found = (
                    chosen,
                    vertices,
                    "straight line" if len(vertices) == 2 else "via the hands raised",
                )
                self.settle(kept, chosen)
            else:
                budget = budgets.pop(0) if budgets else 0
                found = self.searched_motion(resting, q_rest, kept, budget, search_failures)
            if found is None:
                continue
            chosen, free_path, free_message = found
            candidate, opening = kept[chosen]
            phases = _End(
                free=Phase(
                    free_name,
                    Path((resting,) * len(free_path), free_path),
                    False,
                    time.perf_counter() - clock,
                    free_message,
                ),
                close=Phase(
                    close_name,
                    Path((resting,) * len(opening), opening[::-1]),
                    False,
                    close_seconds,
                    f"hands {candidate.describe()}",
                ),
                lift=Phase(lift_name, lift.path, True, lift_seconds, lift.message),
            )
            for phase in (phases.lift, phases.close, phases.free):
                path = phase.path if end == "start" else _reversed_path(phase.path)
                self.emit(PathFound(path, 0, phase.seconds, phase.name))
            planned += 1
            yield phases
            budgets = self.search_budgets()
        if planned:
            return
        if not started_phases:
            reason = "lift_blocked" if end == "start" else "set_down_blocked"
            counts = collections.Counter(lift_failures)
            raise _Failed(
                reason,
                f"the cube cannot be lifted {options.lift_height * 100:.0f} cm at the {end} by "
                f"any of {len(lift_failures)} grasps: "
                + "; ".join(f"{text} ({n}x)" for text, n in counts.most_common(3)),
            )
        tried = [c for c in self.candidates if c.end == end]
        if not any(c.reason in ("ok", "approach_blocked", "not_tried") for c in tried):
            message = self.no_pregrasp_message(end, resting, tried)
            if lift_failures:
                message += f"; {len(lift_failures)} more grasps cannot lift the cube"
            raise _Failed("no_pregrasp", message)
        which = "approach" if end == "start" else "retreat"
        raise _Failed(
            f"{which}_blocked",
            f"no free {which} between the rest posture and a pre-grasp at the {end}: no "
            f"straight line reaches any, and the search failed ({'; '.join(search_failures)})",
        )

    def search_budgets(self) -> list[int]:
        """The searches of the approach or retreat that each grasp of an end may run in turn
        (the grasps whose pre-grasps no direct motion reaches): `searched_candidates` for
        the first, then one each for the next `_LATER_SEARCHES` (none when it is 0)."""
        first = self.options.searched_candidates
        return [first] + [1] * _LATER_SEARCHES if first else []

    def stopped_short(self, lift: PlanResult) -> PlanResult:
        """A lift that the arms stopped (the upper arms against the chest, close in front of
        it) at least `lift_height - LIFT_MARGIN` up, as a lift to where it stopped, once
        `verify_path` accepts that part; any other failed lift as it is. Near the chest a
        grasp of the stretch of self-motion that leads away (and up) can be one that rises
        2 cm straight up but not 3, while the grasps that rise 3 cm are boxed in there."""
        path = lift.path
        if lift.reason != "blocked" or path is None or len(path) < 2:
            return lift
        first, last = path.placements[0], path.placements[-1]
        rise = float(last.translation[2] - first.translation[2])
        if rise < self.options.lift_height - LIFT_MARGIN - 1e-9:
            return lift
        if not verify_path(self.scene, path, first, last).ok:
            return lift
        message = f"{len(path)} waypoints, {rise * 100:.1f} cm (the line up {lift.message})"
        return dataclasses.replace(lift, ok=True, reason="ok", message=message)

    def pregrasps(self, end, grasp, resting, q_grasp, q_rest):
        """The pre-grasps of one grasp whose opening is free, by cost, as (kept, direct):
        kept a list of (candidate, opening path from the grasp), up to the first that a
        direct motion from the rest posture reaches (direct: its index and the motion's
        vertices), else all (direct: None)."""
        kept = []
        for standoff, raise_angle, tilt in _openings(self.options):
            self.check_cancel()
            path, reason, q_failed, hands = self.opening(
                resting, q_grasp, standoff, raise_angle, tilt
            )
            candidate = Candidate(end, grasp, standoff, raise_angle, tilt, reason)
            if path is None:
                self.candidates.append(
                    dataclasses.replace(candidate, q=q_failed, hands_clearance=hands)
                )
                continue
            kept.append((candidate, path))
            lines = self.direct_motion(resting, q_rest, path[-1])
            if lines is not None:
                return kept, (len(kept) - 1, lines)
        return kept, None

    def grasps(self, end: str, resting: pin.SE3, hint):
        """The grasps of the resting cube to try, lazily: the IK's first, then the ones
        with the redundant joints turned, then those on other free stretches of their
        self-motions (`self_motion_grasps`), then from random postures, each followed by
        the other stretches of its self-motion (distinct ones only)."""
        scene, options = self.scene, self.options
        first = solve_grasp(scene, resting, hint, rng=self.rng)
        if not first.ok and hint is not None:
            # The hint (a grasp 4 mm higher) can lead the IK into the arms' self-contact.
            first = solve_grasp(scene, resting, None, rng=self.rng)
        if not first.ok and first.reason != "collision":
            raise self.no_grasp(end, resting, hint, first)
        # A first grasp that collides is on the hooks within the limits: the postures below
        # (arms drawn again, the self-motion) can still clear it.
        found = [first.q] if first.ok else []

        def distinct(q) -> bool:
            return not found or bool(self.gaps(q, found).min() > _DISTINCT_GRASP)

        if first.ok:
            yield first.q
        model = scene.model
        turned = [first.q + turn * scene.redundant_direction for turn in options.redundant_turns]
        spread = GraspOptions().restart_spread
        arms = arm_indices(scene)
        low, high = scene.sampling_bounds  # a turn about the rest for continuous joints

        def posture(index: int) -> np.ndarray:
            # Around the rest posture, anywhere within the limits, and a grasp found with
            # one arm drawn again within its limits, in turn: close to the chest the free,
            # liftable grasps are in families (elbows, wrists) that the draws around the
            # rest posture seldom reach (anywhere-061's goal: 0 of 3 seeds, against 3).
            if index % 3 == 0:
                return scene.q_rest + self.rng.normal(0.0, spread, model.nv)
            if index % 3 == 1:
                return self.rng.uniform(low, high)
            bases = found or [first.q]
            q = bases[index // 3 % len(bases)].copy()
            arm = arms[index // 3 % 2]
            q[arm] = self.rng.uniform(low[arm], high[arm])
            return q

        if not first.ok:  # its self-motion can leave the collision (the chest turning)
            for other in self_motion_grasps(scene, resting, first.q, spacing=SELF_MOTION_SPACING):
                if distinct(other):
                    found.append(other)
                    yield other
        for start in turned:
            other = solve_grasp(scene, resting, start, _STEP_GRASP)
            if other.ok and distinct(other.q):
                found.append(other.q)
                yield other.q
        swept = 0  # how many of `found` have had their self-motions followed
        for index in range(options.grasp_restarts + 1):  # the last: only the sweeps
            for q in found[swept:]:
                swept += 1
                for other in self_motion_grasps(scene, resting, q, spacing=SELF_MOTION_SPACING):
                    if distinct(other):
                        found.append(other)
                        yield other
            if index < options.grasp_restarts:
                other = solve_grasp(scene, resting, posture(index), _STEP_GRASP)
                if other.ok and distinct(other.q):
                    found.append(other.q)
                    yield other.q
        if not found:
            raise self.no_grasp(end, resting, hint, first)

    def no_grasp(self, end: str, resting: pin.SE3, hint, first) -> _Failed:
        """Why an end has no grasp: the first attempt's reason, or `swapped_hands` when
        the cube turned by half a turn would be graspable."""
        message = f"no grasp at the {end}: {first.message}"
        turned = resting * pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, math.pi), np.zeros(3))
        options = GraspOptions(explain=False)
        if solve_grasp(self.scene, turned, hint, options, rng=self.rng).ok:
            return _Failed(
                "swapped_hands",
                f"{message}; turned by half a turn, with the hands swapped, it would be "
                "graspable (the hooks are not interchangeable)",
            )
        return _Failed(first.reason, message)

    def opening(self, resting, q_grasp, standoff, raise_angle, tilt):
        """The hands' straight lines from the grasp out to one pre-grasp: (path from the
        grasp, "ok", None, None), or (None, reason, the failing q, the hands' clearance
        checked there) so that a failure can be explained later."""
        scene, options = self.scene, self.options
        hooks = scene.hook_placements(resting)
        toward_robot = np.array(scene.scenario.robot_base.xyz) - resting.translation
        toward_robot[2] = 0.0
        toward_robot /= max(np.linalg.norm(toward_robot), 1e-9)
        offsets = []
        for hook, approach in zip(hooks, scene.approach):
            outward = -(hook.rotation @ approach)  # the hands come in along their approach
            outward[2] = 0.0
            outward /= np.linalg.norm(outward)
            horizontal = math.cos(tilt) * outward + math.sin(tilt) * toward_robot
            up = np.array([0.0, 0.0, math.sin(raise_angle)])
            offsets.append(standoff * (math.cos(raise_angle) * horizontal + up))
        count = max(1, math.ceil(standoff / options.hand_step))
        path = [np.asarray(q_grasp, dtype=float)]

        def is_free(q) -> bool:
            return not scene.collides(q, resting, options.clearance)

        for index in range(1, count + 1):
            s = index / count
            targets = [
                pin.SE3(hook.rotation, hook.translation + s * offset)
                for hook, offset in zip(hooks, offsets)
            ]
            hands = solve_hands(scene, targets, path[-1])
            if not hands.ok:
                reason = "joint_limits" if hands.reason == "joint_limits" else "ik"
                return None, reason, hands.q, None
            q = hands.q
            # Off the hooks the hands must not touch the cube; the pre-grasp keeps clear of it.
            off_cube = options.hands_clearance if index == count else 0.0
            if scene.collides(q, resting, options.clearance, off_cube) or not segment_is_free(
                is_free, path[-1], q, options.approach.step
            ):
                return None, "collision", q, off_cube
            path.append(q)
        return np.array(path), "ok", None, None

    def is_free(self, resting: pin.SE3):
        """The free phases' check: no collision, the hands kept off the resting cube."""
        scene, options = self.scene, self.options
        return lambda q: not scene.collides(q, resting, options.clearance, options.hands_clearance)

    def direct_motion(self, resting, q_rest, q_pre) -> np.ndarray | None:
        """The vertices of a direct free motion from the rest posture to the pre-grasp q_pre:
        the straight joint line, else through a posture with the hands `via_heights` above
        the pre-grasp (up and over, then down: the usual way past an obstacle beside the
        cube). None when neither is free."""
        started = time.perf_counter()
        try:
            return self._direct_motion(resting, q_rest, q_pre)
        finally:
            self.direct_seconds += time.perf_counter() - started

    def _direct_motion(self, resting, q_rest, q_pre) -> np.ndarray | None:
        scene, step = self.scene, self.options.approach.step
        is_free = self.is_free(resting)
        if segment_is_free(is_free, q_rest, q_pre, step):
            return np.array([q_rest, q_pre])
        hands = scene.hand_placements(q_pre)
        for height in self.options.via_heights:
            up = [pin.SE3(h.rotation, h.translation + np.array([0.0, 0.0, height])) for h in hands]
            via = solve_hands(scene, up, q_pre)
            if (
                via.ok
                and is_free(via.q)
                and segment_is_free(is_free, via.q, q_pre, step)
                and segment_is_free(is_free, q_rest, via.q, step)
            ):
                return np.array([q_rest, via.q, q_pre])
        return None

    def searched_motion(self, resting, q_rest, kept, budget: int, failures: list[str]):
        """(index into kept, joint path rest -> pre-grasp, message) by up to `budget`
        joint-space searches, on kept's pre-grasps in turn (again from the first when there
        are fewer: a fresh search often succeeds where one failed), or None (the searches'
        messages added to failures)."""
        scene, options = self.scene, self.options
        for attempt in range(max(0, budget)):
            index = attempt % len(kept)
            candidate, opening = kept[index]
            result = plan_joint_path(
                self.is_free(resting),
                q_rest,
                opening[-1],
                *scene.sampling_bounds,
                self.rng,
                options.approach,
                self.moving,
                self.cancel,
            )
            if result.reason == "cancelled":
                raise _Failed("cancelled", "cancelled")
            if result.ok:
                self.settle(kept, index)
                return index, result.waypoints, f"searched: {result.message}"
            failures.append(f"{candidate.describe()}: {result.message}")
        self.settle(kept, None, tried=min(len(kept), max(0, budget)))
        return None

    def settle(self, kept, chosen: int | None, tried: int = 0):
        """Record the fate of the kept candidates: the chosen one ok, the ones tried before
        it (or the first `tried`, when none is chosen) approach_blocked, the rest not tried."""
        for index, (candidate, _) in enumerate(kept):
            if index == chosen:
                reason = "ok"
            elif index < (chosen if chosen is not None else tried):
                reason = "approach_blocked"
            else:
                reason = "not_tried"
            self.candidates.append(dataclasses.replace(candidate, reason=reason))

    def no_pregrasp_message(self, end, resting, tried: list[Candidate]) -> str:
        """What failed for each pre-grasp candidate of one end, grouped: the colliding pairs,
        the joints at their limits, or the hands unable to follow their line."""
        scene, options = self.scene, self.options
        explained = []
        for candidate in tried:
            if candidate.reason == "collision":
                pairs = scene.collision_pairs(
                    candidate.q, resting, options.clearance, candidate.hands_clearance
                )
                text = f"collision: {format_pairs(pairs) or 'between two samples'}"
            elif candidate.reason == "joint_limits":
                text = f"joint_limits: {', '.join(joints_at_limits(scene, candidate.q))}"
            else:
                text = "the hands cannot follow the line"
            explained.append(dataclasses.replace(candidate, message=text))
        self.candidates = [c for c in self.candidates if c.end != end] + explained
        counts = collections.Counter(c.message for c in explained)
        grasps = len({c.grasp for c in explained})
        details = "; ".join(f"{text} ({n}x)" for text, n in counts.most_common(4))
        more = len(counts) - 4
        return (
            f"no collision-free pre-grasp at the {end}: {len(explained)} openings of {grasps} "
            f"grasp{'s' if grasps != 1 else ''} tried: {details}"
            + (f"; {more} more" if more > 0 else "")
        )

    def check_cancel(self):
        if self.cancel is not None and self.cancel.is_set():
            raise _Failed("cancelled", "cancelled")


def _openings(options: TaskOptions):
    """(standoff, raise, tilt) in order of cost: the sum of the preference ranks."""
    ranked = itertools.product(
        enumerate(options.standoffs),
        enumerate(options.raise_angles),
        enumerate(options.tilt_angles),
    )
    ordered = sorted(ranked, key=lambda c: (c[0][0] + c[1][0] + c[2][0], c[1][0], c[2][0]))
    return [(s, r, t) for (_, s), (_, r), (_, t) in ordered]


def _rise(tree) -> float:
    """How far (m) a planner tree rose above its root."""
    return float(tree.positions[:, 2].max() - tree.positions[0, 2])


def _boxed_trees(result: PlanResult):
    """(end, tree) for each tree of a search that ran out of iterations or time without
    rising `BOXED_IN_RISE` above its root."""
    if result.reason not in ("max_iterations", "timeout"):
        return []
    return [
        (end, tree)
        for end, tree in zip(("start", "goal"), result.trees)
        if len(tree) and _rise(tree) < BOXED_IN_RISE
    ]


def _reversed_path(path: Path) -> Path:
    return Path(path.placements[::-1], path.q[::-1].copy())


def _reversed(phase: Phase, name: str) -> Phase:
    return Phase(name, _reversed_path(phase.path), phase.held, phase.seconds, phase.message)


# ---------------------------------------------------------------------------- verification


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


def _not_straight_up(path: Path, rise: float) -> str:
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


def path_interpolation_is_free(scene: Scene, path: Path, step: float, clearance: float) -> bool:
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
