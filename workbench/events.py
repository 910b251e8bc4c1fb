"""Events that the stages emit while they run, for the UI and the recorder.

A stage takes `on_event: Callable[[Event], None] | None` and calls it from the thread that
runs the stage; sinks must be quick (queue or batch what they cannot do at once). Long
stages also take `cancel: threading.Event | None` and stop soon after it is set.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from workbench.path import GraspPath
from workbench.results import StageResult


@dataclass(frozen=True)
class StageStarted:
    name: str


@dataclass(frozen=True)
class StageFinished:
    name: str
    result: StageResult
    """The stage's frozen result dataclass."""


@dataclass(frozen=True)
class Progress:
    """How far a long stage has got: `fraction` in [0, 1] when known, else None."""

    stage: str
    fraction: float | None
    message: str = ""


@dataclass(frozen=True)
class TreeExtended:
    """A node joined a planner tree (tree 0 grows from the start, tree 1 from the goal).
    Parents always arrive before their children; a root has parent_index -1."""

    tree: int
    parent_index: int
    node_index: int
    placement: pin.SE3
    q: np.ndarray = field(repr=False)
    iteration: int = 0


@dataclass(frozen=True)
class PhaseStarted:
    """The task planner starts on one phase of the task (`task.PHASES`)."""

    name: str


@dataclass(frozen=True)
class PathFound:
    """A path for one phase of the task. For the carry, the first verified path, when the
    trees meet (before shortcutting; `PathImproved` follows); for the other phases, the
    one the task keeps."""

    path: GraspPath
    iteration: int
    seconds: float
    phase: str = "carry"


@dataclass(frozen=True)
class PathImproved:
    """The path after shortcutting and densifying (the one the planner returns)."""

    path: GraspPath
    seconds: float


@dataclass(frozen=True)
class SimSteps:
    """A batch of consecutive simulation steps (k steps; arrays have k rows).

    The control stage emits these in batches while it runs, and its result holds the
    whole run in one instance, so the UI and the recorder read a run the same way.
    """

    t: np.ndarray
    """(k,) simulated time (s)."""
    phase: np.ndarray
    """(k,) int index into `task.PHASES`."""
    q: np.ndarray
    """(k, nv) measured joint positions (one coordinate per degree of freedom)."""
    dq: np.ndarray
    """(k, nv) measured joint velocities."""
    tau: np.ndarray
    """(k, nv) commanded torques."""
    q_ref: np.ndarray
    """(k, nv) reference positions."""
    dq_ref: np.ndarray
    """(k, nv) reference velocities."""
    cube: np.ndarray
    """(k, 7) simulated cube placement: x, y, z, qx, qy, qz, qw."""
    cube_ref: np.ndarray
    """(k, 7) planned cube placement, same layout."""
    hand_errors: np.ndarray
    """(k, 4) hand-to-hook errors on the simulated cube: left m, left rad, right m, right rad."""
    force: np.ndarray
    """(k,) squeezing force commanded (N)."""
    contacts: np.ndarray
    """(k, 3) contact counts: robot-obstacle, robot-table, cube-hands."""

    def __len__(self) -> int:
        return len(self.t)

    @staticmethod
    def concatenate(batches: list[SimSteps]) -> SimSteps:
        names = [f.name for f in SimSteps.__dataclass_fields__.values()]
        return SimSteps(**{n: np.concatenate([getattr(b, n) for b in batches]) for n in names})


Event = (
    StageStarted
    | StageFinished
    | Progress
    | PhaseStarted
    | TreeExtended
    | PathFound
    | PathImproved
    | SimSteps
)
EventSink = Callable[[Event], None]
