"""The pick-and-place task as one plan: approach, close, lift, carry, set down, release, retreat.

`plan_task` plans every motion of the robot before anything moves, so what the page and
the recording show is what the simulated robot does (the controller only tracks it):

- approach (rest posture -> pre-grasp at the start): free, in joint space
  (`joint_path.plan_joint_path`: the straight line when it is free, else RRT-Connect; when
  that fails, `plan_group_by_group`: one arm and the chest, then the other);
- close (pre-grasp -> grasp): both hands on straight lines onto their hooks;
- lift: the cube straight up by `lift_height` (verified grasps every step, like the carry),
  or by at least `lift_height - LIFT_MARGIN` where the arms stop it (`TaskPlanner.ends`);
- carry: the grasp-constrained RRT-Connect (`planner.plan_transport`) between the lifted
  start and the lifted goal;
- set_down, release, retreat: the goal's lift, close and approach, run backwards.

The cube is picked and placed where it lies on the table: at the scenario's placement,
`RESTING_MARGIN` above the table top (the simulator's resting height), not the lab's 5 mm
gap. The planner works out both ends first (they are small and can fail for simple
reasons), then the carry between them. Close in front of the chest, a grasp can lift the
cube into a pocket of placements that its arms cannot leave (the upper arms against the
chest) while another grasp of the same placement, on another stretch of the chest's
self-motion, carries it away: when the carry's search finds an end's tree boxed in, that end
is planned again from its next grasp outside the pocket (`TaskOptions.carry_attempts`).

Pre-grasps are candidates, not one guess. For each grasp of the cube (the IK's first, then
the redundant joints turned: the Nextage's chest), the hands open from their hooks along
several directions (outward, against the hands' approach directions, raised, tilted toward or away
from the robot) and standoffs; a candidate is kept when the hands reach it on straight lines
free of collisions (and of the cube once off it). The approach planner is tried on the kept
candidates in order of cost (the straight line from rest on all of them first, the search on
the best few). When every candidate fails, the reason says, for each, what failed.

Yaw is an angle: the goal's yaw is taken as the turn nearest the start's, so a goal at
yaw + 2 pi k plans exactly as at yaw. The cube is symmetric under a half turn, but its hooks
are not interchangeable here: an end graspable only with the hands swapped is reported as
`swapped_hands`.

`verify_task_plan` checks a plan independently, phase by phase; `plan_task` reports `ok`
only when it passes.
"""

from workbench.task.ends import EndPlanner, Failed
from workbench.task.plan import (
    BOXED_IN_RISE,
    HELD_PHASES,
    LIFT_MARGIN,
    PHASES,
    REASONS,
    RESTING_MARGIN,
    Candidate,
    Phase,
    TaskOptions,
    TaskPlan,
    TaskTolerances,
    TaskVerdict,
    raised,
    resting_placement,
)
from workbench.task.planner import TaskPlanner, plan_task
from workbench.task.verify import path_interpolation_is_free, verify_task_plan

__all__ = [
    "BOXED_IN_RISE",
    "HELD_PHASES",
    "LIFT_MARGIN",
    "PHASES",
    "REASONS",
    "RESTING_MARGIN",
    "Candidate",
    "EndPlanner",
    "Failed",
    "Phase",
    "TaskOptions",
    "TaskPlan",
    "TaskPlanner",
    "TaskTolerances",
    "TaskVerdict",
    "path_interpolation_is_free",
    "plan_task",
    "raised",
    "resting_placement",
    "verify_task_plan",
]
