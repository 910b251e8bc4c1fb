"""The task plan's words: its phases, options, tolerances, candidates and result."""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from workbench.joint_path import (
    JointPathOptions,
)
from workbench.options import AT_LEAST_ONE, NON_NEGATIVE, POSITIVE, OptionError, check_ranges
from workbench.path import GraspPath
from workbench.placement import Placement
from workbench.planner import (
    PathTolerances,
    PlanResult,
    PlanStats,
)
from workbench.scenario import Scenario
from workbench.trajectory import TrajectoryTolerances

PHASES = ("approach", "close", "lift", "carry", "set_down", "release", "retreat")
"""The phases of a task, in order."""
HELD_PHASES = frozenset({"lift", "carry", "set_down"})
"""The phases during which the hands hold the cube."""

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
task plans its end again from another grasp (`TaskPlanner.replace_boxed`), and a final
failure's message names each such tree, with what stops the cube straight above its root."""

LIFT_MARGIN = 0.01
"""How much short of `TaskOptions.lift_height` (m) a lift may stop, and the cube still count
as lifted (`verify_task_plan`, `control.verify_delivery`)."""


@dataclass(frozen=True)
class TaskOptions:
    """The task plan as a whole (its time limit) and the phases around the carry
    (`--set task.FIELD=...`; the carry's own options are `planner.CarryOptions`)."""

    time_limit: float = 10.0
    """Seconds for the whole task plan: the ends and every carry attempt together (each
    attempt gets its share, see `carry_attempts`), what the user waits for. `--time-limit`
    sets it too, unless `--set task.time_limit` gives another."""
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
    carry_attempts: int = 5
    """Carries planned in turn: again while the path found touches something between two
    waypoints (checked every `approach.step` rad; the planner checks a few points), from
    another grasp of an end whose tree the search found boxed in (`BOXED_IN_RISE`), from an
    end matched to the other's grasp, and afresh when a search ran out of its share of the
    time (the first a tenth of `time_limit`, each next up to twice the one before)."""

    def __post_init__(self) -> None:
        check_ranges(
            self,
            time_limit=POSITIVE,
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
    path: GraspPath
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
    """Which grasp of the placement, in the order `TaskPlanner.grasps` tries them (0: the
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
    def path(self) -> GraspPath | None:
        """Every waypoint of the task, phase after phase, each once (a phase's first
        waypoint is the one before's last): the whole motion, for display."""
        if not self.phases:
            return None
        return GraspPath(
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
