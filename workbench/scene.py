"""The scene: the robot's kinematic and collision model, the table, the obstacles, the cube.

The robot is the scenario's profile (`workbench.robot`): its URDF and SRDF, with the
profile's locked joints taken out (pinocchio's reduced model), its hand frames, rest
posture, still and redundant joints and limits. The box is the scenario's (`Box`): its
hooks, and where each hand frame goes to hold one (`hook_offsets`), follow from its size
and the profile's grasp offsets.

One `Scene` is built per scenario and shared read-only by every stage. Its queries
(`collides`, `collision_pairs`, `hand_placements`, ...) need mutable pinocchio `Data`;
each thread gets its own (`Scene.data()`), so a planner thread and the UI thread can
query the same scene at once.

Configurations: every joint vector of the workbench (`q` of the grasp, the paths, the
trajectories, the controller, the simulator) has one coordinate per degree of freedom
(`model.nv`): the tangent vector at pinocchio's neutral configuration, so that
``pin.integrate(model, pin.neutral(model), q)`` is pinocchio's configuration
(`Scene.pin_q`). For revolute and prismatic joints the two are the same numbers; a
continuous joint (PR2's rolls: pinocchio gives it cos and sin, two coordinates and one
velocity) is then its angle, unbounded (its limits are infinite), which is also what
pybullet reads. Sums and differences of such vectors are pinocchio's `integrate` and
`difference` in this chart (the splines and the PD errors live in the tangent space), and
models without continuous joints pay nothing for it.

Collision pairs checked (coal, through pinocchio's geometry model):

- robot self-collision, all link pairs except those the SRDF disables (without an SRDF,
  except adjacent links: those on a joint and on its parent joint, which touch where they
  join), and except the profile's `collision.disable` pairs;
- every moving robot link against the table and every obstacle;
- the cube against the table and every obstacle;
- every moving robot link against the cube, except the two hands that hold it
  (the hands overlap the cube's faces a little by design).
"""

from __future__ import annotations

import copy
import math
import threading
import warnings
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass, field
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from workbench import palette
from workbench.assets import ModelFileError
from workbench.robot import RobotProfile, load_profile
from workbench.scenario import TABLE_TOP_SIZE, Placement, Scenario

CLEARANCE = 0.002
"""Security margin (m) between the robot or the cube and the table or obstacles: a grasp
closer than this counts as colliding (`Scene.collides`), so that planned paths leave room
for the trajectory's rounding and the controller's tracking errors (which are checked
against actual contact, `clearance=0`). Small, because the lab's own goal grasp passes
the wall with its right wrist 2.5 mm away."""

CUBE_SAG = 0.004
"""Extra clearance (m) of the cube from the obstacles when planning: in the simulator the
cube rests 4 mm lower than the lab's resting height (its 5 mm gap above the table), and
where a hand beside an obstacle cannot take it lower it is carried that much low."""


@dataclass
class CollisionChecker:
    """Coal's per-pair state for one set of margins, and its broad phase: an AABB pre-check
    of every pair before the exact test, 10x faster than testing every pair exactly
    (measured on a free grasp: 21 us against 207 us for the 742 pairs), with the same
    verdicts, margins included."""

    geometry: pin.GeometryData
    broad_phase: pin.BroadPhaseManager_NaiveCollisionManager


@dataclass
class SceneData:
    """The mutable pinocchio and coal workspace of one thread."""

    model: pin.Data
    checkers: dict[tuple[float, float | None], CollisionChecker]
    """One per (clearance, hands_clearance) asked for, made on first use."""


class Scene:
    """The robot placed at its base, its collision model, the table, obstacles and cube.

    `package_dir` is the lab's model folder (the table, and the robots whose profile says
    `source = "lab"`); other profiles' model files are found where their source keeps them.
    """

    def __init__(self, scenario: Scenario, package_dir: str | Path):
        package_dir = Path(package_dir)
        robot = load_profile(scenario.robot)
        files = robot.model_files(package_dir)
        self.scenario = scenario
        self.package_dir = package_dir
        self.robot: RobotProfile = robot
        self.robot_files = files

        model, collision = _loaded(files.urdf, lambda: _robot_models(files, pin.COLLISION))
        if robot.locked:
            model, (collision,) = _locked(robot, model, (collision,))
        _check_joints(robot, model)
        if robot.collision_from_visual:  # some links collide by their visual meshes' hulls
            full, visual = _loaded(files.urdf, lambda: _robot_models(files, pin.VISUAL))
            if robot.locked:
                _, (visual,) = _locked(robot, full, (visual,))
            _collide_visuals(robot, model, collision, visual)
        if robot.soles:
            base = _on_soles(robot, model, collision, scenario.robot_base)
            scenario = scenario.replace(robot_base=base)
            self.scenario = scenario
        _place_base(model, (collision,), scenario.robot_base.se3())
        collision.addAllCollisionPairs()
        if files.srdf is not None:
            _check_srdf_links(robot, model, files.srdf)
            _loaded(files.srdf, lambda: pin.removeCollisionPairs(model, collision, str(files.srdf)))
        else:
            _remove_pairs(collision, lambda a, b: _adjacent(model, a.parentJoint, b.parentJoint))
        _remove_profile_pairs(robot, model, collision)
        self.model: pin.Model = model
        self._neutral = pin.neutral(model)
        self._plain = model.nq == model.nv
        """No continuous joint: the workbench's q is pinocchio's."""
        _fill_velocity_limits(robot, model)
        _set_effort_limits(robot, model)
        self.lower, self.upper = _tangent_limits(model)
        """The joint limits per coordinate of q, infinite for continuous joints."""
        self.acceleration_limit = np.full(model.nv, robot.acceleration_limit)
        self.collision_model: pin.GeometryModel = collision
        # The visual meshes (a quarter of a second of the Nextage's start-up) are read when
        # first asked for: the headless stages never look at them.
        self._visual = _LazyVisual(threading.Lock())
        self.robot_geometry_count = len(collision.geometryObjects)

        self.left_hand_id, self.right_hand_id = (
            _frame_id(robot, model, hand.frame, f"hands.{side}.frame")
            for side, hand in zip(("left", "right"), robot.hands)
        )
        self.hook_offsets = tuple(
            hook * hand.grasp().inverse() for hook, hand in zip(scenario.cube.hooks(), robot.hands)
        )
        """Where each hand frame is, in the box's frame, when it holds its hook."""
        self.hook_ids = tuple(
            _add_hook_frame(model, hand_id, hand.grasp(), side)
            for side, hand_id, hand in zip(("left", "right"), self.hand_ids, robot.hands)
        )
        """Frames (added to the model) at each hand's hook while it holds the box: where the
        hand's contact with the box is, so where the controller applies the squeeze."""
        self.approach = tuple(np.array(hand.approach) for hand in robot.hands)
        """The direction (in its own frame) in which each hand moves onto the box."""
        self.q_rest = self.configuration(robot.rest, "joints.rest")
        unbounded = ~np.isfinite(self.lower) | ~np.isfinite(self.upper)
        self.sampling_bounds = (
            np.where(unbounded, self.q_rest - math.pi, self.lower),
            np.where(unbounded, self.q_rest + math.pi, self.upper),
        )
        """(lower, upper) where the free motions' searches draw samples: the limits, and a
        turn about the rest posture for continuous joints."""
        self.still_indices = np.array(
            [self._index(name, "joints.still") for name in robot.still], dtype=int
        )
        """Joints (q indices) that the free motions keep where they are."""
        self.redundant_direction = np.zeros(model.nv)
        """Per unit of turn, how much the grasp's restarts turn each redundant joint."""
        for name, factor in robot.redundant.items():
            self.redundant_direction[self._index(name, "joints.redundant")] = factor
        self._reach = [_arm_reach(model, hand_id) for hand_id in self.hand_ids]
        self.joint_groups = _joint_groups(model, self.hand_ids)
        """(group name, joint names) of the torso (joints of neither arm alone), the left
        arm and the right arm, each in model order; empty groups left out."""

        self.table_id = self._add_box("table", TABLE_TOP_SIZE, scenario.table_top)
        self.obstacle_ids = [
            self._add_box(f"obstacle:{o.name}", o.size, o.placement.se3())
            for o in scenario.obstacles
        ]
        self.cube_id = self._add_box("cube", scenario.cube.size, pin.SE3.Identity())
        self._add_environment_pairs()
        self._local = threading.local()

    def for_scenario(self, scenario: Scenario) -> Scene:
        """This scene for `scenario`: itself when the scenarios are equal; its models (and
        each thread's workspace) shared when only what a Scene is not built from differs
        (`Scenario.world_key`: the cube's placements, the name, the seed); else a new
        Scene. The one way the benchmark, the page and its worker reuse a Scene."""
        if scenario == self.scenario:
            return self
        if scenario.world_key() != self.scenario.world_key():
            return Scene(scenario, self.package_dir)
        scene = copy.copy(self)
        scene.scenario = scenario
        return scene

    def with_cube(self, start: Placement, goal: Placement) -> Scene:
        """This scene with other cube start and goal placements: the models (and each
        thread's workspace) are shared, since the cube's placements are not built in."""
        return self.for_scenario(self.scenario.replace(cube_start=start, cube_goal=goal))

    # ------------------------------------------------------------------ building

    @property
    def visual_model(self) -> pin.GeometryModel:
        """The robot's visual meshes and the scene's boxes (read on first use, then kept)."""
        lazy = self._visual
        with lazy.lock:
            if lazy.model is None:
                model, visual = _loaded(
                    self.robot_files.urdf, lambda: _robot_models(self.robot_files, pin.VISUAL)
                )
                if self.robot.locked:
                    model, (visual,) = _locked(self.robot, model, (visual,))
                _place_base(model, (visual,), self.scenario.robot_base.se3())
                for box in lazy.boxes:
                    visual.addGeometryObject(box.copy())
                lazy.model = visual
            return lazy.model

    def _add_box(self, name: str, size, placement: pin.SE3) -> int:
        # The page's colours (workbench.palette), which the recording draws these boxes in.
        rgb = {"table": palette.TABLE, "cube": palette.START}.get(name, palette.OBSTACLE)
        box = pin.GeometryObject(name, 0, 0, placement, coal.Box(*size))
        box.meshColor = np.array([c / 255 for c in rgb] + [1.0])
        self._visual.boxes.append(box.copy())
        return self.collision_model.addGeometryObject(box)

    def _add_environment_pairs(self):
        collision = self.collision_model
        hand_links = {link for hand in self.robot.hands for link in hand.links}
        known = {frame.name for frame in self.model.frames}
        for side, hand in zip(("left", "right"), self.robot.hands):
            for link in hand.links:
                if link not in known:
                    raise self.robot.error(f"hands.{side}.links", f"the model has no link {link!r}")
        hands = {
            i
            for i, g in enumerate(collision.geometryObjects[: self.robot_geometry_count])
            if self.model.frames[g.parentFrame].name in hand_links
        }
        moving = [
            i
            for i, g in enumerate(collision.geometryObjects[: self.robot_geometry_count])
            if g.parentJoint != 0
        ]
        fixed = [self.table_id, *self.obstacle_ids]
        # Environment pairs first: with stop-at-first-collision they are the likeliest to hit.
        pairs = [pin.CollisionPair(self.cube_id, f) for f in fixed]
        pairs += [pin.CollisionPair(r, f) for f in fixed for r in moving]
        pairs += [pin.CollisionPair(r, self.cube_id) for r in moving if r not in hands]
        # Copies: the pair list hands out references that removeAllCollisionPairs recycles.
        self_pairs = [pin.CollisionPair(p.first, p.second) for p in collision.collisionPairs]
        # Last, the hands against the cube: checked only when asked (`hands_clearance`).
        hand_pairs = [pin.CollisionPair(h, self.cube_id) for h in sorted(hands)]
        collision.removeAllCollisionPairs()
        for pair in pairs + self_pairs + hand_pairs:
            collision.addCollisionPair(pair)
        self._environment_pair = np.array(
            [
                p.first >= self.robot_geometry_count or p.second >= self.robot_geometry_count
                for p in collision.collisionPairs
            ]
        )
        self._hand_cube_pair = np.arange(len(collision.collisionPairs)) >= (
            len(pairs) + len(self_pairs)
        )

    # ------------------------------------------------------------------ data

    def data(self) -> SceneData:
        """This thread's workspace (created on first use)."""
        data = getattr(self._local, "data", None)
        if data is None:
            data = SceneData(self.model.createData(), {})
            self._local.data = data
        return data

    def _checker(self, clearance: float, hands_clearance: float | None) -> CollisionChecker:
        checkers = self.data().checkers
        key = (clearance, hands_clearance)
        if key not in checkers:
            checkers[key] = self._new_checker(clearance, hands_clearance)
        return checkers[key]

    def _new_checker(self, clearance: float, hands_clearance: float | None) -> CollisionChecker:
        geometry = pin.GeometryData(self.collision_model)
        for index, request in enumerate(geometry.collisionRequests):
            request.num_max_contacts = 1
            request.enable_contact = False
            # Each GJK from its own default guess, not the pair's last answer: with cached
            # guesses a verdict near a margin depended on the queries before it, so the
            # same case and seed planned differently after other runs in the process.
            # Pinocchio turns on coal's deprecated flag for this; only it turns it off.
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                request.enable_cached_gjk_guess = False
            if self._hand_cube_pair[index]:
                if hands_clearance is None:
                    geometry.deactivateCollisionPair(index)
                else:
                    request.security_margin = hands_clearance
                continue
            pair = {self.collision_model.collisionPairs[index].first}
            pair.add(self.collision_model.collisionPairs[index].second)
            if pair == {self.cube_id, self.table_id}:
                continue  # the cube rests 5 mm above the table: no margin between those two
            if self._environment_pair[index]:
                request.security_margin = clearance
            if self.cube_id in pair and pair & set(self.obstacle_ids) and clearance > 0:
                request.security_margin = clearance + CUBE_SAG
        broad_phase = pin.BroadPhaseManager_NaiveCollisionManager(
            self.model, self.collision_model, geometry
        )
        return CollisionChecker(geometry, broad_phase)

    # ------------------------------------------------------------------ queries

    def configuration(self, joints: dict[str, float], field_name: str | None = None) -> np.ndarray:
        """A configuration vector from joint names (joints not named stay at zero). An
        unknown name is a KeyError, or the profile's error naming `field_name`."""
        q = np.zeros(self.model.nv)
        for name, value in joints.items():
            q[self._index(name, field_name)] = value
        return q

    def pin_q(self, q: np.ndarray) -> np.ndarray:
        """Pinocchio's configuration (`model.nq` coordinates) of the workbench's q (one per
        degree of freedom, see the module docstring): q itself without continuous joints."""
        if self._plain:
            return q
        return pin.integrate(self.model, self._neutral, q)

    def from_pin_q(self, q: np.ndarray) -> np.ndarray:
        """The workbench's q of a pinocchio configuration (continuous joints' angles in
        (-pi, pi]): `pin_q`'s inverse."""
        if self._plain:
            return np.asarray(q, dtype=float).copy()
        return pin.difference(self.model, self._neutral, q)

    @property
    def continuous_joints(self) -> list[str]:
        """The names of the continuous joints (unbounded revolute ones)."""
        return [
            self.model.names[j] for j in range(1, self.model.njoints) if _continuous(self.model, j)
        ]

    def _index(self, joint: str, field_name: str | None = None) -> int:
        """The q index (a velocity index of pinocchio's) of a one-dimensional joint."""
        if not self.model.existJointName(joint):
            if field_name is None:
                raise KeyError(f"no joint named {joint!r}")
            locked = " (it is locked)" if joint in self.robot.locked else ""
            raise self.robot.error(field_name, f"the model has no moving joint {joint!r}{locked}")
        return self.model.joints[self.model.getJointId(joint)].idx_v

    @property
    def joint_names(self) -> list[str]:
        return list(self.model.names[1:])

    @property
    def hand_ids(self) -> tuple[int, int]:
        return self.left_hand_id, self.right_hand_id

    @property
    def hand_frames(self) -> tuple[str, str]:
        """The names of the left and right hand frames (the profile's)."""
        return tuple(hand.frame for hand in self.robot.hands)

    def hook_placements(self, cube: pin.SE3 | Placement) -> tuple[pin.SE3, pin.SE3]:
        """World placements of the left and right hooks of the cube at `cube`, as the hand
        frames hold them (`hook_offsets`): where the grasp puts the hand frames."""
        cube = _se3(cube)
        return cube * self.hook_offsets[0], cube * self.hook_offsets[1]

    def hand_placements(self, q: np.ndarray) -> tuple[pin.SE3, pin.SE3]:
        """World placements of the left and right hand frames at q."""
        data = self.data().model
        pin.forwardKinematics(self.model, data, self.pin_q(q))
        return (
            pin.updateFramePlacement(self.model, data, self.left_hand_id),
            pin.updateFramePlacement(self.model, data, self.right_hand_id),
        )

    def hand_positions(self, qs: np.ndarray) -> np.ndarray:
        """(k, 2, 3) positions of the left and right hand frames at each of the k rows of
        qs: a motion's hand paths, for checks and drawings. What `hand_placements` gives,
        row by row, without its per-call overhead (the trajectory's checks ask for
        thousands)."""
        model, data = self.model, self.data().model
        left, right = self.hand_ids
        kinematics, frame = pin.forwardKinematics, pin.updateFramePlacement
        positions = np.empty((len(qs), 2, 3))
        for row, configuration in enumerate(qs):
            kinematics(model, data, self.pin_q(configuration))
            positions[row, 0] = frame(model, data, left).translation
            positions[row, 1] = frame(model, data, right).translation
        return positions

    def out_of_reach(self, cube: pin.SE3 | Placement) -> str | None:
        """Which hook no configuration can reach, or None. A quick bound, not a proof of
        reachability: a hook is out of reach when it is farther from every position its
        arm's shoulder can take than the arm is long (`_Reach`)."""
        for hook, side, reach in zip(self.hook_placements(cube), ("left", "right"), self._reach):
            if reach is None:
                continue
            distance = reach.distance(hook.translation)
            if distance > reach.length:
                return (
                    f"the {side} hook is {distance - reach.length:.2f} m beyond the {side} "
                    "arm's reach"
                )
        return None

    def hook_positions(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions of the hooks' frames (`hook_ids`) at q: where the box's face
        centres are while the hands hold it (their midpoint the box's centre)."""
        data = self.data().model
        pin.forwardKinematics(self.model, data, self.pin_q(q))
        return tuple(
            pin.updateFramePlacement(self.model, data, frame).translation.copy()
            for frame in self.hook_ids
        )

    def within_limits(self, q: np.ndarray) -> bool:
        return bool(((q >= self.lower) & (q <= self.upper)).all())

    def limit_violations(self, q: np.ndarray) -> list[str]:
        """Names of the joints outside their limits at q."""
        low = q < self.lower
        high = q > self.upper
        return [name for name, bad in zip(self.joint_names, low | high) if bad]

    def collides(
        self,
        q: np.ndarray,
        cube: pin.SE3 | Placement,
        clearance: float = CLEARANCE,
        hands_clearance: float | None = None,
    ) -> bool:
        """Whether the robot at q holding the cube at `cube` comes closer than `clearance`
        to the table or an obstacle, or touches itself or the cube. `clearance=0` asks for
        actual contact. The hands may touch the cube (they hold it) unless
        `hands_clearance` is given: then they must keep that far from it (moving on or off
        it). Stops at the first colliding pair."""
        return self._check(q, cube, self._checker(clearance, hands_clearance))

    def collision_pairs(
        self,
        q: np.ndarray,
        cube: pin.SE3 | Placement,
        clearance: float = CLEARANCE,
        hands_clearance: float | None = None,
    ) -> list[tuple[str, str]]:
        """Every pair that `collides` would find, as (link or object, link or object)
        names, for diagnostics."""
        geometry = self._place(q, cube, self._checker(clearance, hands_clearance))
        pin.computeCollisions(self.collision_model, geometry, False)
        names = []
        for index, result in enumerate(geometry.collisionResults):
            if result.isCollision():
                pair = self.collision_model.collisionPairs[index]
                name = (self._object_name(pair.first), self._object_name(pair.second))
                if name not in names:
                    names.append(name)
        return names

    def _check(self, q, cube, checker: CollisionChecker) -> bool:
        self._place(q, cube, checker)
        checker.broad_phase.update(False)
        return bool(pin.computeCollisions(checker.broad_phase, True))

    def _place(self, q, cube, checker: CollisionChecker) -> pin.GeometryData:
        model = self.data().model
        pin.forwardKinematics(self.model, model, self.pin_q(q))
        pin.updateGeometryPlacements(self.model, model, self.collision_model, checker.geometry)
        checker.geometry.oMg[self.cube_id] = _se3(cube)
        return checker.geometry

    def _object_name(self, geometry_id: int) -> str:
        geometry = self.collision_model.geometryObjects[geometry_id]
        if geometry_id >= self.robot_geometry_count:
            return geometry.name
        return self.model.frames[geometry.parentFrame].name


def format_pairs(pairs, most: int | None = None) -> str:
    """Colliding pairs as people read them: "LARM_JOINT5_Link-obstacle:wall, ..." (the
    first `most` of them, and "..." when there are more)."""
    pairs = list(pairs)
    shown = pairs if most is None else pairs[:most]
    return ", ".join(f"{a}-{b}" for a, b in shown) + (" ..." if len(shown) < len(pairs) else "")


def scene_box(geometry_name: str) -> str | None:
    """ "table", "cube" or an obstacle's name for the boxes a Scene adds to the robot's
    models (named "table", "cube", "obstacle:<name>"); None for the robot's own geometry."""
    if geometry_name in ("table", "cube"):
        return geometry_name
    prefix, _, name = geometry_name.partition(":")
    return name if prefix == "obstacle" and name else None


def _se3(placement: pin.SE3 | Placement) -> pin.SE3:
    return placement.se3() if isinstance(placement, Placement) else placement


@dataclass
class _LazyVisual:
    """The visual model, once read (shared by the copies `with_cube` makes)."""

    lock: threading.Lock
    model: pin.GeometryModel | None = None
    boxes: list = field(default_factory=list)
    """The table, obstacles and cube, added to the visual model when it is read."""


def _robot_models(files, kind: pin.GeometryType) -> tuple[pin.Model, pin.GeometryModel]:
    """The URDF's kinematic model and its collision or visual geometry."""
    model = pin.buildModelFromUrdf(str(files.urdf))
    package_dirs = [str(d) for d in files.package_dirs]
    return model, pin.buildGeomFromUrdf(model, str(files.urdf), kind, package_dirs=package_dirs)


def _place_base(model: pin.Model, geometry_models, base: pin.SE3):
    """Put the robot's fixed base at `base`: every placement expressed in the universe moves."""
    for joint in range(1, model.njoints):
        if model.parents[joint] == 0:
            model.jointPlacements[joint] = base * model.jointPlacements[joint]
    for frame in model.frames:
        if frame.parentJoint == 0 and frame.name != "universe":
            frame.placement = base * frame.placement
    for geometry_model in geometry_models:
        for geometry in geometry_model.geometryObjects:
            if geometry.parentJoint == 0:
                geometry.placement = base * geometry.placement


@dataclass(frozen=True)
class _Reach:
    """How far one arm reaches. Its shoulder (the first joint origin along the hand's chain
    that only the chain's first joint moves) lies on a circle about that joint's axis
    (`radius` from it, `height` along it, from `anchor`); from there the arm is at most
    `length` long (the distances between the joints that follow, and to the hand frame)."""

    anchor: np.ndarray
    axis: np.ndarray
    radius: float
    height: float
    length: float

    def distance(self, point: np.ndarray) -> float:
        """Distance from `point` to the nearest position of the shoulder."""
        offset = point - self.anchor
        along = float(offset @ self.axis)
        across = math.hypot(*(offset - along * self.axis)) - self.radius
        return math.hypot(across, along - self.height)


def _arm_reach(model: pin.Model, hand_frame: int) -> _Reach | None:
    """The reach of the arm that carries `hand_frame` (see `_Reach`), or None when the
    chain does not start with a revolute joint (no bound then).

    Joints whose axes the next joint's origin sits on do not move it: the shoulder is past
    them (the Nextage's JOINT0 turns its JOINT1 about the axis it sits on). The origin must
    sit on the axes of all of them: the PR2's shoulder lift and upper-arm roll share their
    origin, and the elbow, on the roll's axis, is still swung by the lift."""
    chain = _chain(model, hand_frame)
    axes = [_revolute_axis(model, joint) for joint in chain]
    if len(chain) < 2 or axes[0] is None:
        return None
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))

    def on_axes(point: np.ndarray, joints) -> bool:
        return all(
            axes[k] is not None
            and np.linalg.norm(
                np.cross(
                    point - data.oMi[chain[k]].translation, data.oMi[chain[k]].rotation @ axes[k]
                )
            )
            <= 1e-9
            for k in joints
        )

    in_anchor = model.jointPlacements[chain[1]]
    first = 1
    while first + 1 < len(chain) and on_axes(
        data.oMi[chain[first + 1]].translation, range(1, first + 1)
    ):
        in_anchor = in_anchor * model.jointPlacements[chain[first + 1]]
        first += 1
    length = sum(
        float(np.linalg.norm(model.jointPlacements[joint].translation))
        for joint in chain[first + 1 :]
    )
    length += float(np.linalg.norm(model.frames[hand_frame].placement.translation))
    anchor = model.jointPlacements[chain[0]]  # the first joint's parent is the world
    shoulder = in_anchor.translation
    along = float(shoulder @ axes[0])
    return _Reach(
        anchor=anchor.translation.copy(),
        axis=anchor.rotation @ axes[0],
        radius=math.hypot(*(shoulder - along * axes[0])),
        height=along,
        length=length,
    )


def _revolute_axis(model: pin.Model, joint: int) -> np.ndarray | None:
    """The axis of a one-dimensional revolute joint in its own frame, else None."""
    if model.joints[joint].nv != 1:
        return None
    data = model.createData()
    jacobian = pin.computeJointJacobian(model, data, pin.neutral(model), joint)
    motion = jacobian[:, model.joints[joint].idx_v]
    if np.abs(motion[:3]).max() > 1e-12:
        return None  # it moves its origin: prismatic
    return motion[3:].copy()


def _locked(robot: RobotProfile, model: pin.Model, geometry_models):
    """The model without the profile's locked joints, fixed at their values (an angle for
    a continuous joint: pinocchio's cos and sin are made from it)."""
    tangent = np.zeros(model.nv)
    ids = []
    for name, value in robot.locked.items():
        if not model.existJointName(name):
            raise robot.error("joints.locked", f"the model has no joint {name!r}")
        joint = model.getJointId(name)
        if model.joints[joint].nv != 1:
            raise robot.error("joints.locked", f"{name} has several degrees of freedom")
        tangent[model.joints[joint].idx_v] = value
        ids.append(joint)
    q = pin.integrate(model, pin.neutral(model), tangent)
    reduced, geometry = pin.buildReducedModel(model, list(geometry_models), ids, q)
    return reduced, tuple(geometry)


def _on_soles(robot: RobotProfile, model, collision, base: Placement) -> Placement:
    """`base` at the height that puts the lowest collision point of the `base.soles` links
    (the legs as locked) on the floor, z = 0 (its own z ignored: the same placement again
    gives the same height): coal's distance of each shape (a mesh's convex hull) to the
    half-space below z = 0, with the model's base at the origin."""
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    placements = pin.GeometryData(collision)
    pin.updateGeometryPlacements(model, data, collision, placements)
    below = coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0)
    lowest, found = math.inf, set()
    for index, geometry in enumerate(collision.geometryObjects):
        link = model.frames[geometry.parentFrame].name
        if link not in robot.soles:
            continue
        found.add(link)
        shape = geometry.geometry
        if hasattr(shape, "buildConvexHull"):
            shape.buildConvexHull(False, "Qt")
            shape = shape.convex
        placement = placements.oMg[index]
        where = coal.Transform3s(placement.rotation, placement.translation)
        height = coal.distance(
            shape, where, below, coal.Transform3s(), coal.DistanceRequest(), coal.DistanceResult()
        )
        lowest = min(lowest, height)
    missing = [link for link in robot.soles if link not in found]
    if missing:
        raise robot.error("base.soles", f"no collision geometry on {', '.join(missing)}")
    x, y, _ = base.xyz
    return Placement((x, y, -lowest), base.yaw)


def _collide_visuals(robot: RobotProfile, model, collision, visual) -> None:
    """Give the links of `collision.from_visual` the convex hulls of their visual meshes as
    collision geometry (as pybullet does with any mesh)."""
    for link in robot.collision_from_visual:
        meshes = [g for g in visual.geometryObjects if model.frames[g.parentFrame].name == link]
        if not meshes:
            raise robot.error("collision.from_visual", f"the model has no visual mesh on {link!r}")
        for geometry in meshes:
            if not hasattr(geometry.geometry, "buildConvexHull"):
                raise robot.error("collision.from_visual", f"{link}'s visual is not a mesh")
            geometry.geometry.buildConvexHull(True, "Qt")
            collision.addGeometryObject(
                pin.GeometryObject(
                    f"{geometry.name}_hull",
                    geometry.parentJoint,
                    geometry.parentFrame,
                    geometry.placement,
                    geometry.geometry.convex,
                )
            )


def _continuous(model: pin.Model, joint: int) -> bool:
    """Whether `joint` is a continuous (unbounded revolute) joint: cos and sin in q."""
    joint_model = model.joints[joint]
    return (joint_model.nq, joint_model.nv) == (2, 1) and joint_model.shortname().startswith(
        "JointModelRUB"
    )


def _check_joints(robot: RobotProfile, model: pin.Model):
    """Every moving joint must have one degree of freedom: revolute or prismatic, or
    continuous (see the module docstring). Free-floating bases and other joints of several
    degrees of freedom are not planned."""
    other = [
        model.names[joint]
        for joint in range(1, model.njoints)
        if model.joints[joint].nv != 1
        or (model.joints[joint].nq != 1 and not _continuous(model, joint))
    ]
    if other:
        raise robot.error(
            "joints.locked",
            f"{', '.join(other)}: joints of several degrees of freedom (a free-floating "
            "base?): the workbench plans revolute, prismatic and continuous joints; lock them",
        )


def _tangent_limits(model: pin.Model) -> tuple[np.ndarray, np.ndarray]:
    """The position limits per velocity coordinate: the URDF's for revolute and prismatic
    joints, infinite for continuous ones (their cos and sin have no limits to keep)."""
    lower, upper = np.full(model.nv, -np.inf), np.full(model.nv, np.inf)
    low, high = model.lowerPositionLimit, model.upperPositionLimit
    for joint in range(1, model.njoints):
        joint_model = model.joints[joint]
        if joint_model.nq == joint_model.nv:
            q, v, n = joint_model.idx_q, joint_model.idx_v, joint_model.nv
            lower[v : v + n], upper[v : v + n] = low[q : q + n], high[q : q + n]
    return lower, upper


def _check_srdf_links(robot: RobotProfile, model: pin.Model, srdf: Path):
    """An SRDF whose disabled pairs name links the model lacks is another robot's (or
    another version's): pinocchio would skip those pairs silently, disabling nothing."""
    try:
        root = ElementTree.parse(srdf).getroot()
    except ElementTree.ParseError as error:
        raise ModelFileError(srdf, error) from error
    known = {frame.name for frame in model.frames}
    unknown = sorted(
        {
            link
            for pair in root.iter("disable_collisions")
            for link in (pair.get("link1"), pair.get("link2"))
            if link is not None and link not in known
        }
    )
    if unknown:
        more = f" and {len(unknown) - 6} more" if len(unknown) > 6 else ""
        shown = ", ".join(unknown[:6]) + more
        raise robot.error(
            "model.srdf",
            f"{srdf} disables pairs of links the model has not: {shown} (another robot's SRDF?)",
        )


def _adjacent(model: pin.Model, joint_a: int, joint_b: int) -> bool:
    """Whether links on these joints are adjacent: one joint the other's parent (the links
    fixed to a joint, through fixed joints, move with it)."""
    return model.parents[joint_a] == joint_b or model.parents[joint_b] == joint_a


def _remove_pairs(collision: pin.GeometryModel, disabled) -> None:
    """Remove the robot's pairs of geometries (a, b) for which `disabled(a, b)`."""
    objects = collision.geometryObjects
    kept = [
        pin.CollisionPair(p.first, p.second)
        for p in collision.collisionPairs
        if not disabled(objects[p.first], objects[p.second])
    ]
    collision.removeAllCollisionPairs()
    for pair in kept:
        collision.addCollisionPair(pair)


def _remove_profile_pairs(robot: RobotProfile, model: pin.Model, collision: pin.GeometryModel):
    """Remove the pairs of links of the profile's `collision.disable`."""
    if not robot.disabled_pairs:
        return
    known = {frame.name for frame in model.frames}
    for index, pair in enumerate(robot.disabled_pairs):
        for link in pair:
            if link not in known:
                raise robot.error(f"collision.disable[{index}]", f"the model has no link {link!r}")
    disabled = {frozenset(pair) for pair in robot.disabled_pairs}

    def link(geometry) -> str:
        return model.frames[geometry.parentFrame].name

    _remove_pairs(collision, lambda a, b: frozenset((link(a), link(b))) in disabled)


def _with_profile_values(robot: RobotProfile, model: pin.Model, limits, values, where: str):
    """A copy of the per-joint `limits` with the profile's `values` (joint name -> value) in
    place; a name the model lacks is an error naming `where`."""
    limits = limits.copy()
    for name, value in values.items():
        if not model.existJointName(name):
            raise robot.error(where, f"the model has no moving joint {name!r}")
        limits[model.joints[model.getJointId(name)].idx_v] = value
    return limits


def _set_effort_limits(robot: RobotProfile, model: pin.Model):
    """Put the profile's effort limits in place of the URDF's."""
    model.effortLimit = _with_profile_values(
        robot, model, model.effortLimit, robot.effort_limits, "limits.effort"
    )


def _fill_velocity_limits(robot: RobotProfile, model: pin.Model):
    """Put the profile's velocity limits where the URDF gives none (zero)."""
    limits = _with_profile_values(
        robot, model, model.velocityLimit, robot.velocity_limits, "limits.velocity"
    )
    missing = [name for name, limit in zip(model.names[1:], limits) if not limit > 0]
    if missing:
        raise robot.error(
            "limits.velocity", f"the URDF gives no velocity limit for {', '.join(missing)}"
        )
    model.velocityLimit = limits


def _frame_id(robot: RobotProfile, model: pin.Model, name: str, field_name: str) -> int:
    if not model.existFrame(name):
        raise robot.error(field_name, f"the model has no frame {name!r}")
    return model.getFrameId(name)


def _add_hook_frame(model: pin.Model, hand: int, grasp: pin.SE3, side: str) -> int:
    """Add a frame `workbench_<side>_hook` at `grasp` in the hand frame `hand`."""
    frame = model.frames[hand]
    return model.addFrame(
        pin.Frame(
            f"workbench_{side}_hook",
            frame.parentJoint,
            hand,
            frame.placement * grasp,
            pin.FrameType.OP_FRAME,
        )
    )


def _chain(model: pin.Model, frame: int) -> list[int]:
    """The joints that move `frame`, from the root: pinocchio's `supports` of its joint,
    the universe left out."""
    return list(model.supports[model.frames[frame].parentJoint])[1:]


def _joint_groups(model: pin.Model, hand_frames) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """The joints of the torso (those of both arms' chains, and of neither), of the left
    arm alone and of the right arm alone, by name in model order."""
    chains = [set(_chain(model, frame)) for frame in hand_frames]
    left, right = chains[0] - chains[1], chains[1] - chains[0]
    members = {"torso": [], "left_arm": [], "right_arm": []}
    for joint in range(1, model.njoints):
        group = "left_arm" if joint in left else "right_arm" if joint in right else "torso"
        members[group].append(model.names[joint])
    return tuple((name, tuple(names)) for name, names in members.items() if names)


def _loaded(path: Path, load):
    """`load()`; a failure (pinocchio's and coal's parsers raise ValueError, RuntimeError,
    IndexError...) becomes a `ModelFileError` naming the file."""
    try:
        return load()
    except Exception as error:
        raise ModelFileError(path, error) from error
