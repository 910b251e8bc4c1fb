"""A run's figures as the sidecar and the report hold them: the simulated run's running
statistics, and stages' figures made plain (strict JSON) and flat (the report's list)."""

from __future__ import annotations

import math

import numpy as np

from workbench.events import SimSteps
from workbench.task import PHASES


class SimStats:
    """Running figures of the simulated run, for the sidecar and the report."""

    def __init__(self):
        self.steps = 0
        self.last_t: float | None = None
        self.max_tracking_error = 0.0
        self.max_carry_hand_position = 0.0
        self.max_carry_hand_rotation = 0.0
        self.max_force = 0.0
        self.robot_obstacle_contact_steps = 0
        self.robot_table_contact_steps = 0
        self.final_goal_position: float | None = None
        self.final_goal_rotation: float | None = None

    def add(self, steps: SimSteps, error, goal_position, goal_rotation):
        self.steps += len(steps)
        self.last_t = float(steps.t[-1])
        self.max_tracking_error = max(self.max_tracking_error, float(np.max(np.abs(error))))
        carry = np.asarray(steps.phase) == PHASES.index("carry")
        if np.any(carry):
            hands = steps.hand_errors[carry]
            self.max_carry_hand_position = max(
                self.max_carry_hand_position, float(np.max(hands[:, [0, 2]]))
            )
            self.max_carry_hand_rotation = max(
                self.max_carry_hand_rotation, float(np.max(hands[:, [1, 3]]))
            )
        self.max_force = max(self.max_force, float(np.max(steps.force)))
        contacts = np.asarray(steps.contacts)
        self.robot_obstacle_contact_steps += int(np.count_nonzero(contacts[:, 0]))
        self.robot_table_contact_steps += int(np.count_nonzero(contacts[:, 1]))
        self.final_goal_position = float(goal_position[-1])
        self.final_goal_rotation = float(goal_rotation[-1])

    def duration(self) -> float | None:
        return self.last_t

    def summary(self) -> dict:
        return {
            "steps": self.steps,
            "sim_duration_s": self.last_t,
            "max_tracking_error_rad": self.max_tracking_error,
            "max_carry_hand_position_error_m": self.max_carry_hand_position,
            "max_carry_hand_rotation_error_rad": self.max_carry_hand_rotation,
            "max_force_n": self.max_force,
            "robot_obstacle_contact_steps": self.robot_obstacle_contact_steps,
            "robot_table_contact_steps": self.robot_table_contact_steps,
            "final_cube_goal_position_error_m": self.final_goal_position,
            "final_cube_goal_rotation_error_rad": self.final_goal_rotation,
        }


def plain(figures):
    """A stage's figures as strict JSON for the sidecar: numpy scalars as Python numbers,
    non-finite numbers as None (JSON has no NaN)."""
    if isinstance(figures, dict):
        return {str(key): plain(value) for key, value in figures.items()}
    if isinstance(figures, (list, tuple)):
        return [plain(value) for value in figures]
    if isinstance(figures, np.generic):
        figures = figures.item()
    if isinstance(figures, float) and not math.isfinite(figures):
        return None
    return figures


def flatten(value, prefix: str = "") -> dict:
    """Nested dicts as one {"a.b.c": value} dict."""
    if isinstance(value, dict):
        flat = {}
        for key, item in value.items():
            flat.update(flatten(item, f"{prefix}{key}."))
        return flat
    return {prefix[:-1]: value} if prefix else {}


def format_value(value) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)
