"""The scene: the robot's kinematic and collision model, the table, the obstacles, the cube.

The robot is the scenario's profile (`workbench.robot`): its URDF and SRDF, with the
profile's locked joints taken out (pinocchio's reduced model), its hand frames, rest
posture, still and redundant joints and limits. The box is the scenario's (`Box`): its
hooks, and where each hand frame goes to hold one (`hook_offsets`), follow from its size
and the profile's grasp offsets. The models are built by `workbench.robot_model`.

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
from dataclasses import dataclass, field
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from workbench import palette
from workbench.frame_positions import FramePositions
from workbench.robot import RobotProfile, load_profile
from workbench.robot_model import (
    add_hook_frame,
    arm_reach,
    build_robot_model,
    build_visual_model,
    frame_id,
    hand_dofs,
    is_continuous,
    joint_groups,
    tangent_limits,
)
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
class CollisionQueries:
    """Coal's per-pair state, and its broad phase: an AABB pre-check of every pair before
    the exact test, 10x faster than testing every pair exactly (measured on a free grasp:
    21 us against 207 us for the 742 pairs), with the same verdicts, margins included (it
    inflates each AABB by its pairs' margins at every update).

    One per thread, whatever the margins: a query sets its own (`Scene._queries`) when they
    differ from the last one's, in 3-4 us. Each pair's state takes 11 kB (coal's GJK and
    EPA workspaces), 8 MB for the Nextage's 746 pairs, so a copy per set of margins cost
    1-6 ms and 2,000 fresh pages each (six sets in a run)."""

    geometry: pin.GeometryData
    broad_phase: pin.BroadPhaseManager_NaiveCollisionManager
    margins: tuple[float, float | None] | None = None
    """The (clearance, hands_clearance) whose margins the queries hold."""


@dataclass
class SceneData:
    """The mutable pinocchio and coal workspace of one thread."""

    model: pin.Data
    margins: dict[tuple[float, float | None], np.ndarray]
    """Each pair's security margin (`Scene._margins`) per (clearance, hands_clearance)
    asked for, as the (geometries, geometries) matrix that coal takes."""
    queries: CollisionQueries | None = None
    """Every pair's query set up (`Scene._requests`), made on first use."""
    hands: FramePositions | None = None
    """The hand frames' positions at many configurations (`Scene.hand_positions`), made
    on first use."""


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

        built = build_robot_model(robot, files, scenario.robot_base)
        if built.base != scenario.robot_base:  # the soles on the floor
            scenario = scenario.replace(robot_base=built.base)
            self.scenario = scenario
        model, collision = built.model, built.collision
        self.model: pin.Model = model
        self._neutral = pin.neutral(model)
        self._plain = model.nq == model.nv
        """No continuous joint: the workbench's q is pinocchio's."""
        self.lower, self.upper = tangent_limits(model)
        """The joint limits per coordinate of q, infinite for continuous joints."""
        self.acceleration_limit = np.full(model.nv, robot.acceleration_limit)
        self.collision_model: pin.GeometryModel = collision
        # The visual meshes (a quarter of a second of the Nextage's start-up) are read when
        # first asked for: the headless stages never look at them.
        self._visual = _LazyVisual(threading.Lock())
        self.robot_geometry_count = len(collision.geometryObjects)

        self.left_hand_id, self.right_hand_id = (
            frame_id(robot, model, hand.frame, f"hands.{side}.frame")
            for side, hand in zip(("left", "right"), robot.hands)
        )
        self.hook_offsets = tuple(
            hook * hand.grasp().inverse() for hook, hand in zip(scenario.cube.hooks(), robot.hands)
        )
        """Where each hand frame is, in the box's frame, when it holds its hook."""
        self.hook_ids = tuple(
            add_hook_frame(model, hand_id, hand.grasp(), side)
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
        self._reach = [arm_reach(model, hand_id) for hand_id in self.hand_ids]
        left, right = self._reach
        self._shared_turn = None if None in self._reach or left.joint != right.joint else left.joint
        """The joint both arms hang from (the Nextage's chest), whose one turn must bring
        both wrists within reach (`out_of_reach`); None when they hang from different ones."""
        self._wrists_in_box = [  # where each wrist is, in the box's frame, when held
            None if reach is None else offset.act(reach.wrist)
            for offset, reach in zip(self.hook_offsets, self._reach)
        ]
        self.hand_dofs = hand_dofs(model, self.hand_ids)
        """The q indices (one per degree of freedom) of the joints that move the left hand,
        and the right (a chest in both)."""
        self.moves_a_hand = np.zeros(model.nv, dtype=bool)
        """Per q index, whether its joint moves a hand (`hand_dofs`): what the grasp IK's
        restarts draw (a head stays where it is)."""
        self.moves_a_hand[list(frozenset.union(*self.hand_dofs))] = True
        self.joint_groups = joint_groups(model, self.hand_ids)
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
                visual = build_visual_model(self.robot, self.robot_files, self.scenario.robot_base)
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
        # Each pair's kind, for its margin (`_margins`): its geometries as (lower, higher).
        lower, higher = np.sort([[p.first, p.second] for p in collision.collisionPairs]).T
        self._pair_rows = lower, higher

        def with_one_of(ids) -> np.ndarray:
            return np.isin(lower, ids) | np.isin(higher, ids)

        cube = with_one_of([self.cube_id])
        self._environment_pair = higher >= self.robot_geometry_count
        self._hand_cube_pair = np.arange(len(lower)) >= len(pairs) + len(self_pairs)
        self._hand_cube_indices = [int(i) for i in np.flatnonzero(self._hand_cube_pair)]
        self._cube_table_pair = cube & with_one_of([self.table_id])
        self._cube_obstacle_pair = cube & with_one_of(self.obstacle_ids)

    # ------------------------------------------------------------------ data

    def data(self) -> SceneData:
        """This thread's workspace (created on first use)."""
        data = getattr(self._local, "data", None)
        if data is None:
            data = SceneData(self.model.createData(), {})
            self._local.data = data
        return data

    def _queries(self, clearance: float, hands_clearance: float | None) -> CollisionQueries:
        """This thread's collision queries, with the margins of (clearance,
        hands_clearance), and the hands-cube pairs checked only when it is given."""
        data = self.data()
        queries = data.queries
        if queries is None:
            geometry = self._requests()
            broad_phase = pin.BroadPhaseManager_NaiveCollisionManager(
                self.model, self.collision_model, geometry
            )
            queries = data.queries = CollisionQueries(geometry, broad_phase)
        key = (clearance, hands_clearance)
        if queries.margins != key:
            margins = data.margins.get(key)
            if margins is None:
                margins = np.zeros((self.collision_model.ngeoms,) * 2, order="F")
                margins[self._pair_rows] = self._margins(clearance, hands_clearance)
                data.margins[key] = margins
            geometry = queries.geometry
            geometry.setSecurityMargins(
                self.collision_model, margins, upper=True, sync_distance_upper_bound=False
            )
            for index in self._hand_cube_indices:
                if hands_clearance is None:
                    geometry.deactivateCollisionPair(index)
                else:
                    geometry.activateCollisionPair(index)
            queries.margins = key
        return queries

    def _margins(self, clearance: float, hands_clearance: float | None) -> np.ndarray:
        """Each collision pair's security margin: `clearance` between the robot or the cube
        and the table or an obstacle (and between the robot and the cube), more between the
        cube and an obstacle (`CUBE_SAG`), none between the cube and the table (it rests 5
        mm above it) nor within the robot, and `hands_clearance` (when given) between the
        hands and the cube."""
        margins = np.where(self._environment_pair, clearance, 0.0)
        if clearance > 0:
            margins[self._cube_obstacle_pair] = clearance + CUBE_SAG
        margins[self._cube_table_pair] = 0.0
        margins[self._hand_cube_pair] = 0.0 if hands_clearance is None else hands_clearance
        return margins

    def _requests(self) -> pin.GeometryData:
        geometry = pin.GeometryData(self.collision_model)
        # Each GJK from its own default guess, not the pair's last answer: with cached
        # guesses a verdict near a margin depended on the queries before it, so the
        # same case and seed planned differently after other runs in the process.
        # Pinocchio's queries turn on coal's deprecated flag for this, whose setter warns
        # (and `warnings.catch_warnings` is not thread-safe: two threads setting up their
        # queries let the warnings through), so every pair gets a query of coal's own, which
        # has it off: the same fields as pinocchio's but these two.
        request = coal.CollisionRequest()
        request.num_max_contacts = 1
        # With the penetration computed (EPA), not only GJK's yes or no: coal 3.0's boolean
        # query, without it, calls 1-11 in 10,000 poses of our boxes and cylinders apart
        # while they overlap by up to 5 mm (examples/collision_query.py), and a search that
        # tries hundreds of grasps finds them: random.toml's random-093 start "grasped"
        # with a forearm 2.5 mm into the chest. With it, none; 2-3% on a task plan.
        request.enable_contact = True
        requests = geometry.collisionRequests
        for index in range(len(requests)):
            requests[index] = request  # a copy
        return geometry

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
            self.model.names[j]
            for j in range(1, self.model.njoints)
            if is_continuous(self.model, j)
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
        qs (what `hand_placements` gives, row by row): a motion's hand paths, for checks
        and drawings, vectorised over the rows when there are many (`frame_positions`:
        the trajectory's checks ask for thousands)."""
        data = self.data()
        if data.hands is None:
            data.hands = FramePositions(self.model, self.hand_ids, self.pin_q)
        return data.hands(qs)

    def out_of_reach(
        self,
        cube: pin.SE3 | Placement,
        position_tolerance: float = 0.0,
        rotation_tolerance: float = 0.0,
    ) -> str | None:
        """Which hook no configuration can reach, or None. A quick bound, not a proof of
        reachability: a hook is out of reach when, with the hand frame on it, the arm's
        wrist is farther from every position its shoulder can take than the arm is long
        (`robot_model.Reach`). The tolerances are how far a hand may be off its hook and
        still count (`GraspTolerances`): they widen the bound."""
        cube = _se3(cube)
        arcs = []
        for wrist, side, reach in zip(self._wrists_in_box, ("left", "right"), self._reach):
            if reach is None:  # no bound for this arm: every turn
                arcs.append((0.0, math.pi))
                continue
            slack = position_tolerance + rotation_tolerance * reach.wrist_distance
            point = cube.act(wrist)
            arcs.append(reach.turns(point, slack))
            if arcs[-1] is None:
                beyond = reach.distance(point) - reach.length - slack
                return (
                    f"the {side} hook is {beyond * 1e3:.0f} mm beyond the {side} arm's reach "
                    "(its wrist, with the hand as the hook turns it)"
                )
        (left, left_half), (right, right_half) = arcs
        if self._shared_turn is not None:
            apart = abs(math.remainder(left - right, 2 * math.pi))
            if apart > left_half + right_half:
                return (
                    f"no turn of {self._shared_turn} brings both wrists within reach: the "
                    f"left asks {math.degrees(left):.0f} +- {math.degrees(left_half):.0f} deg, "
                    f"the right {math.degrees(right):.0f} +- {math.degrees(right_half):.0f} deg"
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
        return self._check(q, cube, self._queries(clearance, hands_clearance))

    def collision_pairs(
        self,
        q: np.ndarray,
        cube: pin.SE3 | Placement,
        clearance: float = CLEARANCE,
        hands_clearance: float | None = None,
    ) -> list[tuple[str, str]]:
        """Every pair that `collides` would find, as (link or object, link or object)
        names, for diagnostics."""
        geometry = self._place(q, cube, self._queries(clearance, hands_clearance))
        pin.computeCollisions(self.collision_model, geometry, False)
        names = []
        # An inactive pair keeps the result of the last query that checked it.
        active = geometry.activeCollisionPairs
        for index, result in enumerate(geometry.collisionResults):
            if active[index] and result.isCollision():
                pair = self.collision_model.collisionPairs[index]
                name = (self._object_name(pair.first), self._object_name(pair.second))
                if name not in names:
                    names.append(name)
        return names

    def _check(self, q, cube, queries: CollisionQueries) -> bool:
        self._place(q, cube, queries)
        queries.broad_phase.update(False)
        return bool(pin.computeCollisions(queries.broad_phase, True))

    def _place(self, q, cube, queries: CollisionQueries) -> pin.GeometryData:
        model = self.data().model
        pin.forwardKinematics(self.model, model, self.pin_q(q))
        pin.updateGeometryPlacements(self.model, model, self.collision_model, queries.geometry)
        queries.geometry.oMg[self.cube_id] = _se3(cube)
        return queries.geometry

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
