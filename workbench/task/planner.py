"""`plan_task`: both ends, the carry between them, the check, and planning again."""

from __future__ import annotations

import collections
import dataclasses
import threading
import time

import numpy as np

from workbench.events import EventSink, PhaseStarted
from workbench.path import GraspPath
from workbench.placement import Placement, nearest_yaws
from workbench.planner import (
    CarryOptions,
    PlanResult,
    plan_straight,
    plan_transport,
)
from workbench.scene import Scene, format_pairs
from workbench.task.ends import FAMILY_GAP, End, EndPlanner, Failed
from workbench.task.plan import (
    BOXED_IN_RISE,
    PHASES,
    Phase,
    TaskOptions,
    TaskPlan,
    TaskTolerances,
    raised,
    resting_placement,
)
from workbench.task.verify import path_interpolation_is_free, verify_task_plan

_END_OF_PHASE = {
    **dict.fromkeys(("approach", "close", "lift"), "start"),
    **dict.fromkeys(("set_down", "release", "retreat"), "goal"),
}
"""The end of the task (`TaskPlanner.ends`) that plans each phase but the carry."""

_SHARE = 0.1
"""The first carry search's share of `TaskOptions.time_limit`; each next one may take twice
the one before, and no more than an even share of what is left. A search that finds a path
finds it soon (every one of the 168 that did on anywhere.toml, across_wall.toml and
obstacles.toml, 2 seeds, in at most 0.8 s), and one that runs on seldom does: a fresh one
(another grasp, a matched end) is the better use of the time."""


def plan_task(
    scene: Scene,
    start: Placement,
    goal: Placement,
    q_rest: np.ndarray | None = None,
    options: TaskOptions = TaskOptions(),
    rng: np.random.Generator | None = None,
    on_event: EventSink | None = None,
    cancel: threading.Event | None = None,
    carry: CarryOptions = CarryOptions(),
    grasp_hints: tuple[np.ndarray | None, np.ndarray | None] = (None, None),
) -> TaskPlan:
    """Plan the whole task (see the module docstring), from the rest posture `q_rest`
    (default the scene's) back to it. `grasp_hints` are grasps near the start and goal
    (the grasp stage's) to start the IK from; `carry` tunes the carry planner. The whole
    plan (the ends and every carry attempt together) takes at most `options.time_limit`."""
    planner = TaskPlanner(
        scene,
        options,
        carry,
        rng if rng is not None else np.random.default_rng(0),
        on_event,
        cancel,
    )
    q_rest = scene.q_rest if q_rest is None else np.asarray(q_rest, dtype=float)
    plan = planner.run(start, goal, q_rest, grasp_hints)
    if plan.reason == "cancelled" and planner.cancel.expired():  # the ends ran out of time
        limit = f"{options.time_limit:g} s"
        message = f"no task plan in {limit}: the ends took it all (task.time_limit bounds it)"
        return dataclasses.replace(plan, reason="timeout", message=message)
    return plan


class TimeUp:
    """A cancel token that also trips at `deadline` (time.perf_counter)."""

    def __init__(self, cancel, deadline: float):
        self.cancel, self.deadline = cancel, deadline

    def expired(self) -> bool:
        """The deadline has passed (and the caller did not cancel)."""
        return time.perf_counter() > self.deadline and not (
            self.cancel is not None and self.cancel.is_set()
        )

    def is_set(self) -> bool:
        called_off = self.cancel is not None and self.cancel.is_set()
        return called_off or time.perf_counter() > self.deadline


class TaskPlanner(EndPlanner):
    """The whole task: both ends (`EndPlanner`), then the carry between them, verified and
    planned again where the check refuses a phase. `plan_task` is its entry point.

    `TaskOptions.time_limit` bounds the whole task plan, what the user waits for: the
    ends and every carry attempt together (each attempt gets its share: `_SHARE`).
    The ends' cancel token (`self.cancel`) trips at the deadline; the carry's search gets the
    caller's and stops at its time limit, saying what it grew meanwhile."""

    def __init__(self, scene, options: TaskOptions, carry: CarryOptions, rng, on_event, cancel):
        deadline = TimeUp(cancel, time.perf_counter() + options.time_limit)
        super().__init__(scene, options, carry, rng, on_event, deadline)
        self.deadline = deadline.deadline
        self.caller_cancel = cancel
        self.resting: dict[str, object] = {}
        """The resting placements of the cube at the "start" and the "goal" (`run`)."""
        self.q_rest: np.ndarray | None = None
        self.matched: list[str] = []
        """The ends planned again, matched to the other's grasp (`replace_matched`)."""
        self.original: dict[str, End] | None = None
        """Both ends as chosen before the first match."""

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
                raise Failed("rest_in_collision", f"the rest posture collides: {pairs}")
            self.resting, self.q_rest = {"start": pick, "goal": place}, q_rest
            ends = {
                "start": self.ends("start", pick, q_rest, hints[0]),
                "goal": self.ends("goal", place, q_rest, hints[1]),
            }
            chosen = {}
            for end, planned in ends.items():
                chosen[end] = next(planned)
                phases.update(chosen[end].phases(end))
            matched_first = self.match_families(ends, chosen, phases)
            self.emit(PhaseStarted("carry"))
            tolerances = TaskTolerances.for_task(options)
            for _ in range(options.carry_attempts):
                carry, carry_seconds = self.carry(ends, chosen, phases, matched_first)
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
        except Failed as failure:
            return finish(failure.reason, failure.message)
        return finish(
            "not_verified",
            f"the task plan failed its check ({verdict.phase}, {verdict.reason}) however often "
            f"it was planned again: {verdict.message}. This is a bug: please report it with "
            "the scenario and the seed",
        )

    def carry(self, ends, chosen, phases, matched_first: str | None) -> tuple[PlanResult, float]:
        """The carry between the `chosen` ends' lifted grasps, planned again (up to
        `carry_attempts` times, the generator running on) while its path grazes something
        between two waypoints (the planner checks each step at a few points, the task every
        `collision_step` rad: `path_interpolation_is_free`), or from the next of an end's
        planned `ends` when the search found that end's tree boxed in (near the chest, a
        grasp's arms can hold the cube in a pocket of placements it cannot leave, while
        another grasp of the same placement carries it away), or afresh when a search ran out
        of its share of the time (`_SHARE`). `chosen` and `phases` follow the ends replaced;
        `matched_first` names the end matched before it (`match_families`), for the note.
        Returns the result and the time of all the attempts."""
        options = self.options
        seconds = 0.0
        replaced: list[str] = []  # the ends planned again, in turn
        before = []  # what the carry's note says came before it
        if matched_first:
            before.append(f"the {matched_first}'s end matched to the other's grasp first")

        def note(attempt: int) -> str:
            said = before + ([f"attempt {attempt + 1}"] if attempt else [])
            if replaced:  # in the order first replaced, each once, with how often
                counts = collections.Counter(replaced)
                again = [what + (f" ({n}x)" if n > 1 else "") for what, n in counts.items()]
                said.append(f"another grasp at the {', then the '.join(again)}")
            return f" ({'; '.join(said)})" if said else ""

        for attempt in range(options.carry_attempts):
            lifted_start, lifted_goal = chosen["start"].lift.path, chosen["goal"].lift.path
            left = self.deadline - time.perf_counter()
            limit = options.time_limit
            if left <= 0:
                raise Failed("timeout", f"carry: no path in {limit:g} s{note(attempt)}")
            # A search's time to a path has a heavy tail: fresh ones beat a stuck one.
            share = min(left / (options.carry_attempts - attempt), limit * _SHARE * 2**attempt)
            if attempt:  # the page says which attempt runs (and times what is left)
                self.emit(PhaseStarted("carry"))
            result = plan_transport(
                self.scene,
                lifted_start.placements[-1],
                lifted_goal.placements[-1],
                lifted_start.q[-1],
                lifted_goal.q[-1],
                self.carry_options,
                self.rng,
                self.emit,
                self.caller_cancel,
                time_limit=share,
            )
            seconds += result.stats.seconds
            self.carry_result = result  # kept on failure too: its trees
            if not result.ok:
                timeout = result.reason == "timeout"
                if attempt + 1 < options.carry_attempts:
                    again = self.replace_boxed(result, ends, chosen, phases)
                    if again:
                        replaced.append(" and the ".join(again) + "'s end")
                        continue
                    if timeout or result.reason == "max_iterations":
                        matched = self.replace_matched(ends, chosen, phases)
                        if matched:
                            replaced.append(f"{matched}'s end matched to the other's grasp")
                            continue
                    if timeout:
                        continue  # a fresh search in the time that is left
                said = f"no path in {limit:g} s" if timeout else result.message
                boxed = self.boxed_in(result, (lifted_start, lifted_goal))
                raise Failed(result.reason, f"carry: {said}{boxed}{note(attempt)}")
            if path_interpolation_is_free(
                self.scene, result.path, options.approach.step, TaskTolerances.held_clearance
            ):
                message = result.message + note(attempt)
                return dataclasses.replace(result, message=message), seconds
        raise Failed(
            "collision",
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

    def match_families(self, ends, chosen, phases) -> str | None:
        """Before the first carry: when a moving joint of the chosen ends' lifted grasps
        turns more than `FAMILY_GAP` between them, match an end to the other's grasp
        (`replace_matched`) at once, rather than after a search that seldom succeeds; the
        name of the end matched, or None."""
        start, goal = (chosen[end].lift.path.q[-1] for end in ("start", "goal"))
        if self.gaps(start, [goal])[0] <= FAMILY_GAP:
            return None
        return self.replace_matched(ends, chosen, phases)

    def replace_matched(self, ends, chosen, phases) -> str | None:
        """After a carry search that ran out of its time (or iterations) without a boxed-in
        tree: plan one end again from a grasp warm-started from the other end's (the same
        family of arm postures), and return its name; None when neither end can be matched any more.
        The ends' grasps are found independently, and one of them can be in another family
        (a wrist turned half a turn the other way, the chest turned far round) that the held
        cube cannot reach without passing a singularity, which the carry's search seldom
        finds: anywhere-085 seed 1, its start's left wrist at -3.14 rad and the goal's at 0,
        ran out of time three times, and carries in 0.14 s once the goal's grasp is found
        from the start's. The goal is matched to the start first, then the start to the
        goal's grasp as it was first planned; a match is planned from the grasps in the
        other's family only (`match`)."""
        if self.original is None:
            self.original = dict(chosen)
        for end, other in (("goal", "start"), ("start", "goal")):
            if end in self.matched:
                continue
            self.matched.append(end)
            reference = self.original[other]  # the other end as it was first planned
            if chosen[other] is not reference:
                chosen[other] = reference
                phases.update(reference.phases(other))
            found = self.match(end, reference)
            if found is not None:
                chosen[end], ends[end] = found
                phases.update(chosen[end].phases(end))
                return end
        return None

    def match(self, end: str, reference: End):
        """The `end` planned again from the other end's grasp of its resting cube
        (`reference`), only from grasps in its family (within `FAMILY_GAP`), as (its first
        End, the generator of the next), or None."""
        grasp = reference.lift.path.q[0]
        planned = self.ends(end, self.resting[end], self.q_rest, grasp, family=grasp)
        try:
            found = next(planned, None)
        except Failed as failure:
            if failure.reason == "cancelled":
                raise
            return None
        return None if found is None else (found, planned)

    def boxed_in(self, result: PlanResult, lifted: tuple[GraspPath, GraspPath]) -> str:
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
