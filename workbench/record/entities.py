"""The entity paths of a recording: one place that the recorder, the read-back, the plots
and the tests spell them from. Plain strings, no rerun import.

Entity tree (all lengths m, angles rad, torques N m, forces N):

``world``                                   view coordinates, Z up (static)
``world/robot/<link>/.../<link>``           the robot's links, nested as its kinematic tree
                                            (e.g. ``world/robot/CHEST_JOINT0_Link/
                                            LARM_JOINT0_Link/.../LARM_JOINT5_Link``): each
                                            holds its joint's transform in its parent link's
                                            frame (Transform3D), animated from q on every
                                            timeline; fixed links (``world/robot/WAIST``...)
                                            hold none
``world/robot/.../<link>/<visual>``         the link's meshes (Mesh3D, from the scene's
                                            visual model) at their placements (static)
``world/table``, ``world/obstacles/<name>`` boxes (static)
``world/cube_start``, ``world/cube_goal``   the cube's start and goal (wire boxes, static)
``world/cube``                              the cube: Transform3D (start, path, simulated
                                            placement) and its box
``world/cube_ref``                          the cube where the plan puts it (ghost, sim_time)
``world/plan/trees/<k>``                    planner tree k (0 grows from the start, 1 from
                                            the goal): LineStrips3D of its edges, plan_iteration
``world/plan/path_found``                   the first path found (cube centres)
``world/plan/path``                         the final carry path (cube centres), on every timeline
``world/plan/hands/<phase>``                the hands' paths (left, right) of the task's
                                            other phases, on every timeline
``world/trajectory/cube``                   the cube centre along the trajectory (sim_time)
``plan/tree_nodes``                         nodes per tree (plan_iteration)
``plan/path/joints/<group>/q``              q per waypoint (path_waypoint)
``plan/phase``                              TextLog at each phase's first waypoint (path_waypoint)
``trajectory/joints/<group>/{q,dq,ddq}``    the timed trajectory (sim_time)
``sim/joints/<group>/{q,q_ref,dq,dq_ref,tau,tracking_error}``
                                            measured, reference, velocities, commanded
                                            torque, q_ref - q (sim_time)
``sim/hands/{position_error,rotation_error}``  hand-to-hook errors, left and right
``sim/cube/{goal_position_error,goal_rotation_error,ref_position_error}``
                                            simulated cube vs goal and vs the planned cube
``sim/grasp/force``                         squeezing force commanded
``sim/contacts``                            contact counts: robot-obstacle, robot-table,
                                            cube-hands
``sim/phase``                               TextLog at each phase change
``robot/limits/<group>``                    the model's joint limits (AnyValues, static):
                                            joint names, lower, upper (rad), velocity
                                            (rad/s), effort (N m), for plots read back
                                            from the file (workbench/readback.py)
``log``                                     TextLog: stage starts, verdicts, recorder problems
``report``                                  the run's report (markdown TextDocument, static)

Joint groups (``<group>``): ``torso`` (the joints of neither arm alone: the Nextage's chest
and head), ``left_arm``, ``right_arm`` (`Scene.joint_groups`); each scalar entity holds one
instance per joint of its group, named after the joint (a joint keeps its color in every
plot).
"""

from __future__ import annotations

WORLD = "world"
ROBOT = "world/robot"
TABLE = "world/table"
OBSTACLES = "world/obstacles"
CUBE = "world/cube"
CUBE_REF = "world/cube_ref"
CUBE_START = "world/cube_start"
CUBE_GOAL = "world/cube_goal"
TREES = "world/plan/trees"
PATH_FOUND = "world/plan/path_found"
PATH = "world/plan/path"
HANDS = "world/plan/hands"
TRAJECTORY_CUBE = "world/trajectory/cube"

SIM = "sim"
"""Everything of the simulated run."""
TREE_NODES = "plan/tree_nodes"
PATH_JOINTS = "plan/path/joints"
PATH_PHASE = "plan/phase"
TRAJECTORY_JOINTS = "trajectory/joints"
SIM_JOINTS = "sim/joints"
HAND_POSITION_ERROR = "sim/hands/position_error"
HAND_ROTATION_ERROR = "sim/hands/rotation_error"
CUBE_GOAL_POSITION_ERROR = "sim/cube/goal_position_error"
CUBE_GOAL_ROTATION_ERROR = "sim/cube/goal_rotation_error"
CUBE_REF_POSITION_ERROR = "sim/cube/ref_position_error"
GRASP_FORCE = "sim/grasp/force"
CONTACTS = "sim/contacts"
SIM_PHASE = "sim/phase"
LIMITS = "robot/limits"
LOG = "log"
REPORT = "report"

SIM_QUANTITIES = ("q", "q_ref", "dq", "dq_ref", "tau", "tracking_error")
"""What ``sim/joints/<group>/`` holds."""
TRAJECTORY_QUANTITIES = ("q", "dq", "ddq")
"""What ``trajectory/joints/<group>/`` holds."""


def joints(prefix: str, group: str, quantity: str) -> str:
    """``<prefix>/<group>/<quantity>``, e.g. joints(SIM_JOINTS, "left_arm", "tau")."""
    return f"{prefix}/{group}/{quantity}"


def obstacle(name: str) -> str:
    return f"{OBSTACLES}/{name}"


def tree(index: int) -> str:
    """Planner tree `index` (0 grows from the start, 1 from the goal)."""
    return f"{TREES}/{index}"


def hands(phase: str) -> str:
    """The hands' paths of one phase of the task."""
    return f"{HANDS}/{phase}"


def limits(group: str) -> str:
    return f"{LIMITS}/{group}"
