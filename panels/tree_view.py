"""The planner's trees, drawn live: one line-segments object per tree, updated in place.

`TreeBuffer.add` is the planner thread's side: it writes the new edge (parent's cube
centre to the child's) into a preallocated array, doubled when full, under a lock held
for microseconds. `TreeView.redraw` is the redraw loop's side: when the buffer changed
since the last redraw, it copies the filled part and replaces the points of each tree's
line object (one message per tree, whatever the number of edges).
"""

from __future__ import annotations

import threading

import numpy as np
import viser

TREE_COLORS = ((40, 110, 230), (235, 120, 30))
"""Tree 0 (from the start) blue, tree 1 (from the goal) orange."""


class _Edges:
    def __init__(self, capacity: int = 1024):
        self.positions = np.zeros((capacity, 3), dtype=np.float32)
        self.segments = np.zeros((capacity, 2, 3), dtype=np.float32)
        self.edge_count = 0

    def add(self, parent: int, node: int, position: np.ndarray):
        if node >= len(self.positions):
            grown = max(node + 1, 2 * len(self.positions))
            self.positions = np.resize(self.positions, (grown, 3))
        self.positions[node] = position
        if parent < 0:
            return
        if self.edge_count == len(self.segments):
            self.segments = np.concatenate([self.segments, np.zeros_like(self.segments)])
        self.segments[self.edge_count, 0] = self.positions[parent]
        self.segments[self.edge_count, 1] = position
        self.edge_count += 1


class TreeBuffer:
    """Edges of the planner's trees as they grow; safe to fill from one thread and read
    from another."""

    def __init__(self, tree_count: int = 2):
        self._condition = threading.Condition()
        self._tree_count = tree_count
        self._trees = [_Edges() for _ in range(tree_count)]
        self._nodes = 0
        self._iteration = 0
        self._version = 0

    def reset(self) -> None:
        with self._condition:
            self._trees = [_Edges() for _ in range(self._tree_count)]
            self._nodes = 0
            self._iteration = 0
            self._version += 1

    def add(self, tree: int, parent: int, node: int, position, iteration: int = 0) -> None:
        with self._condition:
            self._trees[tree].add(parent, node, position)
            self._nodes += 1
            self._iteration = iteration
            self._version += 1
            self._condition.notify_all()

    def set_segments(self, segments_per_tree) -> None:
        """Replace everything with final trees: (n, 2, 3) segment arrays, one per tree."""
        with self._condition:
            self._trees = [_Edges(max(1, len(s))) for s in segments_per_tree]
            for edges, segments in zip(self._trees, segments_per_tree):
                edges.segments[: len(segments)] = segments
                edges.edge_count = len(segments)
            self._nodes = sum(len(s) + 1 for s in segments_per_tree if len(s))
            self._version += 1

    @property
    def node_count(self) -> int:
        with self._condition:
            return self._nodes

    def wait_for_nodes(self, count: int, timeout: float) -> bool:
        """Block until the trees hold `count` nodes (scripts, tests); False on timeout."""
        with self._condition:
            return self._condition.wait_for(lambda: self._nodes >= count, timeout)

    @property
    def iteration(self) -> int:
        """The planner iteration of the latest node."""
        with self._condition:
            return self._iteration

    def changed_since(self, version: int) -> tuple[int, list[np.ndarray]] | None:
        """(version, a copy of each tree's segments) if anything changed since `version`."""
        with self._condition:
            if self._version == version:
                return None
            return self._version, [t.segments[: t.edge_count].copy() for t in self._trees]


class TreeView:
    """The drawn trees; `redraw()` pushes what the buffer gained since the last call."""

    def __init__(self, server: viser.ViserServer, buffer: TreeBuffer, name: str = "/plan/trees"):
        self.buffer = buffer
        self._version = -1
        self._handles = [
            server.scene.add_line_segments(
                f"{name}/{index}",
                points=_placeholder(),
                colors=color,
                thickness=2.0,
                thickness_units="screen",
                visible=False,
            )
            for index, color in enumerate(TREE_COLORS)
        ]
        self.edges_drawn = [0] * len(self._handles)
        self.redraws = 0

    def redraw(self) -> bool:
        """Draw the buffer if it changed; returns whether it did."""
        changed = self.buffer.changed_since(self._version)
        if changed is None:
            return False
        self._version, trees = changed
        for index, (handle, segments) in enumerate(zip(self._handles, trees)):
            self.edges_drawn[index] = len(segments)
            if len(segments) == 0:
                handle.visible = False
                continue
            handle.points = segments
            handle.visible = True
        self.redraws += 1
        return True

    def set_visible(self, visible: bool) -> None:
        for handle, count in zip(self._handles, self.edges_drawn):
            handle.visible = visible and count > 0


def _placeholder() -> np.ndarray:
    """One zero-length segment: a line object needs points when it is created."""
    return np.zeros((1, 2, 3), dtype=np.float32)
