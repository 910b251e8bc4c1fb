"""A grasp-constrained path: cube placements and the grasps that hold them."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin


@dataclass(frozen=True)
class GraspPath:
    """Waypoints of a transport: at waypoint i the cube is at `placements[i]` and the robot,
    at `q[i]`, holds it with both hands on its hooks."""

    placements: tuple[pin.SE3, ...]
    q: np.ndarray = field(repr=False)
    """(n, nq) configurations, one row per waypoint."""

    def __post_init__(self):
        if len(self.placements) != len(self.q):
            raise ValueError(f"{len(self.placements)} placements but {len(self.q)} configurations")

    def __len__(self) -> int:
        return len(self.placements)

    @property
    def cube_positions(self) -> np.ndarray:
        """(n, 3) cube centre positions."""
        return np.array([p.translation for p in self.placements]).reshape(-1, 3)

    @property
    def length_m(self) -> float:
        """Distance travelled by the cube's centre (m)."""
        return float(np.sum(np.linalg.norm(np.diff(self.cube_positions, axis=0), axis=1)))

    @staticmethod
    def from_waypoints(waypoints) -> GraspPath:
        """From an iterable of (placement, q) pairs."""
        waypoints = list(waypoints)
        return GraspPath(
            tuple(p.copy() for p, _ in waypoints),
            np.array([q for _, q in waypoints], dtype=float).reshape(len(waypoints), -1),
        )
