"""The carry planner's search (`workbench.planner`): RRT-Connect over the cube's upright
poses, each edge walked in verified grasp steps; its trees, and its straight walks."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable

import numpy as np
import pinocchio as pin

from workbench.events import PathFound, PathImproved, Progress, TreeExtended
from workbench.grasp import GraspOptions, solve_grasp, solve_grasp_step, verify_grasp
from workbench.path import GraspPath
from workbench.placement import Placement, nearest_yaws
from workbench.planner_types import BETWEEN, STEP_SPACING, CarryOptions, PlanResult, PlanStats, Tree
from workbench.planner_verify import verify_path
from workbench.results import said_once
from workbench.scene import format_pairs

_HALVINGS = 4
"""A walk halves a step whose IK or check fails at most this many times (down to 1/16 of
a step) before it gives up there: each halving costs an IK call, and past a sixteenth of a
step what blocks it is an obstacle or a limit, not the step's length."""
_STEP_BUDGET = 8
"""A walk of n steps takes at most this many times n: halved steps are shorter, so there
are more of them; a bound, so that a walk that keeps halving never loops forever."""
_JOIN_SPACING = 0.8
"""Re-grasping in place (`CarrySearch.join`) interpolates q in steps of this share of the
joint step: the IK of each step moves the joints off the interpolation, and the step must
still be within the joint step after it (`CarrySearch.close`)."""
_PROBE_STEPS = 0.25
"""How far `CarrySearch.why_blocked` looks ahead of a blocked walk, in translation steps: a
quarter step, short enough that what it meets is what blocked the walk."""
_PROGRESS_EVERY = 20
"""Iterations between the search's `Progress` events (the page's status line)."""

# The planner's own IK: no random restarts (they would jump away from the warm start),
# no pair names (a full pass over every collision pair) in the hot loop.
STEP_GRASP = GraspOptions(restarts=0, explain=False)
LINE_GRASP = dataclasses.replace(STEP_GRASP, posture_gain=0.0)
"""A straight walk's first IK (`plan_straight`): no pull toward the rest posture either,
which moves a grasp far from it by ~0.04 rad per call however short the step (the lift of
a cube the arms reach at full stretch would exceed the joint step at every step). Where it
fails (a joint at its limit that only the pull moves off) the walk tries the usual one."""


class TreeBuilder:
    """A growing tree: preallocated arrays, doubled when full."""

    def __init__(self, nq: int, yaw_weight: float, capacity: int = 1024):
        self.yaw_weight = yaw_weight
        self.features = np.empty((capacity, 4))  # x, y, z, yaw_weight * yaw
        self.q = np.empty((capacity, nq))
        self.parents = np.empty(capacity, dtype=np.int64)
        self.size = 0

    def add(self, pose: np.ndarray, q: np.ndarray, parent: int) -> int:
        if self.size == len(self.parents):
            self.features = np.concatenate([self.features, np.empty_like(self.features)])
            self.q = np.concatenate([self.q, np.empty_like(self.q)])
            self.parents = np.concatenate([self.parents, np.empty_like(self.parents)])
        index = self.size
        self.features[index, :3] = pose[:3]
        self.features[index, 3] = self.yaw_weight * pose[3]
        self.q[index] = q
        self.parents[index] = parent
        self.size += 1
        return index

    def pose(self, index: int) -> np.ndarray:
        feature = self.features[index]
        return np.array([feature[0], feature[1], feature[2], feature[3] / self.yaw_weight])

    def nearest(self, pose: np.ndarray) -> int:
        target = np.array([pose[0], pose[1], pose[2], self.yaw_weight * pose[3]])
        difference = self.features[: self.size] - target
        return int(np.argmin(np.einsum("ij,ij->i", difference, difference)))

    def branch(self, index: int) -> list[int]:
        """Node indices from the root to `index`."""
        chain = []
        while index >= 0:
            chain.append(index)
            index = int(self.parents[index])
        return chain[::-1]

    def freeze(self) -> Tree:
        n = self.size
        return Tree(
            positions=self.features[:n, :3].copy(),
            yaws=self.features[:n, 3] / self.yaw_weight,
            parents=self.parents[:n].copy(),
            q=self.q[:n].copy(),
        )


class Cancelled(Exception):
    """Raised inside a search when its cancel token is set."""


class CarrySearch:
    """One planning query: holds the counters and the event sink of a single run."""

    def __init__(
        self, scene, options: CarryOptions, rng, on_event, cancel, step_grasps=None, retry=False
    ):
        self.scene = scene
        self.step_grasps = (STEP_GRASP,) if step_grasps is None else step_grasps
        """The IK options of each step, tried in turn until one gives a step."""
        self.retry = retry
        """Whether a step whose guess (extrapolated from the walk so far) fails is tried
        again from the last waypoint. For the straight lines, where a failed step ends the
        line; the search has other ways round, and a quarter more IK calls to lose."""
        self.options = options
        self.rng = rng
        self.emit: Callable = on_event or (lambda event: None)
        self.cancel = cancel
        self.yaw_weight = options.translation_step / options.rotation_step
        self.ik_calls = 0
        self.collision_checks = 0
        self.iteration = 0

    # -------------------------------------------------------------- steps and edges

    def project(self, pose_from, q_from, pose, q_guess=None) -> np.ndarray | None:
        """The verified grasp of the cube at `pose`, warm-started from `q_guess` (default
        `q_from`), or None. None too when it is more than a joint step from `q_from`, or
        when the motion from (pose_from, q_from) collides (`BETWEEN`): waypoints just clear of a
        surface can dip into it between them, and the trajectory passes there."""
        guesses = [q_from if q_guess is None else q_guess]
        if self.retry and q_guess is not None:
            guesses.append(q_from)
        cube = _pose_se3(pose)
        for guess in guesses:
            for options in self.step_grasps:
                self.ik_calls += 1
                q, reason = solve_grasp_step(self.scene, cube, guess, options)
                if reason in ("ok", "collision"):
                    self.collision_checks += 1
                if reason == "ok" and self.close(pose_from, q_from, pose, q):
                    return q
        return None

    def close(self, pose_a, q_a, pose_b, q_b) -> bool:
        """Whether two grasps may be consecutive waypoints: within a joint step, and the
        motion between them clear of collision at `BETWEEN` (halfway first)."""
        if np.abs(q_b - q_a).max() > self.options.joint_step:
            return False
        for fraction in BETWEEN:
            self.collision_checks += 1
            pose = pose_a + fraction * (pose_b - pose_a)
            if self.scene.collides(q_a + fraction * (q_b - q_a), _pose_se3(pose)):
                return False
        return True

    def walk(self, pose_from, q_from, pose_to, max_distance=math.inf, on_step=None):
        """Walk from (pose_from, q_from) toward pose_to in steps, calling on_step(pose, q)
        for each verified step; returns (last pose, last q, reached)."""
        options = self.options
        difference = pose_to - pose_from
        distance = math.hypot(*difference[:3], self.yaw_weight * difference[3])
        if distance > max_distance:
            pose_to = pose_from + difference * (max_distance / distance)
            difference = pose_to - pose_from
        count = max(
            1,
            math.ceil(
                max(
                    math.hypot(*difference[:3]) / options.translation_step,
                    abs(difference[3]) / options.rotation_step,
                )
                - 1e-9
            ),
        )
        pose, q = pose_from, q_from
        velocity = None  # joint motion per unit of `done`: a first-order guess for the IK
        done = 0.0
        for _ in range(_STEP_BUDGET * count):
            if self.cancel is not None and self.cancel.is_set():
                raise Cancelled
            step = 1.0 / count
            for _halving in range(_HALVINGS):
                fraction = min(1.0, done + step)
                candidate = pose_from + difference * fraction
                guess = None if velocity is None else q + velocity * (fraction - done)
                q_next = self.project(pose, q, candidate, guess)
                if q_next is not None:
                    break
                step /= 2
            else:
                return pose, q, False
            velocity = (q_next - q) / (fraction - done)
            pose, q, done = candidate, q_next, fraction
            if on_step is not None:
                on_step(pose, q)
            if done >= 1.0:
                return pose, q, distance <= max_distance
        return pose, q, False

    def join(self, q_from: np.ndarray, q_to: np.ndarray, pose: np.ndarray, on_step=None) -> bool:
        """Move the robot from one grasp of `pose` to another (the grasp is redundant: the
        chest can turn while the hands stay on the hooks), in verified joint steps."""
        gap = float(np.max(np.abs(q_to - q_from)))
        count = math.ceil(gap / (_JOIN_SPACING * self.options.joint_step))
        q = q_from
        for index in range(1, count):
            q_next = self.project(pose, q, pose, q_from + (q_to - q_from) * (index / count))
            if q_next is None:
                return False
            q = q_next
            if on_step is not None:
                on_step(pose, q)
        return self.close(pose, q, pose, q_to)

    # -------------------------------------------------------------- the search

    def straight(self, start, goal, q_start) -> PlanResult:
        started = time.perf_counter()
        start_pose, goal_pose = _end_poses(start, goal)

        def finish(ok, reason, message, path=None) -> PlanResult:
            stats = PlanStats(
                ik_calls=self.ik_calls,
                collision_checks=self.collision_checks,
                search_seconds=time.perf_counter() - started,
            )
            return PlanResult(ok, reason, message, path, (), stats)

        q_start = np.asarray(q_start, dtype=float)
        check = verify_grasp(self.scene, q_start, _pose_se3(start_pose))
        if not check.ok:
            return finish(False, check.reason, f"the first grasp is not valid: {check.message}")
        waypoints = [(start_pose, q_start)]
        try:
            pose, q_last, reached = self.walk(
                start_pose, q_start, goal_pose, on_step=lambda p, q: waypoints.append((p, q))
            )
        except Cancelled:
            return finish(False, "cancelled", "cancelled")
        path = GraspPath.from_waypoints((_pose_se3(p), q) for p, q in waypoints)
        if not reached:
            done = np.linalg.norm(pose[:3] - start_pose[:3]) * 100
            return finish(
                False,
                "blocked",
                f"stopped {done:.1f} cm along the line: "
                f"{self.why_blocked(pose, q_last, goal_pose)}",
                path,
            )
        verdict = verify_path(self.scene, path, _pose_se3(start_pose), _pose_se3(goal_pose))
        if not verdict.ok:
            return finish(False, "not_verified", f"the path failed its check: {verdict.message}")
        return finish(True, "ok", f"{len(path)} waypoints, {path.length_m * 100:.1f} cm", path)

    def why_blocked(self, pose, q, pose_to) -> str:
        """Why a walk from (pose, q) toward pose_to cannot take its next small step: the
        grasp there (its reason: the colliding pairs, the joints at their limits) or the
        joints' jump to it."""
        difference = pose_to - pose
        length = math.hypot(*difference[:3], self.yaw_weight * difference[3])
        ahead = _PROBE_STEPS * self.options.translation_step
        target = pose + difference * min(1.0, ahead / length)
        grasp = solve_grasp(self.scene, _pose_se3(target), q, GraspOptions(restarts=0))
        if not grasp.ok:
            return grasp.message
        jump = float(np.abs(grasp.q - q).max())
        if jump > self.options.joint_step:
            return f"the grasp there is {jump:.2f} rad away (a joint would jump)"
        for fraction in BETWEEN:
            between = q + fraction * (grasp.q - q)
            pairs = self.scene.collision_pairs(
                between, _pose_se3(pose + fraction * (target - pose))
            )
            if pairs:
                return f"the motion to the next step collides: {format_pairs(pairs)}"
        return "no verified grasp a step on"

    def run(self, start, goal, q_start, q_goal, time_limit: float) -> PlanResult:
        """The search from `start` to `goal`, for at most `time_limit` s (`plan_transport`)."""
        started = time.perf_counter()
        scene, options = self.scene, self.options
        start_pose, goal_pose = _end_poses(start, goal)
        trees = [TreeBuilder(scene.model.nv, self.yaw_weight)]
        if options.bidirectional:
            trees.append(TreeBuilder(scene.model.nv, self.yaw_weight))
        stats = {}

        def finish(ok, reason, message, path=None) -> PlanResult:
            stats.setdefault("search_seconds", time.perf_counter() - started)
            return PlanResult(
                ok,
                reason,
                message,
                path,
                tuple(t.freeze() for t in trees),
                PlanStats(
                    iterations=self.iteration,
                    nodes=sum(t.size for t in trees),
                    ik_calls=self.ik_calls,
                    collision_checks=self.collision_checks,
                    **stats,
                ),
            )

        for name, placement in (("start", start), ("goal", goal)):
            if not _upright(placement):
                return finish(
                    False,
                    "not_upright",
                    f"the {name} is tilted: the planner searches upright placements",
                )
        ends = []
        for name, pose, q in (("start", start_pose, q_start), ("goal", goal_pose, q_goal)):
            placement = _pose_se3(pose)
            check = (
                solve_grasp(scene, placement) if q is None else verify_grasp(scene, q, placement)
            )
            if not check.ok:  # the grasp's own reason word; the message says where, once
                detail = said_once(check.reason, check.message)
                return finish(False, check.reason, f"no grasp at the {name}: {detail}")
            q = check.q if q is None else q
            ends.append(np.asarray(q, dtype=float))

        self._add(trees, 0, start_pose, ends[0], -1)
        if options.bidirectional:
            self._add(trees, 1, goal_pose, ends[1], -1)
        low, high = self._bounds(start_pose, goal_pose)
        deadline = started + time_limit
        try:
            meeting = None
            while meeting is None:
                if self.iteration >= options.max_iterations:
                    return finish(
                        False, "max_iterations", f"no path in {options.max_iterations} iterations"
                    )
                if time.perf_counter() > deadline:
                    return finish(False, "timeout", f"no path in {time_limit:g} s")
                meeting = self._iterate(trees, low, high, start_pose, goal_pose, ends)
                self.iteration += 1
                if self.iteration % _PROGRESS_EVERY == 0:
                    self.emit(Progress("plan", None, f"{self.iteration} iterations"))
            stats["search_seconds"] = time.perf_counter() - started
            path = self._path(trees, meeting, ends)
            stats["first_path_seconds"] = stats["search_seconds"]
            stats["first_path_waypoints"] = len(path)
            self.emit(PathFound(path, self.iteration, stats["search_seconds"]))

            clock = time.perf_counter()
            path = self._shortcut(path)
            stats["shortcut_seconds"] = time.perf_counter() - clock
            clock = time.perf_counter()
            path = self._densify(path)
            stats["densify_seconds"] = time.perf_counter() - clock
        except Cancelled:
            return finish(False, "cancelled", "cancelled")

        clock = time.perf_counter()
        verdict = verify_path(scene, path, _pose_se3(start_pose), _pose_se3(goal_pose))
        stats["verify_seconds"] = time.perf_counter() - clock
        if not verdict.ok:
            return finish(
                False, "not_verified", f"the path failed its check: {verdict.message}", path
            )
        self.emit(PathImproved(path, time.perf_counter() - started))
        return finish(True, "ok", f"{len(path)} waypoints, {path.length_m:.2f} m", path)

    def _add(self, trees, tree_index, pose, q, parent) -> int:
        index = trees[tree_index].add(pose, q, parent)
        self.emit(TreeExtended(tree_index, parent, index, _pose_se3(pose), q, self.iteration))
        return index

    def _bounds(self, start_pose, goal_pose):
        options = self.options
        if options.bounds is not None:
            return np.array(options.bounds[0], float), np.array(options.bounds[1], float)
        rest_z = min(start_pose[2], goal_pose[2])
        low = np.minimum(start_pose, goal_pose)
        high = np.maximum(start_pose, goal_pose)
        low = np.array(
            [
                low[0] - options.margin_xy,
                low[1] - options.margin_xy,
                rest_z,
                low[3] - options.margin_yaw,
            ]
        )
        high = np.array(
            [
                high[0] + options.margin_xy,
                high[1] + options.margin_xy,
                max(high[2], rest_z + options.lift),
                high[3] + options.margin_yaw,
            ]
        )
        return low, high

    def _iterate(self, trees, low, high, start_pose, goal_pose, ends):
        """One RRT(-Connect) iteration; returns the meeting point when the trees join."""
        options = self.options
        growing = self.iteration % len(trees)
        other = 1 - growing if len(trees) == 2 else None
        target_pose = goal_pose if growing == 0 else start_pose
        if self.rng.random() < options.goal_bias:
            sample = target_pose
        else:
            sample = self.rng.uniform(low, high)
        new = self._extend(trees, growing, sample, options.extend_distance)
        if new is None:
            return None
        tree = trees[growing]
        if other is None:
            # Single tree: try to walk straight to the goal from the new node, and there turn
            # the grasp into the goal's (the path ends at q_goal, as RRT-Connect's does).
            reached = self._extend(trees, 0, goal_pose, math.inf, from_index=new)
            if (
                reached is not None
                and np.allclose(tree.pose(reached), goal_pose, atol=1e-12)
                and self.join(tree.q[reached], ends[1], goal_pose)
            ):
                return (reached, None)
            return None
        # RRT-Connect: the other tree walks toward the new node as far as it can.
        new_pose = tree.pose(new)
        reached = self._extend(trees, other, new_pose, math.inf)
        if reached is None or not np.allclose(trees[other].pose(reached), new_pose, atol=1e-12):
            return None
        if not self.join(trees[other].q[reached], tree.q[new], new_pose):
            return None
        return (new, reached) if growing == 0 else (reached, new)

    def _extend(self, trees, tree_index, pose_to, max_distance, from_index=None):
        """Grow a tree from its nearest node (or `from_index`) toward pose_to; returns the
        index of the last node added, or None when not even one step verified."""
        tree = trees[tree_index]
        index = tree.nearest(pose_to) if from_index is None else from_index
        last = [None, index]

        def on_step(pose, q):
            last[1] = self._add(trees, tree_index, pose, q, last[1])
            last[0] = last[1]

        self.walk(tree.pose(index), tree.q[index], pose_to, max_distance, on_step)
        return last[0] if last[0] is not None else (index if from_index is not None else None)

    def _path(self, trees, meeting, ends) -> GraspPath:
        start_tree = trees[0]
        start_index, goal_index = meeting
        waypoints = [(start_tree.pose(i), start_tree.q[i]) for i in start_tree.branch(start_index)]
        if goal_index is None:
            self._join_into(waypoints, ends[1], waypoints[-1][0])
        else:
            goal_tree = trees[1]
            branch = goal_tree.branch(goal_index)[::-1]
            joint_pose = goal_tree.pose(branch[0])
            self._join_into(waypoints, goal_tree.q[branch[0]], joint_pose)
            waypoints += [(goal_tree.pose(i), goal_tree.q[i]) for i in branch[1:]]
        return GraspPath.from_waypoints((_pose_se3(p), q) for p, q in waypoints)

    def _join_into(self, waypoints, q_to, pose):
        """Append the self-motion steps that join the two trees' grasps at the meeting
        placement (already verified by `join`; replayed here to record them)."""
        steps = []
        self.join(waypoints[-1][1], q_to, pose, lambda p, q: steps.append((p, q)))
        waypoints += steps
        waypoints.append((pose, q_to))

    # -------------------------------------------------------------- after the search

    def _shortcut(self, path: GraspPath) -> GraspPath:
        """Replace stretches of the path by direct walked edges where those verify."""
        options = self.options
        poses = [_pose(p) for p in path.placements]
        qs = list(path.q)
        attempts = 0
        pairs = [(0, len(poses) - 1)]
        segment: list = []

        def collect(pose, q):
            segment.append((pose, q))

        while attempts < options.shortcut_attempts:
            if len(poses) < 3:
                break
            if pairs:
                i, j = pairs.pop()
            else:
                i, j = sorted(self.rng.choice(len(poses), size=2, replace=False))
            attempts += 1
            if j - i < 2:
                continue
            old = _length(poses[i : j + 1], self.yaw_weight)
            if _length([poses[i], poses[j]], self.yaw_weight) >= old - 1e-9:
                continue
            segment.clear()
            pose, q, reached = self.walk(poses[i], qs[i], poses[j], on_step=collect)
            if not reached or not segment or not self.join(q, qs[j], poses[j], collect):
                continue
            poses[i + 1 : j] = [p for p, _ in segment]
            qs[i + 1 : j] = [q for _, q in segment]
        return GraspPath.from_waypoints((_pose_se3(p), q) for p, q in zip(poses, qs))

    def _densify(self, path: GraspPath) -> GraspPath:
        """Resample the path at even spacing (just under the steps), projecting each new
        waypoint by IK warm-started from the path's own neighbouring configuration.
        Keeps the path as it is when a projection fails (it is already dense)."""
        poses = np.array([_pose(p) for p in path.placements])
        if len(poses) < 3:
            return path
        options = self.options
        translation = np.linalg.norm(np.diff(poses[:, :3], axis=0), axis=1)
        rotation = np.abs(np.diff(poses[:, 3]))
        joints = np.max(np.abs(np.diff(path.q, axis=0)), axis=1)
        # Arc length counted in steps: the largest of the three step ratios per segment.
        steps = np.maximum.reduce(
            [
                translation / options.translation_step,
                rotation / options.rotation_step,
                joints / options.joint_step,
            ]
        )
        arc = np.concatenate([[0.0], np.cumsum(steps)])
        count = max(2, math.ceil(arc[-1] / STEP_SPACING) + 1)
        samples = np.linspace(0.0, arc[-1], count)
        waypoints = [(poses[0], path.q[0])]
        for s in samples[1:-1]:
            k = min(int(np.searchsorted(arc, s, side="right")) - 1, len(poses) - 2)
            fraction = (s - arc[k]) / (arc[k + 1] - arc[k]) if arc[k + 1] > arc[k] else 0.0
            pose = poses[k] + (poses[k + 1] - poses[k]) * fraction
            q_guess = path.q[k] + (path.q[k + 1] - path.q[k]) * fraction
            q = self.project(waypoints[-1][0], waypoints[-1][1], pose, q_guess)
            if q is None:
                return path
            waypoints.append((pose, q))
        if not self.close(*waypoints[-1], poses[-1], path.q[-1]):
            return path
        waypoints.append((poses[-1], path.q[-1]))
        return GraspPath.from_waypoints((_pose_se3(p), q) for p, q in waypoints)


def _pose(placement: pin.SE3 | Placement) -> np.ndarray:
    """(x, y, z, yaw) of an upright placement."""
    placement = Placement.from_se3(placement) if isinstance(placement, pin.SE3) else placement
    return np.array([*placement.xyz, placement.yaw], dtype=float)


def _end_poses(start, goal) -> tuple[np.ndarray, np.ndarray]:
    """(x, y, z, yaw) of the start and goal, the start's yaw in [-pi, pi] and the goal's
    the turn nearest to it: yaw is an angle, and the search interpolates it."""
    start_pose, goal_pose = _pose(start), _pose(goal)
    start_pose[3], goal_pose[3] = nearest_yaws(start_pose[3], goal_pose[3])
    return start_pose, goal_pose


def _pose_se3(pose: np.ndarray) -> pin.SE3:
    """The placement of the upright pose (x, y, z, yaw)."""
    c, s = math.cos(pose[3]), math.sin(pose[3])
    return pin.SE3(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), pose[:3].copy())


def _upright(placement: pin.SE3 | Placement) -> bool:
    if isinstance(placement, Placement):
        return True
    return bool(abs(placement.rotation[2, 2] - 1.0) < 1e-9)


def _length(poses, yaw_weight: float) -> float:
    poses = np.asarray(poses)
    difference = np.diff(poses, axis=0)
    difference[:, 3] *= yaw_weight
    return float(np.sum(np.linalg.norm(difference, axis=1)))
