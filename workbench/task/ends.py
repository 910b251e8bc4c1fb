"""One end of the task (the pick's, or the place's run backwards): its grasps, lifted,
opened to pre-grasps, reached from the rest posture (`EndPlanner.ends`)."""

from __future__ import annotations

import collections
import dataclasses
import itertools
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from workbench.events import PathFound, PhaseStarted
from workbench.grasp import (
    SELF_MOTION_SPACING,
    GraspOptions,
    arm_indices,
    joints_at_limits,
    self_motion_grasps,
    solve_grasp,
    solve_hands,
)
from workbench.joint_path import (
    plan_group_by_group,
    plan_joint_path,
    segment_is_free,
)
from workbench.path import GraspPath
from workbench.planner import (
    CarryOptions,
    PlanResult,
    plan_straight,
    verify_path,
)
from workbench.scene import format_pairs
from workbench.task.plan import (
    LIFT_MARGIN,
    Candidate,
    Phase,
    TaskOptions,
    raised,
)

_STEP_GRASP = GraspOptions(restarts=0, explain=False)
FAMILY_GAP = np.pi
"""How far (rad) a moving joint of two grasps may turn between them and the two still be in
one family of arm postures (`EndPlanner.ends`); the ends are matched before the first carry
when their lifted grasps are farther apart (`TaskPlanner.match_families`). More than half a
turn is a wrist turned the other way, which the carry's search seldom joins: anywhere-085
seed 1 spent 6.5 s of its 10 on two such searches and carried in 0.1 s once its start was
matched to the goal's grasp."""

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


class Failed(Exception):
    """A phase cannot be planned: the task's reason and message."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason, self.message = reason, message


@dataclass
class End:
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


class EndPlanner:
    """The planning of the task's two ends, and the state they share (the rng, the
    candidates tried, the pockets of boxed-in trees); `TaskPlanner` adds the carry."""

    def __init__(self, scene, options: TaskOptions, carry: CarryOptions, rng, on_event, cancel):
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

    def in_pocket(self, end: str, q: np.ndarray) -> bool:
        """Whether the lifted grasp q is in the pocket of one of the end's boxed-in trees."""
        return any(self.gaps(q, pocket).min() <= _POCKET for pocket in self.pockets[end])

    def gaps(self, q: np.ndarray, others) -> np.ndarray:
        """The largest difference (rad) of a moving joint between q and each of `others`:
        the still joints (a head) change nothing that the task plans."""
        return np.abs(np.asarray(others) - q)[:, self.moving].max(axis=1)

    def ends(self, end: str, resting: pin.SE3, q_rest, hint, family=None) -> Iterator[End]:
        """Grasp, lift, pre-grasp and free motion at one end (see `End`), lazily, one
        grasp after another: for each grasp in turn, the lift, then its pre-grasps by cost,
        then the free motion to one; with a `family` (a grasp), only the grasps within
        `FAMILY_GAP` of it. Raises `Failed` (why) when no grasp gives any."""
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
            if family is not None and self.gaps(q_grasp, [family])[0] > FAMILY_GAP:
                continue
            clock = time.perf_counter()
            lift = plan_straight(
                self.scene, resting, lifted, q_grasp, self.carry_options, self.cancel
            )
            if lift.reason == "cancelled":
                raise Failed("cancelled", "cancelled")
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
            phases = End(
                free=Phase(
                    free_name,
                    GraspPath((resting,) * len(free_path), free_path),
                    False,
                    time.perf_counter() - clock,
                    free_message,
                ),
                close=Phase(
                    close_name,
                    GraspPath((resting,) * len(opening), opening[::-1]),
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
            raise Failed(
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
            raise Failed("no_pregrasp", message)
        which = "approach" if end == "start" else "retreat"
        raise Failed(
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

    def no_grasp(self, end: str, resting: pin.SE3, hint, first) -> Failed:
        """Why an end has no grasp: the first attempt's reason, or `swapped_hands` when
        the cube turned by half a turn would be graspable."""
        message = f"no grasp at the {end}: {first.message}"
        turned = resting * pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, math.pi), np.zeros(3))
        options = GraspOptions(explain=False)
        if solve_grasp(self.scene, turned, hint, options, rng=self.rng).ok:
            return Failed(
                "swapped_hands",
                f"{message}; turned by half a turn, with the hands swapped, it would be "
                "graspable (the hooks are not interchangeable)",
            )
        return Failed(first.reason, message)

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
        messages added to failures). A search of every joint at once that fails is followed
        by one that moves one arm (and the chest) and then the other (`plan_group_by_group`):
        with both elbows a few mm from the chest, two narrow passages at once defeat the
        first (anywhere-048's start)."""
        scene, options = self.scene, self.options
        for attempt in range(max(0, budget)):
            index = attempt % len(kept)
            candidate, opening = kept[index]
            arguments = (self.is_free(resting), q_rest, opening[-1], *scene.sampling_bounds)
            result = plan_joint_path(
                *arguments, self.rng, options.approach, self.moving, self.cancel
            )
            if not result.ok and result.reason != "cancelled":
                failures.append(f"{candidate.describe()}: {result.message}")
                result = plan_group_by_group(
                    *arguments,
                    self.rng,
                    arm_indices(scene),
                    options.approach,
                    self.moving,
                    self.cancel,
                )
            if result.reason == "cancelled":
                raise Failed("cancelled", "cancelled")
            if result.ok:
                self.settle(kept, index)
                return index, result.waypoints, f"searched: {result.message}"
            failures.append(f"{candidate.describe()}, one arm at a time: {result.message}")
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
            raise Failed("cancelled", "cancelled")


def _openings(options: TaskOptions):
    """(standoff, raise, tilt) in order of cost: the sum of the preference ranks."""
    ranked = itertools.product(
        enumerate(options.standoffs),
        enumerate(options.raise_angles),
        enumerate(options.tilt_angles),
    )
    ordered = sorted(ranked, key=lambda c: (c[0][0] + c[1][0] + c[2][0], c[1][0], c[2][0]))
    return [(s, r, t) for (_, s), (_, r), (_, t) in ordered]


def _reversed_path(path: GraspPath) -> GraspPath:
    return GraspPath(path.placements[::-1], path.q[::-1].copy())


def _reversed(phase: Phase, name: str) -> Phase:
    return Phase(name, _reversed_path(phase.path), phase.held, phase.seconds, phase.message)
