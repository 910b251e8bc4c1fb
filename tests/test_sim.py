"""The pybullet world agrees with the pinocchio model and puts things where the scenario says."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pybullet
import pytest

from workbench import sim as sim_module
from workbench.scenario import (
    TABLE_TOP_CENTER_Z,
    TABLE_TOP_SIZE,
    Obstacle,
    Placement,
)
from workbench.sim import SimWorld


@pytest.fixture(scope="module")
def world(scene):
    with SimWorld.for_scene(scene) as sim:
        yield sim


@pytest.fixture(scope="module", params=["nextage", "baxter"])
def robot(request, scene):
    """(scene, world) of each robot: the Nextage's, and Baxter's (fingers and head locked:
    fixed joints in pybullet's copy of its URDF, a reduced model in pinocchio)."""
    chosen = scene if request.param == "nextage" else request.getfixturevalue("baxter_scene")
    with SimWorld.for_scene(chosen) as sim:
        yield chosen, sim


def _configurations(scene, count=3, seed=0):
    """The rest posture and random configurations within the joint limits."""
    rng = np.random.default_rng(seed)
    model = scene.model
    random = [rng.uniform(model.lowerPositionLimit, model.upperPositionLimit) for _ in range(count)]
    return [scene.q_rest, *random]


def test_mass_matrix_agrees_with_pinocchio(robot):
    scene, world = robot
    data = scene.model.createData()
    for q in _configurations(scene):
        mass = pin.crba(scene.model, data, q)
        mass = np.triu(mass) + np.triu(mass, 1).T  # crba fills the upper triangle
        assert np.allclose(world.mass_matrix(q), mass, rtol=1e-8, atol=1e-9)


def test_inverse_dynamics_agree_with_pinocchio(robot):
    """Gravity torques, and the full rnea with velocities and accelerations."""
    scene, world = robot
    rng = np.random.default_rng(1)
    data = scene.model.createData()
    zero = np.zeros(scene.model.nv)
    for q in _configurations(scene):
        gravity = pin.computeGeneralizedGravity(scene.model, data, q)
        assert np.allclose(world.inverse_dynamics(q, zero, zero), gravity, atol=1e-9)
        dq, ddq = rng.normal(0, 1, scene.model.nv), rng.normal(0, 1, scene.model.nv)
        expected = pin.rnea(scene.model, data, q, dq, ddq)
        assert np.allclose(world.inverse_dynamics(q, dq, ddq), expected, atol=1e-8)


def test_frame_links_are_massless_as_in_pinocchio(world):
    client = world._client
    massless = 0
    for index, name in world.link_names.items():
        if name in ("LARM_EFF_Link", "RARM_EFF_Link"):  # no <inertial> in the URDF
            assert pybullet.getDynamicsInfo(world.robot, index, physicsClientId=client)[0] == 0.0
            massless += 1
    assert massless == 2
    cube_links = range(-1, pybullet.getNumJoints(world.cube, physicsClientId=client))
    cube_mass = sum(
        pybullet.getDynamicsInfo(world.cube, i, physicsClientId=client)[0] for i in cube_links
    )
    assert cube_mass == pytest.approx(0.14)


def test_joints_are_mapped_by_name(robot):
    """Every link frame of pybullet is where pinocchio puts the frame of the same name."""
    scene, world = robot
    q = _configurations(scene, count=1, seed=3)[1]
    world.reset(q)
    measured, rates = world.state()
    assert np.allclose(measured, q) and np.allclose(rates, 0.0)
    for name, value in zip(world.joint_names, q):
        index = world.joint_indices[world.joint_names.index(name)]
        info = pybullet.getJointInfo(world.robot, index, physicsClientId=world._client)
        assert info[1].decode() == name
        state = pybullet.getJointState(world.robot, index, physicsClientId=world._client)
        assert state[0] == pytest.approx(value)
    data = scene.model.createData()
    pin.framesForwardKinematics(scene.model, data, q)
    compared = 0
    for name in world.link_names.values():
        if scene.model.existFrame(name):
            expected = data.oMf[scene.model.getFrameId(name)].translation
            assert np.allclose(world.link_position(name), expected, atol=1e-6), name
            compared += 1
    assert compared >= len(world.joint_names)


def test_gravity_torques_hold_the_robot_still(robot):
    """Open loop: pinocchio's gravity torques keep pybullet's arms at rest (no damping,
    masses or inertias differing between the two models)."""
    scene, world = robot
    world.reset(scene.q_rest)
    data = scene.model.createData()
    for _ in range(500):
        q, _ = world.state()
        world.step(pin.computeGeneralizedGravity(scene.model, data, q))
    q, dq = world.state()
    assert np.max(np.abs(q - scene.q_rest)) < 1e-6
    assert np.max(np.abs(dq)) < 1e-5


def test_objects_are_where_the_scenario_says(default_scenario, world):
    client = world._client
    base = world.body_placement(world.robot)
    assert np.allclose(base.translation, default_scenario.robot_base.xyz)
    table = world.body_placement(world.table)
    assert np.allclose(table.homogeneous, default_scenario.table.se3().homogeneous, atol=1e-9)
    low, high = (np.array(v) for v in pybullet.getAABB(world.table, physicsClientId=client))
    assert high[2] == pytest.approx(default_scenario.table_surface_z, abs=2e-3)
    assert high[2] - low[2] == pytest.approx(TABLE_TOP_SIZE[2], abs=4e-3)
    assert default_scenario.table.xyz[2] + TABLE_TOP_CENTER_Z == pytest.approx(
        (low[2] + high[2]) / 2, abs=2e-3
    )
    for body, obstacle in zip(world.obstacles, default_scenario.obstacles, strict=True):
        assert np.allclose(world.body_placement(body).translation, obstacle.placement.xyz)
        low, high = (np.array(v) for v in pybullet.getAABB(body, physicsClientId=client))
        assert np.allclose(high - low, obstacle.size, atol=4e-3)  # yaw 0: AABB = box
    world.place_cube(default_scenario.cube_start)
    assert np.allclose(world.cube_placement().translation, default_scenario.cube_start.xyz)
    low, high = (np.array(v) for v in pybullet.getAABB(world.cube, physicsClientId=client))
    assert np.allclose(high - low, default_scenario.cube.size, atol=8e-3)  # AABB with margins


def test_cube_settles_on_the_table_top(scene, default_scenario):
    with SimWorld.for_scene(scene) as sim:
        sim.reset(scene.q_rest)
        data = scene.model.createData()
        for _ in range(300):
            q, dq = sim.state()
            sim.step(pin.rnea(scene.model, data, q, dq, np.zeros(scene.model.nv)))
        cube = sim.cube_placement()
    resting = default_scenario.table_surface_z + default_scenario.cube.size[2] / 2
    assert cube.translation[2] == pytest.approx(resting, abs=2e-3)
    assert np.allclose(cube.translation[:2], default_scenario.cube_start.xyz[:2], atol=1e-3)


def test_contacts_reported_when_the_robot_is_in_the_table(scene):
    with SimWorld.for_scene(scene) as sim:
        sim.reset(scene.q_rest)
        sim.step(np.zeros(scene.model.nv))
        assert sim.contacts().counts == (0, 0, 0)
        assert sim.contact_counts() == (0, 0, 0)
        sim.reset(np.zeros(scene.model.nq))  # the URDF's zero posture: hands in the table
        sim.step(np.zeros(scene.model.nv))
        contacts = sim.contacts()
    assert any(name.endswith("JOINT5_Link") for name in contacts.robot_table)
    assert contacts.robot_obstacle == ()
    assert contacts.counts[1] == len(contacts.robot_table)


def test_contacts_reported_when_the_robot_touches_an_obstacle(scene, default_scenario):
    left, _ = scene.hand_placements(scene.q_rest)
    probe = Obstacle("probe", (0.04, 0.04, 0.04), Placement(tuple(left.translation)))
    scenario = default_scenario.replace(obstacles=(probe,))
    with SimWorld(scenario, scene.package_dir, scene.joint_names) as sim:
        sim.reset(scene.q_rest)
        sim.step(np.zeros(scene.model.nv))
        contacts = sim.contacts()
        counts = sim.contact_counts()
    assert contacts.robot_obstacle == ("LARM_JOINT5_Link",)
    assert counts[0] == 1


def test_worlds_are_independent(scene):
    with SimWorld.for_scene(scene) as first, SimWorld.for_scene(scene) as second:
        first.reset(scene.q_rest)
        second.reset(scene.q_rest)
        for _ in range(50):
            first.step(np.zeros(scene.model.nv))  # falls under gravity
        moved, _ = first.state()
        still, _ = second.state()
    assert np.max(np.abs(moved - scene.q_rest)) > 1e-3
    assert np.allclose(still, scene.q_rest)


def test_loading_prints_nothing_on_stdout(scene, capfd):
    with SimWorld.for_scene(scene):
        pass
    assert capfd.readouterr().out == ""


def test_unknown_joint_is_an_error(scene):
    with pytest.raises(KeyError, match="NO_SUCH_JOINT"):
        SimWorld(scene.scenario, scene.package_dir, ["NO_SUCH_JOINT"])


def test_contact_groups_pair_everything_that_can_touch():
    """The broad phase's groups are symmetric, and pair the moving robot links with the
    table, the obstacles and the cube, the links fixed to the base with the cube, and the
    cube with the table and obstacles; only robot-robot and fixed-fixed pairs are left out."""
    groups = sim_module._CONTACT_GROUPS
    for name, (_, touches) in groups.items():
        for other in touches:
            assert name in groups[other][1], (name, other)
    assert set(groups["robot"][1]) == {"world", "cube"}
    assert set(groups["robot_fixed"][1]) == {"cube"}
    assert set(groups["cube"][1]) == {"robot", "robot_fixed", "world"}
    assert "world" not in groups["world"][1] and "robot" not in groups["robot"][1]


def test_a_forearm_in_the_cube_is_a_contact(scene, default_scenario):
    """Not only the hands touch the cube: any moving link does (the filters keep it)."""
    with SimWorld.for_scene(scene) as sim:
        sim.reset(scene.q_rest)
        sim.place_cube(pin.SE3(np.eye(3), sim.link_position("LARM_JOINT3_Link")))
        sim.step(np.zeros(scene.model.nv))
        assert sim.contact_counts()[2] >= 1
        assert "LARM_JOINT3_Link" in sim.contacts().cube_hands
