"""The scene: the Nextage's kinematic and collision model, the table, the obstacles, the cube.

One `Scene` is built per scenario and shared read-only by every stage. Its queries
(`collides`, `collision_pairs`, `hand_placements`, ...) need mutable pinocchio `Data`;
each thread gets its own (`Scene.data()`), so a planner thread and the UI thread can
query the same scene at once.

Collision pairs checked (coal, through pinocchio's geometry model):

- robot self-collision, all link pairs except those the SRDF disables;
- every moving robot link against the table and every obstacle;
- the cube against the table and every obstacle;
- every moving robot link against the cube, except the two hands that hold it
  (the hands overlap the cube's faces a little by design).
"""

from __future__ import annotations

import copy
import math
import threading
from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from workbench.assets import ModelFileError
from workbench.scenario import CUBE_SIZE, TABLE_TOP_CENTER_Z, TABLE_TOP_SIZE, Placement, Scenario

LEFT_HAND = "LARM_EFF"
RIGHT_HAND = "RARM_EFF"
LEFT_HOOK = "LARM_HOOK"
RIGHT_HOOK = "RARM_HOOK"
HAND_LINKS = ("LARM_JOINT5_Link", "RARM_JOINT5_Link")
"""Links that hold the cube: they may touch it."""
HEAD_JOINTS = ("HEAD_JOINT0", "HEAD_JOINT1")
"""Joints that move nothing that could collide: the free motions keep them still."""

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

# A natural posture: elbows bent, hands 10 cm apart in front of the chest, 20 cm above the
# table, palms facing (the grasp of a cube at (0.35, 0, 1.05) in the lab's scene), head forward.
# The postural bias of the grasp IK pulls toward it; the simulation starts from it.
REST_POSTURE = {
    "CHEST_JOINT0": 0.0,
    "HEAD_JOINT0": 0.0,
    "HEAD_JOINT1": 0.0,
    "LARM_JOINT0": -0.39,
    "LARM_JOINT1": 0.18,
    "LARM_JOINT2": -0.79,
    "LARM_JOINT3": 0.0,
    "LARM_JOINT4": 0.61,
    "LARM_JOINT5": -1.19,
    "RARM_JOINT0": 0.39,
    "RARM_JOINT1": 0.18,
    "RARM_JOINT2": -0.79,
    "RARM_JOINT3": 0.0,
    "RARM_JOINT4": 0.61,
    "RARM_JOINT5": 1.19,
}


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
    checkers: dict[float, CollisionChecker]
    """One per clearance asked for, made on first use."""


class Scene:
    """The robot placed at its base, its collision model, the table, obstacles and cube."""

    def __init__(self, scenario: Scenario, package_dir: str | Path):
        package_dir = Path(package_dir)
        urdf = package_dir / "nextagea_description" / "urdf" / "NextageaOpen.urdf"
        srdf = package_dir / "nextagea_description" / "urdf" / "NextageAOpen.srdf"
        cube_urdf = package_dir / "cubes" / "cube_small.urdf"
        for path in (urdf, srdf, cube_urdf):
            if not path.is_file():
                raise FileNotFoundError(f"model file missing: {path}")
        self.scenario = scenario
        self.package_dir = package_dir

        model, collision, visual = _loaded(
            urdf, lambda: pin.buildModelsFromUrdf(str(urdf), package_dirs=[str(package_dir)])
        )
        _place_base(model, (collision, visual), scenario.robot_base.se3())
        collision.addAllCollisionPairs()
        _loaded(srdf, lambda: pin.removeCollisionPairs(model, collision, str(srdf)))
        self.model: pin.Model = model
        # Copies: reading the model's limit properties converts them anew on every access.
        self.lower = model.lowerPositionLimit.copy()
        self.upper = model.upperPositionLimit.copy()
        self.collision_model: pin.GeometryModel = collision
        self.visual_model: pin.GeometryModel = visual
        self.robot_geometry_count = len(collision.geometryObjects)

        self.left_hand_id = model.getFrameId(LEFT_HAND)
        self.right_hand_id = model.getFrameId(RIGHT_HAND)
        self.hook_offsets = _loaded(cube_urdf, lambda: _hook_offsets(cube_urdf))
        self.q_rest = self.configuration(REST_POSTURE)
        self.chest_index = model.joints[model.getJointId("CHEST_JOINT0")].idx_q
        self._reach = [_arm_reach(model, arm) for arm in ("LARM", "RARM")]

        self.table_id = self._add_box("table", TABLE_TOP_SIZE, _table_top(scenario.table))
        self.obstacle_ids = [
            self._add_box(f"obstacle:{o.name}", o.size, o.placement.se3())
            for o in scenario.obstacles
        ]
        self.cube_id = self._add_box("cube", (CUBE_SIZE,) * 3, pin.SE3.Identity())
        self._add_environment_pairs()
        self._local = threading.local()

    def with_cube(self, start: Placement, goal: Placement) -> Scene:
        """This scene with other cube start and goal placements: the models (and each
        thread's workspace) are shared, since the cube's placements are not built in."""
        scene = copy.copy(self)
        scene.scenario = self.scenario.replace(cube_start=start, cube_goal=goal)
        return scene

    # ------------------------------------------------------------------ building

    def _add_box(self, name: str, size, placement: pin.SE3) -> int:
        color = {"table": [0.8, 0.7, 0.55, 1.0], "cube": [0.2, 0.5, 0.9, 1.0]}.get(
            name, [0.85, 0.25, 0.2, 1.0]
        )
        ids = []
        for geometry_model in (self.collision_model, self.visual_model):
            box = pin.GeometryObject(name, 0, 0, placement, coal.Box(*size))
            box.meshColor = np.array(color)
            ids.append(geometry_model.addGeometryObject(box))
        return ids[0]

    def _add_environment_pairs(self):
        collision = self.collision_model
        hands = {
            i
            for i, g in enumerate(collision.geometryObjects[: self.robot_geometry_count])
            if self.model.frames[g.parentFrame].name in HAND_LINKS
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

    def configuration(self, joints: dict[str, float]) -> np.ndarray:
        """A configuration vector from joint names (joints not named stay at zero)."""
        q = pin.neutral(self.model)
        for name, value in joints.items():
            if not self.model.existJointName(name):
                raise KeyError(f"no joint named {name!r}")
            q[self.model.joints[self.model.getJointId(name)].idx_q] = value
        return q

    @property
    def joint_names(self) -> list[str]:
        return list(self.model.names[1:])

    def hook_placements(self, cube: pin.SE3 | Placement) -> tuple[pin.SE3, pin.SE3]:
        """World placements of the left and right hooks of the cube at `cube`."""
        cube = _se3(cube)
        return cube * self.hook_offsets[0], cube * self.hook_offsets[1]

    def hand_placements(self, q: np.ndarray) -> tuple[pin.SE3, pin.SE3]:
        """World placements of the left and right hand frames at q."""
        data = self.data().model
        pin.forwardKinematics(self.model, data, q)
        return (
            pin.updateFramePlacement(self.model, data, self.left_hand_id),
            pin.updateFramePlacement(self.model, data, self.right_hand_id),
        )

    def out_of_reach(self, cube: pin.SE3 | Placement) -> str | None:
        """Which hook no configuration can reach, or None. A quick bound, not a proof of
        reachability: a hook is out of reach when it is farther from every position its
        shoulder can take (a circle about the chest's axis) than the arm is long."""
        for hook, side, (shoulder_radius, shoulder_height, length, chest) in zip(
            self.hook_placements(cube), ("left", "right"), self._reach
        ):
            offset = hook.translation - chest
            horizontal = math.hypot(offset[0], offset[1]) - shoulder_radius
            distance = math.hypot(horizontal, offset[2] - shoulder_height)
            if distance > length:
                return f"the {side} hook is {distance - length:.2f} m beyond the {side} arm's reach"
        return None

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
        pin.forwardKinematics(self.model, model, q)
        pin.updateGeometryPlacements(self.model, model, self.collision_model, checker.geometry)
        checker.geometry.oMg[self.cube_id] = _se3(cube)
        return checker.geometry

    def _object_name(self, geometry_id: int) -> str:
        geometry = self.collision_model.geometryObjects[geometry_id]
        if geometry_id >= self.robot_geometry_count:
            return geometry.name
        return self.model.frames[geometry.parentFrame].name


def _se3(placement: pin.SE3 | Placement) -> pin.SE3:
    return placement.se3() if isinstance(placement, Placement) else placement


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


def _arm_reach(model: pin.Model, arm: str) -> tuple[float, float, float, np.ndarray]:
    """(shoulder radius about the chest axis, shoulder height above the chest joint, arm
    length from shoulder to hand, chest joint position) for the arm named LARM or RARM.

    The shoulder is joint 1 (joint 0 turns about the axis it sits on, so it does not move
    it); the length adds the distances between the joints that follow, and to the hand.
    """
    chest = model.getJointId("CHEST_JOINT0")
    shoulder = model.getJointId(f"{arm}_JOINT1")
    in_chest = (
        model.jointPlacements[model.getJointId(f"{arm}_JOINT0")] * model.jointPlacements[shoulder]
    )
    length = sum(
        float(
            np.linalg.norm(model.jointPlacements[model.getJointId(f"{arm}_JOINT{i}")].translation)
        )
        for i in range(2, 6)
    )
    length += float(
        np.linalg.norm(model.frames[model.getFrameId(f"{arm}_EFF")].placement.translation)
    )
    radius = float(np.hypot(*in_chest.translation[:2]))
    return (
        radius,
        float(in_chest.translation[2]),
        length,
        model.jointPlacements[chest].translation.copy(),
    )


def _table_top(table: Placement) -> pin.SE3:
    return table.se3() * pin.SE3(np.eye(3), np.array([0.0, 0.0, TABLE_TOP_CENTER_Z]))


def _loaded(path: Path, load):
    """`load()`; a failure (pinocchio's and coal's parsers raise ValueError, RuntimeError,
    IndexError...) becomes a `ModelFileError` naming the file."""
    try:
        return load()
    except Exception as error:
        raise ModelFileError(path, error) from error


def _hook_offsets(cube_urdf: Path) -> tuple[pin.SE3, pin.SE3]:
    """The hook frames in the cube's frame, as the cube's URDF gives them."""
    cube = pin.buildModelFromUrdf(str(cube_urdf))
    return tuple(
        cube.frames[cube.getFrameId(name)].placement.copy() for name in (LEFT_HOOK, RIGHT_HOOK)
    )
