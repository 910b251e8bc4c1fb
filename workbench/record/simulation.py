"""The simulated run in a recording: its steps sent in columns as they come (every
step's scalars; the robot and the cube in 3D at a lower rate), so that a live viewer
follows the run and a run that dies mid-simulation keeps what it simulated."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pinocchio as pin
import rerun as rr

import workbench.record.columns as cols
from workbench.events import SimSteps
from workbench.quaternions import quaternion_angle
from workbench.record import entities as e
from workbench.record.static import JointGroup
from workbench.record.summary import SimStats
from workbench.robot_visuals import RobotTransforms
from workbench.task import PHASES


class SimulationLog:
    """What the recorder has sent of the simulated run, and its running figures (`stats`).

    Steps are buffered (`pending`) until `flush`; a step at or before `last_t` is never
    sent twice (the control stage's result repeats the batches' steps)."""

    def __init__(
        self,
        rec: rr.RecordingStream,
        robot: RobotTransforms,
        groups: Sequence[JointGroup],
        goal: pin.SE3,
        transform_rate: float,
    ):
        self._rec = rec
        self._robot = robot
        self._groups = tuple(groups)
        self.goal = goal
        self.transform_rate = transform_rate
        self.pending: list[SimSteps] = []
        self.last_t = -math.inf
        """Time of the last step sent (s)."""
        self.last_step: SimSteps | None = None
        self.frame_last = -1
        self.phase_last = -1
        self.frame_logged_t: float | None = None
        self.stats = SimStats()

    def log_unsent(self, steps: SimSteps) -> None:
        """Send those of `steps` that are later than what was sent."""
        unsent = np.flatnonzero(steps.t > self.last_t)
        if len(unsent):
            self.log(cols.take(steps, unsent))

    def flush(self):
        if not self.pending:
            return
        steps = self.pending[0] if len(self.pending) == 1 else SimSteps.concatenate(self.pending)
        self.pending = []
        fresh = np.flatnonzero(steps.t > self.last_t)
        if len(fresh) < len(steps):
            steps = cols.take(steps, fresh)
        if len(steps):
            self.log(steps)

    def log(self, steps: SimSteps):
        """Every step's scalars in columns, the 3D placements at `transform_rate`."""
        k = len(steps)
        indexes = cols.indexes(sim=steps.t)
        error = steps.q_ref - steps.q
        for group in self._groups:
            prefix = f"{e.SIM_JOINTS}/{group.name}"
            cols.send_scalars(self._rec, f"{prefix}/q", indexes, steps.q[:, group.iq])
            cols.send_scalars(self._rec, f"{prefix}/q_ref", indexes, steps.q_ref[:, group.iq])
            cols.send_scalars(self._rec, f"{prefix}/dq", indexes, steps.dq[:, group.iv])
            cols.send_scalars(self._rec, f"{prefix}/dq_ref", indexes, steps.dq_ref[:, group.iv])
            cols.send_scalars(self._rec, f"{prefix}/tau", indexes, steps.tau[:, group.iv])
            cols.send_scalars(self._rec, f"{prefix}/tracking_error", indexes, error[:, group.iq])
        hands = steps.hand_errors
        cols.send_scalars(self._rec, e.HAND_POSITION_ERROR, indexes, hands[:, [0, 2]])
        cols.send_scalars(self._rec, e.HAND_ROTATION_ERROR, indexes, hands[:, [1, 3]])
        goal = pin.SE3ToXYZQUAT(self.goal)
        goal_position = np.linalg.norm(steps.cube[:, :3] - goal[:3], axis=1)
        goal_rotation = quaternion_angle(steps.cube[:, 3:], goal[3:])
        ref_position = np.linalg.norm(steps.cube[:, :3] - steps.cube_ref[:, :3], axis=1)
        cols.send_scalars(self._rec, e.CUBE_GOAL_POSITION_ERROR, indexes, goal_position[:, None])
        cols.send_scalars(self._rec, e.CUBE_GOAL_ROTATION_ERROR, indexes, goal_rotation[:, None])
        cols.send_scalars(self._rec, e.CUBE_REF_POSITION_ERROR, indexes, ref_position[:, None])
        cols.send_scalars(self._rec, e.GRASP_FORCE, indexes, np.reshape(steps.force, (k, 1)))
        cols.send_scalars(self._rec, e.CONTACTS, indexes, np.asarray(steps.contacts, dtype=float))
        self._log_phases(steps)

        frames = np.floor(steps.t * self.transform_rate).astype(np.int64)
        chosen = np.flatnonzero(np.diff(frames, prepend=self.frame_last) != 0)
        self.frame_last = int(frames[-1])
        if len(chosen):
            self._log_placements(cols.take(steps, chosen))

        self.last_t = float(steps.t[-1])
        self.last_step = cols.take(steps, np.array([k - 1]))
        self.frame_logged_t = float(steps.t[chosen[-1]]) if len(chosen) else None
        self.stats.add(steps, error, goal_position, goal_rotation)

    def _log_phases(self, steps: SimSteps):
        phase = np.asarray(steps.phase, dtype=np.int64)
        changes = np.flatnonzero(np.diff(phase, prepend=self.phase_last) != 0)
        self.phase_last = int(phase[-1])
        if not len(changes):
            return
        names = [PHASES[p] if 0 <= p < len(PHASES) else f"phase {p}" for p in phase[changes]]
        self._rec.send_columns(
            e.SIM_PHASE,
            indexes=cols.indexes(sim=steps.t[changes]),
            columns=rr.TextLog.columns(text=names, level=["INFO"] * len(names)),
        )

    def _log_placements(self, steps: SimSteps):
        indexes = cols.indexes(sim=steps.t)
        cols.send_robot(self._rec, self._robot, indexes, steps.q)
        cols.send_cubes(self._rec, e.CUBE, indexes, steps.cube)
        cols.send_cubes(self._rec, e.CUBE_REF, indexes, steps.cube_ref)

    def log_final_frame(self):
        """The run's last step in 3D, when decimation skipped it."""
        last = self.last_step
        if last is not None and self.frame_logged_t != self.last_t:
            self._log_placements(last)
            self.frame_logged_t = self.last_t
