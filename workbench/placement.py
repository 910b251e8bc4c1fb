"""Placements in files: a position and a yaw about the vertical (everything stands
upright), and yaw as an angle."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin


@dataclass(frozen=True)
class Placement:
    """An upright placement: position (m) and yaw about the vertical (rad)."""

    xyz: tuple[float, float, float]
    yaw: float = 0.0

    def se3(self) -> pin.SE3:
        return pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, self.yaw), np.array(self.xyz, dtype=float))

    @staticmethod
    def from_se3(placement: pin.SE3) -> Placement:
        """The upright part of `placement` (its yaw; roll and pitch are dropped)."""
        rotation = placement.rotation
        yaw = math.atan2(rotation[1, 0], rotation[0, 0])
        return Placement(tuple(float(v) for v in placement.translation), yaw)


def nearest_yaws(start_yaw: float, goal_yaw: float) -> tuple[float, float]:
    """The start's yaw in [-pi, pi] and the goal's as the turn nearest it: yaw is an
    angle, so a goal at yaw + 2 pi k is the same placement, reached by the shortest turn."""
    start = math.remainder(start_yaw, 2 * math.pi)
    return start, start + math.remainder(goal_yaw - start, 2 * math.pi)
