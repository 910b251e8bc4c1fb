"""The pybullet world: the robot under torque control, the table, the obstacles, the cube.

Built from the same `Scenario` and asset folder as the `Scene`, so that the simulated robot
is the pinocchio model the controller computes with: the profile's URDF (pybullet resolves
its `package://` meshes itself), with the profile's locked joints made fixed joints (in a
copy whose mesh paths are resolved). Four differences between pybullet's reading of the
URDF and pinocchio's are removed here (tests/test_sim.py checks that the two models agree):

- links without an `<inertial>` tag (the Nextage's `LARM_EFF_Link`, `RARM_EFF_Link`) get
  1 kg and a unit inertia in pybullet but nothing in pinocchio: they are set massless;
- pybullet recomputes inertias from the collision shapes unless told to read them from the
  file (`URDF_USE_INERTIA_FROM_FILE`);
- pybullet makes URDF cylinders convex hulls with a 1 mm margin around them, unless told to
  keep them cylinders (`URDF_USE_IMPLICIT_CYLINDER`): the planner's 1 mm clearance would
  then be no clearance (a Baxter wrist planned 1.9 mm past the box dragged it away);
- pybullet applies the URDF's viscous joint damping (`<dynamics damping=...>`) and its own
  link damping (0.04) that pinocchio's rigid-body model does not have: both are set to
  zero, the controller's PD supplies the damping. (pybullet ignores the URDF's joint
  `friction`, as pinocchio's dynamics do.)

The broad phase pairs only what can touch (`SimWorld._filter_contacts`): pybullet's robot
has no self-collision, so its own pairs, and the static ones, are never paired.

The contacts are solved exactly at each step (Bullet's MLCP solver, Dantzig's pivoting)
for the robots whose profile asks for it, else by pybullet's 50 sweeps of sequential
impulses (`SimOptions.exact_contacts` says why).

The box is the scenario's: a convex hull of its corners (as the lab's cube, a mesh: it rests
on pybullet's collision margins, 1 mm up), of its mass, with the friction of the lab's cube
and three times the inertia pybullet computes for it (the lab's cube URDF asks for that
`inertia_scaling`: it steadies a light box between two hands).

Each world has its own physics client (DIRECT unless a GUI is asked for), so several can
live in one process. The 1 kHz loop calls `read_state()`, `read_cube()` (which write into
its logs' rows), `step(tau)` and `contact_counts()`: each is one pybullet call (plus the
step).
"""

from __future__ import annotations

import contextlib
import ctypes
import operator
import os
import sys
import tempfile
import xml.etree.ElementTree as ElementTree
from collections.abc import Iterator, Sequence
from copy import deepcopy
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from workbench.assets import Assets
from workbench.options import AT_LEAST_ONE, POSITIVE, check_ranges
from workbench.robot import ModelFiles, RobotProfile, load_profile
from workbench.scenario import Box, Placement, Scenario
from workbench.trajectory import CONTROL_STEP_S


@contextlib.contextmanager
def _quiet():
    """Silence what C code prints meanwhile (file descriptors 1 and 2): pybullet prints its
    banner and, loading the URDFs, warnings about the massless frame links that SimWorld
    then fixes. Its real failures raise `pybullet.error`, which this leaves alone."""
    with contextlib.suppress(AttributeError, OSError, ValueError):
        sys.stdout.flush()
        sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        _LIBC.fflush(None)  # C's buffered output, or it would reach the restored descriptors
        for fd, copy in zip((1, 2), saved):
            os.dup2(copy, fd)
            os.close(copy)
        os.close(null)


_LIBC = ctypes.CDLL(None)


with _quiet():
    import pybullet

DT = CONTROL_STEP_S
"""Simulation time step (s): the controller's, 1 kHz."""
GRAVITY = 9.81
"""Gravity (m/s^2), pinocchio's default."""
TOUCH = 0.0
"""Largest contact distance (m) that counts as touching: pybullet also reports points of
its contact manifolds that are still apart (up to its contact breaking threshold, 2 cm)."""
BOX_FRICTION = 1.0
"""Lateral friction of the box (the lab's cube's)."""
BOX_INERTIA_SCALING = 3.0
"""Factor on the inertia pybullet computes for the box (the lab's cube's `inertia_scaling`)."""


@dataclass(frozen=True)
class SimOptions:
    dt: float = DT
    """The simulation's time step (s): the controller's."""
    gui: bool = False
    """Open pybullet's own window (one per process) instead of running headless."""
    solver_iterations: int = 50
    """Constraint solver iterations per step (pybullet's default): the sweeps of sequential
    impulses without `exact_contacts`, and with it those of the projected Gauss-Seidel
    that Bullet falls back to on a step whose direct solve fails."""
    exact_contacts: bool = True
    """For a robot whose profile asks for it (`[sim] exact_contacts`: the Nextage, Talos,
    Tiago Pro, G1), solve each step's contacts, friction and active joint limits as one
    complementarity problem by Dantzig's pivoting (Bullet's MLCP solver), not by
    `solver_iterations` sweeps of sequential impulses. Two hands squeezing a box never
    bring the sweeps to their residual (every held step of the default task used all 50):
    the direct solve is exact, and cheaper there, 70 us a held step against 118. Friction
    is then a pyramid (two rows in the contact plane, each bounded by the normal force, as
    in ODE), not the sweeps' cone. False: the sweeps for every robot, to compare
    (docs/measurements.md has the figures of both)."""

    def __post_init__(self) -> None:
        check_ranges(self, dt=POSITIVE, solver_iterations=AT_LEAST_ONE)


@dataclass(frozen=True)
class Contacts:
    """Which links touch what, now: names of distinct robot links (sorted)."""

    robot_obstacle: tuple[str, ...]
    robot_table: tuple[str, ...]
    cube_hands: tuple[str, ...]
    """Robot links touching the cube (the two hand links while it is held)."""

    @property
    def counts(self) -> tuple[int, int, int]:
        return len(self.robot_obstacle), len(self.robot_table), len(self.cube_hands)


class SimWorld:
    """A pybullet world of one scenario, stepped at `options.dt` under joint torques.

    Joint vectors (q, dq, tau) are in pinocchio's order, given by `joint_names`
    (`scene.joint_names`); `SimWorld.for_scene(scene)` builds it from a Scene.
    """

    def __init__(
        self,
        scenario: Scenario,
        package_dir: str | Path,
        joint_names: Sequence[str],
        options: SimOptions = SimOptions(),
    ):
        package_dir = Path(package_dir)
        robot = load_profile(scenario.robot)
        files = robot.model_files(package_dir)
        table_urdf = Assets(package_dir).table_urdf
        if not table_urdf.is_file():
            raise FileNotFoundError(f"model file missing: {table_urdf}")
        self.scenario = scenario
        self.options = options
        self.dt = options.dt
        self.time = 0.0
        with _quiet():
            self._client = pybullet.connect(pybullet.GUI if options.gui else pybullet.DIRECT)
        if self._client < 0:
            raise RuntimeError("pybullet could not connect (a GUI is already open?)")
        client = self._client
        pybullet.setGravity(0.0, 0.0, -GRAVITY, physicsClientId=client)
        exact = options.exact_contacts and robot.exact_contacts
        solver = {"constraintSolverType": pybullet.CONSTRAINT_SOLVER_LCP_DANTZIG} if exact else {}
        with _quiet():  # (pybullet prints that it switched solvers)
            pybullet.setPhysicsEngineParameter(
                fixedTimeStep=options.dt,
                numSubSteps=0,
                numSolverIterations=options.solver_iterations,
                physicsClientId=client,
                **solver,
            )
        # Headless, nothing draws the visual meshes: not reading them takes the Nextage's
        # load from 70-95 ms to 8 (the collision shapes, hence the physics, are the same).
        headless = 0 if options.gui else pybullet.URDF_IGNORE_VISUAL_SHAPES
        with _quiet(), _robot_urdf(robot, files) as robot_urdf:
            self.robot = pybullet.loadURDF(
                str(robot_urdf),
                *_position_orientation(scenario.robot_base),
                useFixedBase=True,
                flags=pybullet.URDF_USE_INERTIA_FROM_FILE
                | pybullet.URDF_USE_IMPLICIT_CYLINDER
                | headless,
                physicsClientId=client,
            )
            self.table = pybullet.loadURDF(
                str(table_urdf),
                *_position_orientation(scenario.table),
                useFixedBase=True,
                flags=headless,
                physicsClientId=client,
            )
        self._massless_links = _links_without_inertia(files.urdf)
        self.cube = self._add_cube(scenario.cube, scenario.cube_start)
        self.obstacles = [self._add_box(o.size, o.placement) for o in scenario.obstacles]
        self._obstacle_set = frozenset(self.obstacles)

        self.link_names = {-1: "base_link"}
        by_name = {}
        for index in range(pybullet.getNumJoints(self.robot, physicsClientId=client)):
            info = pybullet.getJointInfo(self.robot, index, physicsClientId=client)
            by_name[info[1].decode()] = index
            self.link_names[index] = info[12].decode()
        missing = [name for name in joint_names if name not in by_name]
        if missing:
            raise KeyError(f"joints not in the robot's URDF: {', '.join(missing)}")
        self.joint_names = tuple(joint_names)
        self.joint_indices = [by_name[name] for name in joint_names]
        self._make_rigid_body_model(client)
        self._filter_contacts(client)
        # Torque control: the default velocity motors would hold every joint still.
        pybullet.setJointMotorControlArray(
            self.robot,
            self.joint_indices,
            pybullet.VELOCITY_CONTROL,
            forces=[0.0] * len(self.joint_indices),
            physicsClientId=client,
        )

    @staticmethod
    def for_scene(scene, options: SimOptions = SimOptions()) -> SimWorld:
        """The world of a `Scene`'s scenario and model files, joints in its model's order."""
        return SimWorld(scene.scenario, scene.package_dir, scene.joint_names, options)

    def _make_rigid_body_model(self, client: int):
        """Make pybullet's robot the rigid-body model pinocchio reads (see module docstring)."""
        for index, name in self.link_names.items():
            changes = {"linearDamping": 0.0, "angularDamping": 0.0}
            if index >= 0:
                changes["jointDamping"] = 0.0
            if index >= 0 and name in self._massless_links:  # (the fixed base is massless)
                changes.update(mass=0.0, localInertiaDiagonal=[0.0, 0.0, 0.0])
            pybullet.changeDynamics(self.robot, index, physicsClientId=client, **changes)

    def _filter_contacts(self, client: int) -> None:
        """Let the broad phase pair only what can touch (`_CONTACT_GROUPS`): the moving robot
        links with the table, the obstacles and the cube; the robot's links fixed to its
        base with the cube alone; the table and the obstacles with the cube. Left out are
        pairs pybullet never turned into contacts anyway (its robot has no self-collision,
        static bodies none with each other) but still paired and rejected at every step,
        and the links fixed to the base against the fixed world (neither moves, and a scene
        where they met would plan nothing). The contacts are the same, step for step; the
        solver may meet them in another order (on obstacles.toml, 2 runs of 30 moved within
        its tolerance: tracking RMS 0.93 -> 0.74 mrad), for about 2 us a step less."""
        moving = _moving_links(self.robot, client)
        for link in self.link_names:
            group = "robot" if link in moving else "robot_fixed"
            self._set_group(self.robot, link, group, client)
        for body in (self.table, *self.obstacles):
            self._set_group(body, -1, "world", client)
        self._set_group(self.cube, -1, "cube", client)

    @staticmethod
    def _set_group(body: int, link: int, group: str, client: int) -> None:
        bit, touches = _CONTACT_GROUPS[group]
        mask = 0
        for other in touches:
            mask |= _CONTACT_GROUPS[other][0]
        pybullet.setCollisionFilterGroupMask(body, link, bit, mask, physicsClientId=client)

    def _add_cube(self, box: Box, placement: Placement) -> int:
        client = self._client
        corners = [
            [sx * box.size[0] / 2, sy * box.size[1] / 2, sz * box.size[2] / 2]
            for sx in (-1, 1)
            for sy in (-1, 1)
            for sz in (-1, 1)
        ]
        shape = pybullet.createCollisionShape(
            pybullet.GEOM_MESH, vertices=corners, physicsClientId=client
        )
        position, orientation = _position_orientation(placement)
        cube = pybullet.createMultiBody(
            baseMass=box.mass,
            baseCollisionShapeIndex=shape,
            basePosition=position,
            baseOrientation=orientation,
            physicsClientId=client,
        )
        inertia = np.array(pybullet.getDynamicsInfo(cube, -1, physicsClientId=client)[2])
        pybullet.changeDynamics(
            cube,
            -1,
            lateralFriction=BOX_FRICTION,
            localInertiaDiagonal=(BOX_INERTIA_SCALING * inertia).tolist(),
            physicsClientId=client,
        )
        return cube

    def _add_box(self, size, placement: Placement) -> int:
        half = [s / 2 for s in size]
        shape = pybullet.createCollisionShape(
            pybullet.GEOM_BOX, halfExtents=half, physicsClientId=self._client
        )
        visual = pybullet.createVisualShape(
            pybullet.GEOM_BOX,
            halfExtents=half,
            rgbaColor=[0.85, 0.25, 0.2, 1.0],
            physicsClientId=self._client,
        )
        position, orientation = _position_orientation(placement)
        return pybullet.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=shape,
            baseVisualShapeIndex=visual,
            basePosition=position,
            baseOrientation=orientation,
            physicsClientId=self._client,
        )

    # ------------------------------------------------------------------ the loop

    def reset(self, q: np.ndarray, dq: np.ndarray | None = None):
        """Put the robot's joints at q (and dq, default zero); the clock restarts at 0."""
        dq = np.zeros(len(q)) if dq is None else dq
        for index, value, rate in zip(self.joint_indices, q, dq):
            pybullet.resetJointState(
                self.robot, index, float(value), float(rate), physicsClientId=self._client
            )
        self.time = 0.0

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Measured joint positions and velocities, in pinocchio's order."""
        q, dq = np.empty(len(self.joint_indices)), np.empty(len(self.joint_indices))
        self.read_state(q, dq)
        return q, dq

    def read_state(self, q: np.ndarray, dq: np.ndarray) -> None:
        """`state()` written into q and dq (rows of the 1 kHz loop's logs): one pybullet
        call, no arrays made."""
        states = pybullet.getJointStates(
            self.robot, self.joint_indices, physicsClientId=self._client
        )
        q[:] = list(map(_POSITION, states))
        dq[:] = list(map(_VELOCITY, states))

    def step(self, tau: np.ndarray):
        """Apply joint torques (pinocchio's order) for one time step."""
        pybullet.setJointMotorControlArray(
            self.robot,
            self.joint_indices,
            pybullet.TORQUE_CONTROL,
            forces=tau.tolist(),
            physicsClientId=self._client,
        )
        pybullet.stepSimulation(physicsClientId=self._client)
        self.time += self.dt

    # ------------------------------------------------------------------ the cube

    def cube_xyzquat(self) -> np.ndarray:
        """The cube's placement as x, y, z, qx, qy, qz, qw (`pin.SE3ToXYZQUAT`'s xyzquat)."""
        xyzquat = np.empty(7)
        self.read_cube(xyzquat)
        return xyzquat

    def read_cube(self, xyzquat: np.ndarray) -> None:
        """`cube_xyzquat()` written into a (7,) row."""
        position, orientation = pybullet.getBasePositionAndOrientation(
            self.cube, physicsClientId=self._client
        )
        xyzquat[:3] = position
        xyzquat[3:] = orientation

    def cube_placement(self) -> pin.SE3:
        return pin.XYZQUATToSE3(self.cube_xyzquat())

    def place_cube(self, placement: pin.SE3 | Placement):
        """Put the cube at `placement`, at rest."""
        placement = placement.se3() if isinstance(placement, Placement) else placement
        xyzquat = pin.SE3ToXYZQUAT(placement)
        client = self._client
        pybullet.resetBasePositionAndOrientation(
            self.cube, xyzquat[:3].tolist(), xyzquat[3:].tolist(), physicsClientId=client
        )
        pybullet.resetBaseVelocity(self.cube, [0.0] * 3, [0.0] * 3, physicsClientId=client)

    # ------------------------------------------------------------------ queries

    def contacts(self) -> Contacts:
        """Robot links touching (at `TOUCH` or closer) an obstacle, the table, the cube,
        after the last step."""
        client = self._client

        def touching(other: int) -> tuple[str, ...]:
            points = pybullet.getContactPoints(self.robot, other, physicsClientId=client)
            return tuple(sorted({self.link_names[p[3]] for p in points if p[8] <= TOUCH}))

        on_obstacles = sorted({name for o in self.obstacles for name in touching(o)})
        return Contacts(tuple(on_obstacles), touching(self.table), touching(self.cube))

    def contact_counts(self) -> tuple[int, int, int]:
        """`contacts().counts` from one pybullet query: for sampling in the 1 kHz loop."""
        points = pybullet.getContactPoints(self.robot, physicsClientId=self._client)
        if not points:
            return 0, 0, 0
        touching = {(p[2], p[3]) for p in points if p[8] <= TOUCH}  # (other body, robot link)
        obstacles = {link for body, link in touching if body in self._obstacle_set}
        table = sum(1 for body, _ in touching if body == self.table)
        cube = sum(1 for body, _ in touching if body == self.cube)
        return len(obstacles), table, cube

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """pybullet's joint-space mass matrix at q, rows and columns in pinocchio's order."""
        movable = self._movable_indices()
        positions = [0.0] * len(movable)
        for index, value in zip(self.joint_indices, q):
            positions[movable.index(index)] = float(value)
        matrix = np.array(
            pybullet.calculateMassMatrix(self.robot, positions, physicsClientId=self._client)
        )
        order = [movable.index(index) for index in self.joint_indices]
        return matrix[np.ix_(order, order)]

    def inverse_dynamics(self, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray) -> np.ndarray:
        """pybullet's joint torques for (q, dq, ddq), in pinocchio's order (for checks)."""
        movable = self._movable_indices()
        vectors = []
        for values in (q, dq, ddq):
            full = [0.0] * len(movable)
            for index, value in zip(self.joint_indices, values):
                full[movable.index(index)] = float(value)
            vectors.append(full)
        torques = np.array(
            pybullet.calculateInverseDynamics(self.robot, *vectors, physicsClientId=self._client)
        )
        return torques[[movable.index(index) for index in self.joint_indices]]

    def _movable_indices(self) -> list[int]:
        client = self._client
        return [
            index
            for index in range(pybullet.getNumJoints(self.robot, physicsClientId=client))
            if pybullet.getJointInfo(self.robot, index, physicsClientId=client)[2]
            != pybullet.JOINT_FIXED
        ]

    def link_position(self, link_name: str) -> np.ndarray:
        """World position of a robot link's frame (for tests and diagnostics)."""
        index = next(i for i, name in self.link_names.items() if name == link_name)
        if index < 0:
            return np.array(
                pybullet.getBasePositionAndOrientation(self.robot, physicsClientId=self._client)[0]
            )
        state = pybullet.getLinkState(
            self.robot, index, computeForwardKinematics=True, physicsClientId=self._client
        )
        return np.array(state[4])

    def body_placement(self, body: int) -> pin.SE3:
        position, orientation = pybullet.getBasePositionAndOrientation(
            body, physicsClientId=self._client
        )
        return pin.XYZQUATToSE3(np.array((*position, *orientation)))

    # ------------------------------------------------------------------ lifetime

    def close(self):
        if self._client is not None and self._client >= 0:
            with contextlib.suppress(pybullet.error):
                pybullet.disconnect(physicsClientId=self._client)
        self._client = None

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc):
        self.close()


_POSITION, _VELOCITY = operator.itemgetter(0), operator.itemgetter(1)
"""A joint state's position and velocity (`read_state`: faster than a comprehension)."""
_CONTACT_GROUPS = {
    "robot": (1, ("world", "cube")),
    "robot_fixed": (2, ("cube",)),
    "world": (4, ("robot", "cube")),
    "cube": (8, ("robot", "robot_fixed", "world")),
}
"""Contact groups (`SimWorld._filter_contacts`): each one's bit and the groups it touches
(symmetric: pybullet pairs two bodies when each one's mask has the other's bit)."""


def _moving_links(robot: int, client: int) -> frozenset[int]:
    """The robot's links below at least one moving joint (the others are fixed to its base)."""
    moving: set[int] = set()
    for index in range(pybullet.getNumJoints(robot, physicsClientId=client)):
        info = pybullet.getJointInfo(robot, index, physicsClientId=client)
        parent = info[16]
        if info[2] != pybullet.JOINT_FIXED or parent in moving:
            moving.add(index)
    return frozenset(moving)


def _links_without_inertia(urdf: Path) -> frozenset[str]:
    """Links of the URDF without an <inertial> tag: pybullet gives them 1 kg, pinocchio none."""
    root = ElementTree.parse(urdf).getroot()
    return frozenset(
        link.get("name") for link in root.iter("link") if link.find("inertial") is None
    )


@contextlib.contextmanager
def _robot_urdf(robot: RobotProfile, files: ModelFiles) -> Iterator[Path]:
    """The URDF for pybullet: the profile's own, or, when the profile locks joints or makes
    visual meshes collide (`collision.from_visual`), a temporary copy with the joints fixed
    at their values, those links' visuals copied as collisions and every mesh path made
    absolute."""
    if not robot.locked and not robot.collision_from_visual:
        yield files.urdf
        return
    tree = ElementTree.parse(files.urdf)
    for joint in tree.getroot().iter("joint"):
        if joint.get("name") in robot.locked:
            _fix_joint(joint, robot.locked[joint.get("name")])
    for link in tree.getroot().iter("link"):
        if link.get("name") in robot.collision_from_visual:
            for visual in link.findall("visual"):
                collision = ElementTree.SubElement(link, "collision")
                for tag in ("origin", "geometry"):
                    if visual.find(tag) is not None:
                        collision.append(deepcopy(visual.find(tag)))
    for mesh in tree.getroot().iter("mesh"):
        mesh.set("filename", str(_mesh_path(mesh.get("filename", ""), files)))
    with tempfile.TemporaryDirectory(prefix="workbench-urdf-") as folder:
        path = Path(folder) / files.urdf.name
        tree.write(path)
        yield path


def _fix_joint(joint: ElementTree.Element, value: float) -> None:
    """Make a revolute or prismatic URDF joint a fixed one at `value`."""
    origin = joint.find("origin")
    if origin is None:
        origin = ElementTree.SubElement(joint, "origin")
    axis_tag = joint.find("axis")
    axis = np.array(
        [float(v) for v in (axis_tag.get("xyz") if axis_tag is not None else "1 0 0").split()]
    )
    axis /= np.linalg.norm(axis)
    xyz = np.array([float(v) for v in origin.get("xyz", "0 0 0").split()])
    rpy = [float(v) for v in origin.get("rpy", "0 0 0").split()]
    placement = pin.SE3(pin.rpy.rpyToMatrix(*rpy), xyz)
    if joint.get("type") == "prismatic":
        motion = pin.SE3(np.eye(3), value * axis)
    else:
        motion = pin.SE3(pin.exp3(value * axis), np.zeros(3))
    placement = placement * motion
    origin.set("xyz", " ".join(repr(float(v)) for v in placement.translation))
    origin.set("rpy", " ".join(repr(float(v)) for v in pin.rpy.matrixToRpy(placement.rotation)))
    joint.set("type", "fixed")
    for tag in ("axis", "limit", "mimic", "dynamics", "safety_controller", "calibration"):
        for child in joint.findall(tag):
            joint.remove(child)


def _mesh_path(filename: str, files: ModelFiles) -> Path:
    """A URDF mesh filename as an absolute path: `package://` in the profile's package
    folders, a relative one beside the URDF."""
    if filename.startswith("package://"):
        # Talos's URDF writes `package:///example-robot-data/...`: the name after the slashes.
        relative = filename[len("package://") :].lstrip("/")
        for folder in files.package_dirs:
            if (folder / relative).is_file():
                return folder / relative
        return files.package_dirs[0] / relative
    if filename.startswith("file://"):
        return Path(filename[len("file://") :])
    return (files.urdf.parent / filename).resolve()


def _position_orientation(placement: Placement) -> tuple[list[float], list[float]]:
    xyzquat = pin.SE3ToXYZQUAT(placement.se3())
    return xyzquat[:3].tolist(), xyzquat[3:].tolist()
