"""Joint-space RRT-Connect for the free phases of a task: the approach and the retreat.

With no cube held, the robot moves freely between the rest posture and a pre-grasp; the
only constraint is that every configuration on the way is free (`is_free`, which the
task planner builds from `Scene.collides` with the hands kept off the resting cube).

`plan_joint_path` first tries the straight line, then grows two trees (one from each end)
that take turns extending toward a random configuration and connecting to each other.
The trees' edges are checked `search_step` apart; when the trees meet, the path's edges
are checked again at the fine `step` (coarse to fine, so that a colliding edge usually
fails within a few checks), and an edge that fails cuts its branch off the tree and the
search goes on. The path found is shortcut greedily: from each kept vertex to the farthest
later one that a free straight line reaches, so the motion is short and has few corners.
Every edge of the result is free at the fine step. The result says why when there is no
path.

`plan_group_by_group` moves one group of joints at a time (a dual-arm robot's arms: one
arm and the chest, then the other), each leg such a search in fewer dimensions. Next to
the chest, a pre-grasp can leave both elbows a few millimetres from it, so that a search
of both arms at once must find two narrow passages at the same time: anywhere-048's
start, whose forearms are turned half a turn onto their limits, defeats it in 3,000
iterations 9 times in 10, while one arm after the other gets there in a few hundred.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from workbench.options import AT_LEAST_ONE, FRACTION, POSITIVE, check_ranges

REASONS = ("ok", "start_blocked", "goal_blocked", "timeout", "max_iterations", "cancelled")


@dataclass(frozen=True)
class JointPathOptions:
    """How the joint-space search runs."""

    step: float = 0.003
    """Largest joint change (rad) between collision checks along an edge of the result: a
    link tip half a metre out moves 1.5 mm per check, about the clearance kept (0.01 rad
    let a wrist graze the wall between two checks)."""
    search_step: float = 0.01
    """Largest joint change (rad) between the checks of the trees' edges while searching:
    3x fewer checks per edge; the edges of a path found are checked again at `step`."""
    extend: float = 0.3
    """Largest joint change (rad, any joint) of one extension."""
    goal_bias: float = 0.2
    """Probability of extending toward the other tree's root rather than a random sample."""
    max_iterations: int = 3000
    """Iterations of one search: the bound that makes a search reproducible whatever the
    machine's load (a time limit cuts a search short on a busy machine). A retreat from
    beside the chest, behind the lab's wall, takes 300 to 8,500 iterations (median 3,500
    over 12 seeds)."""
    time_limit: float = 10.0
    """Seconds for the search, a safety bound above the iterations'."""

    def __post_init__(self) -> None:
        check_ranges(
            self,
            step=POSITIVE,
            search_step=POSITIVE,
            extend=POSITIVE,
            goal_bias=FRACTION,
            max_iterations=AT_LEAST_ONE,
            time_limit=POSITIVE,
        )


@dataclass(frozen=True)
class JointPathResult:
    """The outcome of `plan_joint_path`: `waypoints` are the vertices of a free joint-space
    polyline from q_from to q_to (straight edges between them), or None."""

    ok: bool
    reason: str
    """One of REASONS."""
    message: str
    waypoints: np.ndarray | None = field(repr=False)
    """(k, nq) vertices, the ends included."""
    iterations: int = 0
    seconds: float = 0.0


def plan_joint_path(
    is_free: Callable[[np.ndarray], bool],
    q_from: np.ndarray,
    q_to: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    rng: np.random.Generator,
    options: JointPathOptions = JointPathOptions(),
    moving: np.ndarray | None = None,
    cancel: threading.Event | None = None,
) -> JointPathResult:
    """A free joint-space polyline from q_from to q_to (see the module docstring). Only the
    joints flagged in `moving` (default: all) are sampled; the others keep their q_from
    values on the way (their q_to values must be the same)."""
    started = time.perf_counter()
    q_from, q_to = np.asarray(q_from, dtype=float), np.asarray(q_to, dtype=float)
    moving = np.ones(len(q_from), dtype=bool) if moving is None else np.asarray(moving, bool)

    def result(ok, reason, message, path=None, iterations=0) -> JointPathResult:
        waypoints = None if path is None else np.array(path)
        return JointPathResult(
            ok, reason, message, waypoints, iterations, time.perf_counter() - started
        )

    def edge_is_free(a, b) -> bool:
        return segment_is_free(is_free, a, b, options.step)

    def coarse_edge_is_free(a, b) -> bool:
        return segment_is_free(is_free, a, b, options.search_step)

    if not is_free(q_from):
        return result(False, "start_blocked", "the first configuration collides")
    if not is_free(q_to):
        return result(False, "goal_blocked", "the last configuration collides")
    if edge_is_free(q_from, q_to):
        return result(True, "ok", "the straight line is free", [q_from, q_to])
    trees = [_Tree(q_from), _Tree(q_to)]
    deadline = started + options.time_limit
    for iteration in range(options.max_iterations):
        if cancel is not None and cancel.is_set():
            return result(False, "cancelled", "cancelled", iterations=iteration)
        if time.perf_counter() > deadline:
            return result(
                False, "timeout", f"no free path in {options.time_limit:g} s", iterations=iteration
            )
        growing, other = trees[iteration % 2], trees[1 - iteration % 2]
        if rng.random() < options.goal_bias:
            sample = other.nodes[0]
        else:
            sample = np.where(moving, rng.uniform(lower, upper), q_from)
        new = growing.extend(sample, options.extend, coarse_edge_is_free)
        if new is None:
            continue
        # Connect: the other tree walks toward the new node until it reaches it or stops.
        target = growing.nodes[new]
        while True:
            reached = other.extend(target, options.extend, coarse_edge_is_free)
            if reached is None:
                break
            if np.array_equal(other.nodes[reached], target):
                break
        if reached is None or not np.array_equal(other.nodes[reached], target):
            continue
        ends = (new, reached) if iteration % 2 == 0 else (reached, new)
        if not all(tree.branch_is_free(end, edge_is_free) for tree, end in zip(trees, ends)):
            continue  # a coarse edge collides at the fine step: its branch is cut off
        path = trees[0].branch(ends[0])[::-1] + trees[1].branch(ends[1])[1:]
        path = _shortcut(path, edge_is_free)
        return result(
            True,
            "ok",
            f"{len(path)} vertices after {iteration + 1} iterations",
            path,
            iteration + 1,
        )
    return result(
        False,
        "max_iterations",
        f"no free path in {options.max_iterations} iterations",
        iterations=options.max_iterations,
    )


def plan_group_by_group(
    is_free: Callable[[np.ndarray], bool],
    q_from: np.ndarray,
    q_to: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    rng: np.random.Generator,
    groups: Sequence[np.ndarray],
    options: JointPathOptions = JointPathOptions(),
    moving: np.ndarray | None = None,
    cancel: threading.Event | None = None,
) -> JointPathResult:
    """A free joint-space polyline from q_from to q_to that moves one of `groups` (index
    arrays of joints, e.g. each arm's) at a time, each leg a `plan_joint_path` search of
    its own joints. The moving joints in no group (a chest) move with the first group.
    Each group is tried first in turn (the legs after it in order), until one order gives
    a path; its vertices are then shortcut across the legs. Why not, when none does: the
    last order's failure (its iterations, and its seconds, are those of all the orders)."""
    started = time.perf_counter()
    q_from, q_to = np.asarray(q_from, dtype=float), np.asarray(q_to, dtype=float)
    moving = np.ones(len(q_from), dtype=bool) if moving is None else np.asarray(moving, bool)
    masks = []
    for group in groups:
        mask = np.zeros(len(q_from), dtype=bool)
        mask[np.asarray(group, dtype=int)] = True
        masks.append(mask & moving)
    if not masks:
        return plan_joint_path(is_free, q_from, q_to, lower, upper, rng, options, moving, cancel)
    shared = moving & ~np.logical_or.reduce(masks)
    iterations, failure = 0, None
    for first in range(len(masks)):
        order = masks[first:] + masks[:first]
        order[0] = order[0] | shared
        path, q, failure = [q_from], q_from, None
        for mask in order:
            q_next = np.where(mask, q_to, q)
            if np.array_equal(q_next, q):
                continue
            leg = plan_joint_path(is_free, q, q_next, lower, upper, rng, options, mask, cancel)
            iterations += leg.iterations
            if not leg.ok:
                failure = leg
                break
            path.extend(leg.waypoints[1:])
            q = q_next
        if failure is None:
            path = _shortcut(path, lambda a, b: segment_is_free(is_free, a, b, options.step))
            return JointPathResult(
                True,
                "ok",
                f"{len(path)} vertices, one group of joints at a time (group {first + 1} "
                f"first), after {iterations} iterations",
                np.array(path),
                iterations,
                time.perf_counter() - started,
            )
        if failure.reason == "cancelled":
            break
    return dataclasses.replace(
        failure, iterations=iterations, seconds=time.perf_counter() - started
    )


def segment_is_free(
    is_free: Callable[[np.ndarray], bool], a: np.ndarray, b: np.ndarray, step: float
) -> bool:
    """Whether `is_free` holds along the straight joint-space line from a (not checked)
    to b, at most `step` rad apart, checked coarse to fine (bit-reversed order): a colliding
    line usually fails in a few checks."""
    count = max(1, math.ceil(np.abs(b - a).max() / step))
    return all(is_free(a + (b - a) * fraction) for fraction in coarse_to_fine(count))


@functools.lru_cache(maxsize=1024)
def coarse_to_fine(count: int) -> tuple[float, ...]:
    """The fractions i / count, i = 1 .. count, in bit-reversed order of i: the order in
    which to check a segment so that a collision is usually found within a few checks."""
    bits = max(1, count.bit_length())
    order = sorted(range(1, count + 1), key=lambda i: int(format(i, f"0{bits}b")[::-1], 2))
    return tuple(i / count for i in order)


class _Tree:
    """A search tree: nodes, parents (the root's is -1), and the nodes cut off because an
    edge on their way to the root failed the fine check."""

    def __init__(self, root: np.ndarray):
        self.nodes = [np.asarray(root, dtype=float)]
        self.parents = [-1]
        self.cut = [False]
        self.checked = [True]
        """Whether the edge from a node's parent to it passed the fine check."""

    def extend(self, target: np.ndarray, extend: float, edge_is_free) -> int | None:
        """Add a node on the way from the nearest live node toward `target` (at most
        `extend` rad away); its index, or None when that edge collides."""
        distances = np.abs(np.array(self.nodes) - target).max(axis=1)
        distances[np.array(self.cut)] = np.inf
        nearest = int(np.argmin(distances))
        start = self.nodes[nearest]
        if distances[nearest] > extend:
            target = start + (target - start) * (extend / distances[nearest])
        if not edge_is_free(start, target):
            return None
        self.nodes.append(np.array(target))
        self.parents.append(nearest)
        self.cut.append(False)
        self.checked.append(False)
        return len(self.nodes) - 1

    def branch(self, index: int) -> list[np.ndarray]:
        """Nodes from `index` back to the root."""
        chain = []
        while index >= 0:
            chain.append(self.nodes[index])
            index = self.parents[index]
        return chain

    def branch_is_free(self, index: int, edge_is_free) -> bool:
        """Check the edges from `index` to the root at the fine step (once each); on a
        collision, cut the failing node and everything grown from it."""
        while index > 0:
            parent = self.parents[index]
            if not self.checked[index]:
                if not edge_is_free(self.nodes[parent], self.nodes[index]):
                    self.cut[index] = True
                    for node in range(index + 1, len(self.nodes)):  # parents come first
                        self.cut[node] = self.cut[node] or self.cut[self.parents[node]]
                    return False
                self.checked[index] = True
            index = parent
        return True


def _shortcut(path: list[np.ndarray], edge_is_free) -> list[np.ndarray]:
    """Greedy shortcut: from each kept vertex, jump to the farthest one a free edge reaches."""
    kept = [path[0]]
    index = 0
    while index < len(path) - 1:
        for farther in range(len(path) - 1, index, -1):
            if farther == index + 1 or edge_is_free(path[index], path[farther]):
                kept.append(path[farther])
                index = farther
                break
    return kept
