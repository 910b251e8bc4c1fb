"""A planner tree's edges as line segments, the way the page and the recording draw them.

An edge is the segment from a node's parent's cube centre to the node's. `TreeEdges` grows
them as the planner's `TreeExtended` events arrive (the page's live trees, the recording's
snapshots) or holds a finished tree's (`TreeEdges.whole`); `tree_segments` computes a
finished tree's from its arrays (`planner.Tree.segments`).
"""

from __future__ import annotations

import numpy as np


def tree_segments(positions, parents) -> np.ndarray:
    """(edges, 2, 3) segments from each node's parent to the node (roots, parent -1, have
    none), in node order."""
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    parents = np.asarray(parents, dtype=np.int64).reshape(-1)
    child = np.flatnonzero(parents >= 0)
    return np.stack([positions[parents[child]], positions[child]], axis=1).reshape(-1, 2, 3)


class TreeEdges:
    """The edges of one tree, grown node by node (`add`). Its arrays double when full and
    are never written behind a handed-out `segments` view, so a view stays valid while the
    tree grows (a reader in another thread keeps what it was given)."""

    def __init__(self, capacity: int = 256):
        capacity = max(1, capacity)
        self._positions = np.zeros((capacity, 3), dtype=np.float32)
        self._known = np.zeros(capacity, dtype=bool)
        self._segments = np.zeros((capacity, 2, 3), dtype=np.float32)
        self.edge_count = 0
        self.node_count = 0

    @classmethod
    def whole(cls, segments, node_count: int) -> TreeEdges:
        """A finished tree: its (edges, 2, 3) segments and how many nodes it has."""
        segments = np.asarray(segments, dtype=np.float32).reshape(-1, 2, 3)
        edges = cls(len(segments))
        edges._segments[: len(segments)] = segments
        edges.edge_count = len(segments)
        edges.node_count = int(node_count)
        return edges

    @property
    def segments(self) -> np.ndarray:
        """(edges, 2, 3): the edges so far (a view)."""
        return self._segments[: self.edge_count]

    def add(self, parent: int, node: int, position) -> None:
        """Node `node` at cube centre `position`, grown from `parent` (-1: a root). An edge
        is added when the parent is known."""
        if node >= len(self._positions):
            size = max(2 * len(self._positions), node + 1)
            self._positions = np.resize(self._positions, (size, 3))
            self._known = np.concatenate([self._known, np.zeros(size - len(self._known), bool)])
        self._positions[node] = position
        if not self._known[node]:
            self.node_count += 1
            self._known[node] = True
        if 0 <= parent < len(self._known) and self._known[parent]:
            if self.edge_count == len(self._segments):
                self._segments = np.concatenate([self._segments, np.zeros_like(self._segments)])
            self._segments[self.edge_count] = (self._positions[parent], self._positions[node])
            self.edge_count += 1
