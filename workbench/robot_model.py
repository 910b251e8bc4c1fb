"""The robot's pinocchio models, built from its profile: the model files read, the locked
joints taken out (pinocchio's reduced model), the base placed (on its soles when the
profile says so), the collision pairs chosen (the SRDF's, or all but adjacent links', and
the profile's own), the limits filled in; and what the scene asks of the kinematic tree
(the hook frames, the joint groups, an arm's reach). `workbench.scene.Scene` is built on it.
"""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from workbench.assets import ModelFileError
from workbench.robot import RobotProfile
from workbench.scenario import Placement


@dataclass(frozen=True)
class RobotModel:
    """The robot's kinematic and collision models, placed at `base`."""

    model: pin.Model
    collision: pin.GeometryModel
    base: Placement
    """Where the robot's base is: the scenario's, or its height derived from the soles."""


def build_robot_model(robot: RobotProfile, files, base: Placement) -> RobotModel:
    """The kinematic and collision models of `robot` from its model `files`, at `base`,
    with the collision pairs to check and every joint limit in place."""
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
        base = _on_soles(robot, model, collision, base)
    _place_base(model, (collision,), base.se3())
    collision.addAllCollisionPairs()
    if files.srdf is not None:
        _check_srdf_links(robot, model, files.srdf)
        _loaded(files.srdf, lambda: pin.removeCollisionPairs(model, collision, str(files.srdf)))
    else:
        _remove_pairs(collision, lambda a, b: _adjacent(model, a.parentJoint, b.parentJoint))
    _remove_profile_pairs(robot, model, collision)
    fill_velocity_limits(robot, model)
    set_effort_limits(robot, model)
    return RobotModel(model, collision, base)


def build_visual_model(robot: RobotProfile, files, base: Placement) -> pin.GeometryModel:
    """The robot's visual meshes, placed as `build_robot_model` places its collision model."""
    model, visual = _loaded(files.urdf, lambda: _robot_models(files, pin.VISUAL))
    if robot.locked:
        model, (visual,) = _locked(robot, model, (visual,))
    _place_base(model, (visual,), base.se3())
    return visual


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
class Reach:
    """How far one arm reaches. Its shoulder (the first joint origin along the hand's chain
    that only the chain's first joint moves) lies on a circle about that joint's axis
    (`radius` from it, `height` along it, from `anchor`); from there the arm's `wrist`, a
    point fixed to the hand, is at most `length` away (the farthest the joints on the way put
    it within their limits: `_longest_reach`).

    The wrist is the origin of the first of the last joints whose origins sit on the axes
    of all the joints after them (the Nextage's wrist pitch, on its wrist roll's axis), in
    the hand frame: so the hook's orientation counts, not only its position (a hook turned
    away asks the wrist to sit farther out), and the bound refuses at once most placements
    the IK would stall on.

    Both arms of a robot often hang from one joint (the Nextage's chest): each wrist then
    asks for an arc of its turns (`turns`), and no turn serves both when the arcs miss each
    other. `zero` is the shoulder's direction from the axis at the joint's zero."""

    anchor: np.ndarray
    axis: np.ndarray
    radius: float
    height: float
    length: float
    wrist: np.ndarray
    joint: str
    zero: np.ndarray

    @functools.cached_property
    def wrist_distance(self) -> float:
        """How far the wrist is from the hand frame (a hand turned by an angle moves it by
        at most that angle times this)."""
        return math.hypot(*self.wrist)

    def distance(self, point: np.ndarray) -> float:
        """Distance from `point` to the nearest position of the shoulder."""
        along, radial = self._about_axis(point)
        return math.hypot(math.hypot(*radial) - self.radius, along - self.height)

    def turns(self, point: np.ndarray, slack: float = 0.0) -> tuple[float, float] | None:
        """The turns of the first joint that bring the shoulder within `length + slack` of
        `point`, as (centre, half width) in radians (a half width of pi: every turn), or
        None when no turn does. The shoulder at turn t is at distance d with d^2 =
        rho^2 + radius^2 + dz^2 - 2 rho radius cos(t - centre), rho and centre the point's
        distance from the axis and direction about it."""
        along, radial = self._about_axis(point)
        _, axis, zero = self._floats
        rho = math.hypot(*radial)
        excess = rho**2 + self.radius**2 + (along - self.height) ** 2 - (self.length + slack) ** 2
        if rho * self.radius < 1e-12:  # the distance does not depend on the turn
            return (0.0, math.pi) if excess <= 0 else None
        cosine = excess / (2 * rho * self.radius)
        if cosine > 1:
            return None
        if cosine <= -1:
            return (0.0, math.pi)
        cross = [
            zero[1] * radial[2] - zero[2] * radial[1],
            zero[2] * radial[0] - zero[0] * radial[2],
            zero[0] * radial[1] - zero[1] * radial[0],
        ]
        centre = math.atan2(
            sum(c * a for c, a in zip(cross, axis)), sum(z * r for z, r in zip(zero, radial))
        )
        return centre, math.acos(cosine)

    @functools.cached_property
    def _floats(self) -> tuple[list[float], list[float], list[float]]:
        """`anchor`, `axis` and `zero` as floats, once: the bound is asked before every cold
        grasp solve and after every warm one that misses (thousands in a hard carry)."""
        return self.anchor.tolist(), self.axis.tolist(), self.zero.tolist()

    def _about_axis(self, point: np.ndarray) -> tuple[float, list[float]]:
        """`point` from `anchor`: along the axis, and the part across it."""
        anchor, axis, _ = self._floats
        offset = [p - a for p, a in zip(point.tolist(), anchor)]
        along = sum(o * a for o, a in zip(offset, axis))
        return along, [o - along * a for o, a in zip(offset, axis)]


def arm_reach(model: pin.Model, hand_frame: int) -> Reach | None:
    """The reach of the arm that carries `hand_frame` (see `Reach`); for a chain that starts
    with a prismatic joint, a sphere about its origin (`_sphere_reach`).

    Joints whose axes the next joint's origin sits on do not move it: the shoulder is past
    them (the Nextage's JOINT0 turns its JOINT1 about the axis it sits on). The origin must
    sit on the axes of all of them: the PR2's shoulder lift and upper-arm roll share their
    origin, and the elbow, on the roll's axis, is still swung by the lift."""
    chain = _chain(model, hand_frame)
    axes = [_revolute_axis(model, joint) for joint in chain]
    if len(chain) < 2:
        return None
    if axes[0] is None:  # a lift (prismatic) first, as a torso's: a sphere about its origin
        return _sphere_reach(model, hand_frame, chain, axes)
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
    last = wrist = len(chain) - 1
    while wrist - 1 > first and on_axes(
        data.oMi[chain[wrist - 1]].translation, range(wrist, last + 1)
    ):
        wrist -= 1
    length = _longest_reach(model, chain, axes, first, wrist)
    pin.updateFramePlacement(model, data, hand_frame)
    in_hand = data.oMf[hand_frame].actInv(data.oMi[chain[wrist]].translation)
    anchor = model.jointPlacements[chain[0]]  # the first joint's parent is the world
    shoulder = in_anchor.translation
    along = float(shoulder @ axes[0])
    radial = shoulder - along * axes[0]
    radius = math.hypot(*radial)
    return Reach(
        anchor=anchor.translation.copy(),
        axis=anchor.rotation @ axes[0],
        radius=radius,
        height=along,
        length=length,
        wrist=np.array(in_hand),
        joint=model.names[chain[0]],
        zero=anchor.rotation @ radial / radius if radius > 0 else np.zeros(3),
    )


def _longest_reach(model: pin.Model, chain, axes, first: int, wrist: int) -> float:
    """The largest distance from the shoulder (chain[first]'s origin) to the wrist
    (chain[wrist]'s) that the joints between them give within their limits: exactly, when
    one of them changes it (the Nextage's elbow: its 9.5 cm offset along its own axis keeps
    the arm 1.1 cm short of the sum of its links, which is what the IK stalled on at
    random.toml's random-052 and random-161 goals); else the sum of the distances between
    the joint origins on the way. A joint changes nothing when the shoulder lies on its axis
    (the joints before it do too) or the wrist does (the joints after it do too)."""
    placements = [model.jointPlacements[joint] for joint in chain]
    links = sum(float(np.linalg.norm(m.translation)) for m in placements[first + 1 : wrist + 1])

    def on_axis(point: np.ndarray, k: int) -> bool:
        return axes[k] is not None and np.linalg.norm(np.cross(point, axes[k])) <= 1e-9

    low, high = first + 1, wrist - 1  # the joints that may change the distance
    while low <= high and on_axis(
        _through(placements[first + 1 : low + 1]).inverse().translation, low
    ):
        low += 1
    while high >= low and on_axis(_through(placements[high + 1 : wrist + 1]).translation, high):
        high -= 1
    if low < high:  # several: the bound of the links' lengths
        return links
    shoulder = _through(placements[first + 1 : low + 1]).inverse().translation  # in low's frame
    wrist_point = _through(placements[low + 1 : wrist + 1]).translation
    if low > high:  # none: a constant distance
        return min(links, float(np.linalg.norm(wrist_point - shoulder)))
    # The wrist turns about the axis u of joint `low`: |R(t) w - s|^2 = |w|^2 + |s|^2
    # - 2 (s.w_par + cos t s.w_perp + sin t s.(u x w_perp)), largest where the bracket is least.
    u = axes[low]
    parallel = (wrist_point @ u) * u
    perpendicular = wrist_point - parallel
    b, c = float(shoulder @ perpendicular), float(shoulder @ np.cross(u, perpendicular))
    joint = model.joints[chain[low]]
    lower = float(model.lowerPositionLimit[joint.idx_q])
    upper = float(model.upperPositionLimit[joint.idx_q])
    least = -math.hypot(b, c)  # a joint that turns all the way round reaches it
    if joint.nq == 1 and upper - lower < 2 * math.pi:
        turns = [lower, upper]
        best = math.atan2(c, b) + math.pi  # where b cos t + c sin t = least
        best += 2 * math.pi * math.ceil((lower - best) / (2 * math.pi))
        if best <= upper:
            turns.append(best)
        least = min(b * math.cos(t) + c * math.sin(t) for t in turns)
    squared = wrist_point @ wrist_point + shoulder @ shoulder - 2 * (shoulder @ parallel + least)
    return min(links, math.sqrt(max(0.0, float(squared))))


def _through(placements) -> pin.SE3:
    """The product of joint placements (each joint at its zero), the identity for none."""
    total = pin.SE3.Identity()
    for placement in placements:
        total = total * placement
    return total


def _sphere_reach(model: pin.Model, hand_frame: int, chain, axes) -> Reach | None:
    """A looser bound for chains that do not start with a revolute joint: the hand is no
    farther from the first joint's origin than the links between them are long, plus the
    travel of each prismatic joint on the way. None when a joint is neither revolute nor
    prismatic, or a prismatic one is unbounded."""
    length = float(np.linalg.norm(model.frames[hand_frame].placement.translation))
    for joint, axis in zip(chain, axes):
        if joint != chain[0]:
            length += float(np.linalg.norm(model.jointPlacements[joint].translation))
        if axis is not None:
            continue
        if model.joints[joint].nv != 1:
            return None
        i = model.joints[joint].idx_q
        travel = max(abs(model.lowerPositionLimit[i]), abs(model.upperPositionLimit[i]))
        if not math.isfinite(travel):
            return None
        length += travel
    anchor = model.jointPlacements[chain[0]]
    return Reach(
        anchor=anchor.translation.copy(),
        axis=np.array([0.0, 0.0, 1.0]),
        radius=0.0,
        height=0.0,
        length=length,
        wrist=np.zeros(3),
        joint=model.names[chain[0]],
        zero=np.zeros(3),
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


def is_continuous(model: pin.Model, joint: int) -> bool:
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
        or (model.joints[joint].nq != 1 and not is_continuous(model, joint))
    ]
    if other:
        raise robot.error(
            "joints.locked",
            f"{', '.join(other)}: joints of several degrees of freedom (a free-floating "
            "base?): the workbench plans revolute, prismatic and continuous joints; lock them",
        )


def tangent_limits(model: pin.Model) -> tuple[np.ndarray, np.ndarray]:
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


def set_effort_limits(robot: RobotProfile, model: pin.Model):
    """Put the profile's effort limits in place of the URDF's."""
    model.effortLimit = _with_profile_values(
        robot, model, model.effortLimit, robot.effort_limits, "limits.effort"
    )


def fill_velocity_limits(robot: RobotProfile, model: pin.Model):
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


def frame_id(robot: RobotProfile, model: pin.Model, name: str, field_name: str) -> int:
    if not model.existFrame(name):
        raise robot.error(field_name, f"the model has no frame {name!r}")
    return model.getFrameId(name)


def add_hook_frame(model: pin.Model, hand: int, grasp: pin.SE3, side: str) -> int:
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


def hand_dofs(model: pin.Model, hand_frames) -> tuple[frozenset[int], ...]:
    """For each hand frame, the v indices of the joints that move it (a chest in each)."""
    return tuple(
        frozenset(model.joints[joint].idx_v for joint in _chain(model, frame))
        for frame in hand_frames
    )


def joint_groups(model: pin.Model, hand_frames) -> tuple[tuple[str, tuple[str, ...]], ...]:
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
