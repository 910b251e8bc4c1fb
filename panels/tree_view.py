"""The planner's trees, drawn live: line segments in fixed-size chunks, updated in place.

`TreeBuffer.add` is the producer's side (the worker's listener): it writes the new edge
(parent's cube centre to the child's) into a preallocated array, doubled when full, under
a lock held for microseconds. `TreeView.redraw` is the renderer's side: when the buffer
changed since the last redraw, it sends only the chunks of `CHUNK_EDGES` edges that
gained edges, each one line-segments object, so that a redraw of a 20,000-edge tree that
grew by 300 edges sends at most 1,300 edges, not 20,000 (a page with software WebGL
spends its time parsing and rebuilding what it is sent). A reset or the final trees from
a result (`set_segments`) start a new generation: every chunk is sent again.
"""

from __future__ import annotations

import threading

import numpy as np
import viser

from workbench.palette import TREES as TREE_COLORS
from workbench.tree_edges import TreeEdges

CHUNK_EDGES = 1000
"""Edges per line-segments object."""


class TreeBuffer:
    """Edges of the planner's trees as they grow; safe to fill from one thread and read
    from another."""

    def __init__(self, tree_count: int = 2):
        self._condition = threading.Condition()
        self._tree_count = tree_count
        self._trees = [TreeEdges() for _ in range(tree_count)]
        self._iteration = 0
        self._version = 0
        self._generation = 0

    def reset(self) -> None:
        with self._condition:
            self._trees = [TreeEdges() for _ in range(self._tree_count)]
            self._iteration = 0
            self._version += 1
            self._generation += 1

    def add(self, tree: int, parent: int, node: int, position, iteration: int = 0) -> None:
        with self._condition:
            self._trees[tree].add(parent, node, position)
            self._iteration = iteration
            self._version += 1
            self._condition.notify_all()

    def set_segments(self, segments_per_tree) -> None:
        """Replace everything with final trees: (n, 2, 3) segment arrays, one per tree."""
        with self._condition:
            self._trees = [  # a tree of n edges has n + 1 nodes
                TreeEdges.whole(s, len(s) + 1 if len(s) else 0) for s in segments_per_tree
            ]
            self._version += 1
            self._generation += 1

    @property
    def node_count(self) -> int:
        with self._condition:
            return sum(tree.node_count for tree in self._trees)

    def wait_for_nodes(self, count: int, timeout: float) -> bool:
        """Block until the trees hold `count` nodes (scripts, tests); False on timeout."""
        with self._condition:
            return self._condition.wait_for(
                lambda: sum(tree.node_count for tree in self._trees) >= count, timeout
            )

    @property
    def iteration(self) -> int:
        """The planner iteration of the latest node."""
        with self._condition:
            return self._iteration

    def changed_since(self, version: int) -> tuple[int, int, list[np.ndarray]] | None:
        """(version, generation, a view of each tree's segments) if anything changed since
        `version`. The views stay valid: edges are only ever appended to their arrays,
        and a reset or new trees make new arrays."""
        with self._condition:
            if self._version == version:
                return None
            trees = [tree.segments for tree in self._trees]
            return self._version, self._generation, trees


class TreeView:
    """The drawn trees; `redraw()` pushes what the buffer gained since the last call."""

    def __init__(self, server: viser.ViserServer, buffer: TreeBuffer, name: str = "/plan/trees"):
        self.buffer = buffer
        self._server = server
        self._name = name
        self._version = -1
        self._generation = -1
        self.chunks: list[list] = [[] for _ in TREE_COLORS]
        """Each tree's line-segments objects, `CHUNK_EDGES` edges each (hidden when empty)."""
        self._sent: list[list[int]] = [[] for _ in TREE_COLORS]
        """Edges sent in each chunk of each tree."""
        self.edges_drawn = [0] * len(TREE_COLORS)
        self.redraws = 0
        self.edges_sent = 0
        """Edges sent to the pages in all (what a redraw costs them)."""

    def redraw(self) -> bool:
        """Draw the buffer if it changed; returns whether it did."""
        changed = self.buffer.changed_since(self._version)
        if changed is None:
            return False
        self._version, generation, trees = changed
        if generation != self._generation:
            self._generation = generation
            self._sent = [[-1] * len(chunks) for chunks in self.chunks]  # resend all
        for index, segments in enumerate(trees[: len(TREE_COLORS)]):
            self._draw_tree(index, segments)
            self.edges_drawn[index] = len(segments)
        self.redraws += 1
        return True

    def _draw_tree(self, index: int, segments: np.ndarray) -> None:
        chunks, sent = self.chunks[index], self._sent[index]
        needed = -(-len(segments) // CHUNK_EDGES)
        while len(chunks) < needed:
            chunks.append(
                self._server.scene.add_line_segments(
                    f"{self._name}/{index}/{len(chunks)}",
                    points=_placeholder(),
                    colors=TREE_COLORS[index],
                    thickness=2.0,
                    thickness_units="screen",
                    visible=False,
                )
            )
            sent.append(0)
        for number, handle in enumerate(chunks):
            part = segments[number * CHUNK_EDGES : (number + 1) * CHUNK_EDGES]
            if len(part) == sent[number]:
                continue
            if len(part):
                handle.points = part
            handle.visible = len(part) > 0
            self.edges_sent += len(part)
            sent[number] = len(part)


def _placeholder() -> np.ndarray:
    """One zero-length segment: a line object needs points when it is created."""
    return np.zeros((1, 2, 3), dtype=np.float32)
