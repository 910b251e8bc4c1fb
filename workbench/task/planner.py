"""`plan_task`: both ends, the carry between them, the check, and planning again."""

from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np

from workbench.events import EventSink, PhaseStarted
from workbench.path import Path
from workbench.placement import Placement, nearest_yaws
from workbench.planner import (
    PlanOptions,
    PlanResult,
    plan_straight,
    plan_transport,
)
from workbench.scene import Scene, format_pairs
from workbench.task.ends import EndPlanner, Failed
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
    planner = TaskPlanner(
        scene,
        options,
        carry,
        rng if rng is not None else np.random.default_rng(0),
        on_event,
        cancel,
    )
    q_rest = scene.q_rest if q_rest is None else np.asarray(q_rest, dtype=float)
    return planner.run(start, goal, q_rest, grasp_hints)


class TaskPlanner(EndPlanner):
    """The whole task: both ends (`EndPlanner`), then the carry between them, verified and
    planned again where the check refuses a phase. `plan_task` is its entry point."""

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
        except Failed as failure:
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
                raise Failed(result.reason, f"carry: {result.message}{boxed}{note(attempt)}")
            if path_interpolation_is_free(
                self.scene, result.path, options.approach.step, TaskTolerances.held_clearance
            ):
                message = result.message + note(attempt)
                return dataclasses.replace(result, message=message), seconds
        raise Failed(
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
