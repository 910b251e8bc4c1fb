"""Scene: the robot placed at its base, collision queries, limits, reach."""

from __future__ import annotations

import math
import threading
import warnings

import coal
import numpy as np
import pinocchio as pin
import pytest

from examples.collision_query import box_gap
from workbench.grasp import solve_grasp
from workbench.scenario import Placement
from workbench.task import resting_placement


def test_robot_stands_at_its_base(scene, default_scenario):
    data = scene.model.createData()
    pin.framesForwardKinematics(scene.model, data, scene.q_rest)
    waist = data.oMf[scene.model.getFrameId("WAIST")]
    assert np.allclose(waist.translation, default_scenario.robot_base.xyz)


def test_hooks_sit_on_the_cube_faces(scene):
    cube = Placement((0.4, 0.0, 0.93), yaw=np.pi / 2)
    left, right = scene.hook_placements(cube)
    # Turned by 90 degrees, the cube's +y face (left hook) looks along -x.
    assert np.allclose(left.translation, [0.35, 0.0, 0.93])
    assert np.allclose(right.translation, [0.45, 0.0, 0.93])
    # The right hook faces the other way (turned by -3.14 about z in the cube's URDF).
    assert np.dot(left.rotation[:, 0], right.rotation[:, 0]) < -0.99


def test_zero_configuration_puts_the_hands_in_the_table(scene, default_scenario):
    q = np.zeros(scene.model.nq)
    assert scene.collides(q, default_scenario.cube_start)
    pairs = scene.collision_pairs(q, default_scenario.cube_start)
    assert ("LARM_JOINT5_Link", "table") in pairs
    assert ("RARM_JOINT5_Link", "table") in pairs


def test_rest_posture_is_free_and_within_limits(scene, default_scenario):
    assert not scene.collides(scene.q_rest, default_scenario.cube_start)
    assert scene.collision_pairs(scene.q_rest, default_scenario.cube_start) == []
    assert scene.within_limits(scene.q_rest)


def test_hands_may_hold_the_cube_but_forearms_may_not(scene, default_scenario):
    grasp = solve_grasp(scene, default_scenario.cube_start)
    assert grasp.ok and not scene.collides(grasp.q, default_scenario.cube_start)
    # The same robot, with the cube moved into its right forearm.
    data = scene.model.createData()
    pin.framesForwardKinematics(scene.model, data, grasp.q)
    forearm = data.oMf[scene.model.getFrameId("RARM_JOINT3_Link")].translation
    cube = pin.SE3(np.eye(3), forearm.copy())
    pairs = scene.collision_pairs(grasp.q, cube)
    assert any("cube" in pair and pair[0].startswith("RARM") for pair in pairs)


# A "grasp" of random.toml's random-093 start that 1,000 restarts found when the checker
# asked coal only whether two shapes meet (no penetration computed): that query calls a few
# pairs in 10,000 apart while they overlap by millimetres.
_FOREARM_IN_THE_CHEST = [
    0.13697820455656654, 0.0, 0.0, 0.672086652203384, -1.1230747728882553,
    1.328660647403358, 3.5392019449644887e-07, -0.20558735548267443, -2.445665461438516,
    1.1169666460292884, -0.8538255282663114, 0.8861506426447772, 2.6826761791409444e-08,
    -0.03232526053311888, 0.2526407212219689,
]  # fmt: skip


def test_a_forearm_millimetres_into_the_chest_collides(scene, default_scenario):
    q = np.array(_FOREARM_IN_THE_CHEST)
    cube = resting_placement(default_scenario, Placement((0.368, 0.4623, 0.93), yaw=-0.0658))
    model = scene.collision_model
    geometry = pin.GeometryData(model)
    data = scene.model.createData()
    pin.forwardKinematics(scene.model, data, scene.pin_q(q))
    pin.updateGeometryPlacements(scene.model, data, model, geometry)
    ids = [model.getGeometryId(name) for name in ("CHEST_JOINT0_Link_3", "RARM_JOINT1_Link_1")]
    (chest, chest_pose), (forearm, forearm_pose) = (
        (
            model.geometryObjects[i].geometry,
            coal.Transform3s(geometry.oMg[i].rotation, geometry.oMg[i].translation),
        )
        for i in ids
    )
    # the boxes overlap by more than 2 mm, by an exact separating-axis test
    assert box_gap(chest, chest_pose, forearm, forearm_pose) < -0.002
    assert scene.collides(q, cube)
    assert scene.collision_pairs(q, cube) == [("CHEST_JOINT0_Link", "RARM_JOINT1_Link")]


def test_cube_in_the_obstacle_collides(scene, default_scenario):
    wall = default_scenario.obstacles[0].placement
    cube = Placement((wall.xyz[0], wall.xyz[1], 0.93))
    assert ("cube", "obstacle:wall") in scene.collision_pairs(scene.q_rest, cube)


@pytest.mark.parametrize(("clearance", "collides"), [(0.0, False), (0.001, True), (0.002, True)])
def test_the_cube_keeps_its_sag_more_from_an_obstacle(scene, default_scenario, clearance, collides):
    """3 mm from the wall, the cube is closer than a clearance plus CUBE_SAG (4 mm), and
    clear of it at no clearance; every checker gets its own margins (`Scene._margins`)."""
    wall = default_scenario.obstacles[0]
    near_face = wall.placement.xyz[1] - wall.size[1] / 2
    y = near_face - default_scenario.cube.size[1] / 2 - 0.003
    cube = Placement((wall.placement.xyz[0], y, wall.placement.xyz[2]))
    assert scene.collides(scene.q_rest, cube, clearance) is collides
    assert scene.collides(scene.q_rest, cube, clearance, hands_clearance=0.003) is collides


def test_srdf_adjacent_pairs_are_not_checked(scene):
    geometry = scene.collision_model.geometryObjects
    links = {
        frozenset(
            (
                scene.model.frames[geometry[pair.first].parentFrame].name,
                scene.model.frames[geometry[pair.second].parentFrame].name,
            )
        )
        for pair in scene.collision_model.collisionPairs
    }
    assert frozenset(("LARM_JOINT0_Link", "LARM_JOINT1_Link")) not in links
    assert frozenset(("CHEST_JOINT0_Link", "LARM_JOINT4_Link")) in links


def test_fast_check_agrees_with_the_full_pass(scene, default_scenario):
    """The broad-phase check and the exact all-pairs pass give the same verdicts."""
    rng = np.random.default_rng(0)
    grasp = solve_grasp(scene, default_scenario.cube_start).q
    for _ in range(300):
        q = grasp + rng.normal(0.0, 0.3, scene.model.nq)
        cube = Placement((rng.uniform(0.2, 0.6), rng.uniform(-0.4, 0.4), 0.93), rng.uniform(-1, 1))
        assert scene.collides(q, cube) == bool(scene.collision_pairs(q, cube))


def test_margins_asked_in_any_order_each_give_their_own_verdicts(scene, default_scenario):
    """A thread's queries serve every (clearance, hands_clearance): asked in turn at random,
    each gives the verdicts of a workspace that was only ever asked for it (a new thread's)."""
    rng = np.random.default_rng(2)
    grasp = solve_grasp(scene, default_scenario.cube_start).q
    start = default_scenario.cube_start.xyz
    poses = [
        (grasp + rng.normal(0.0, 0.03, scene.model.nq), Placement(start + rng.normal(0, 0.005, 3)))
        for _ in range(150)
    ]
    margins = [(0.002, None), (0.001, 0.003), (0.0, 0.0), (0.0, None), (0.01, 0.005)]
    alone = {}

    def only(margin):
        alone[margin] = [scene.collides(q, cube, *margin) for q, cube in poses]

    for margin in margins:
        thread = threading.Thread(target=only, args=(margin,))
        thread.start()
        thread.join()
    assert len({tuple(verdicts) for verdicts in alone.values()}) == len(margins)
    asked = [(i, margins[rng.integers(len(margins))]) for i in range(len(poses)) for _ in range(2)]
    rng.shuffle(asked)
    for i, margin in asked:
        assert scene.collides(*poses[i], *margin) == alone[margin][i], (i, margin)


def test_every_pair_computes_the_penetration_from_its_own_default_guess(scene):
    geometry = scene._queries(0.002, None).geometry
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # coal's, for the cached guess
        for request in geometry.collisionRequests:
            assert request.enable_contact and request.num_max_contacts == 1
            assert not request.enable_cached_gjk_guess
            assert request.gjk_initial_guess == coal.GJKInitialGuess.DefaultGuess


def test_limits(scene):
    q = scene.q_rest.copy()
    q[scene.model.joints[scene.model.getJointId("LARM_JOINT2")].idx_q] = 3.0
    assert not scene.within_limits(q)
    assert scene.limit_violations(q) == ["LARM_JOINT2"]


def test_out_of_reach(scene):
    assert scene.out_of_reach(Placement((1.3, 0.0, 0.93))) is not None
    assert scene.out_of_reach(Placement((0.33, -0.3, 0.93))) is None


def test_the_reach_bound_counts_the_hooks_turn(scene):
    """random.toml's random-001 goal: the hooks' positions are within the arms' length, but
    the left hand, turned as its hook asks, puts its wrist out of reach (the IK stalled
    over 70 ms on it before the bound knew the wrist)."""
    cube = Placement((0.574, 0.3159, 0.926), -0.7956)
    assert "beyond the left arm's reach" in scene.out_of_reach(cube)
    for hook, reach in zip(scene.hook_placements(cube), scene._reach):
        assert reach.distance(hook.translation) < reach.length + np.linalg.norm(reach.wrist)


def test_the_reach_bound_asks_one_chest_turn_for_both_wrists(scene):
    """random.toml's random-052 goal (resting on the table): each wrist is within reach at
    some turn of the chest, but the left's turns and the right's do not meet (the IK
    stalled for 25 ms before the arm's length was its elbow's, not its links' sum)."""
    cube = Placement((0.5408, 0.3221, 0.926), -0.1739)
    message = scene.out_of_reach(cube)
    assert message.startswith("no turn of CHEST_JOINT0 brings both wrists within reach")
    for hook, reach in zip(scene.hook_placements(cube), scene._reach):
        assert reach.turns(hook.act(reach.wrist)) is not None  # each arm alone: a turn


def test_the_arms_length_is_the_farthest_its_elbow_puts_the_wrist(scene):
    """The Nextage's elbow sits 9.5 cm along its own axis from the shoulder, so the wrist is
    never as far from the shoulder as the links are long together (1.1 cm more): the bound
    is the largest distance itself, which random configurations come within 1 mm of and
    never pass. random.toml's random-161 goal is refused by it (the IK stalled 23 ms)."""
    model = scene.model
    links = sum(
        float(np.linalg.norm(model.jointPlacements[model.getJointId(f"LARM_JOINT{k}")].translation))
        for k in (2, 3, 4)
    )
    data = model.createData()
    shoulder, wrist = model.getJointId("LARM_JOINT1"), model.getJointId("LARM_JOINT4")
    rng = np.random.default_rng(0)
    farthest = 0.0
    for _ in range(2000):
        q = rng.uniform(scene.lower, scene.upper)
        pin.forwardKinematics(model, data, scene.pin_q(q))
        apart = np.linalg.norm(data.oMi[wrist].translation - data.oMi[shoulder].translation)
        farthest = max(farthest, float(apart))
    for reach in scene._reach:
        assert farthest <= reach.length + 1e-9 and reach.length - farthest < 1e-3
        assert links - reach.length > 0.01
    cube = Placement((0.444, -0.4178, 0.926), 0.2182)
    assert "beyond the right arm's reach" in scene.out_of_reach(cube)
    refused = solve_grasp(scene, cube)
    assert refused.reason == "unreachable" and refused.iterations == 0  # no IK attempt


@pytest.mark.parametrize("robot", ["scene", "two_arm_scene", "baxter_scene"])
def test_the_reach_bound_never_refuses_where_a_configuration_puts_the_hands(robot, request):
    """The bound is sound: at random configurations within the limits, each hand's wrist
    is within its arm's length of the shoulder's circle, and the first joint's turn is in
    the arc of turns that each wrist asks for (exactly so, at no slack)."""
    scene = request.getfixturevalue(robot)
    rng = np.random.default_rng(3)
    for _ in range(300):
        q = rng.uniform(np.maximum(scene.lower, -np.pi), np.minimum(scene.upper, np.pi))
        for hand, reach in zip(scene.hand_placements(q), scene._reach):
            wrist = hand.act(reach.wrist)
            assert reach.distance(wrist) <= reach.length + 1e-9
            centre, half = reach.turns(wrist)
            joint = scene.model.joints[scene.model.getJointId(reach.joint)]
            if joint.nv == 1 and reach.radius > 0:  # a revolute first joint: its turn
                turn = q[joint.idx_v]
                assert abs(math.remainder(turn - centre, 2 * math.pi)) <= half + 1e-6


@pytest.mark.filterwarnings("error::DeprecationWarning")  # coal's, were a thread to set it up
def test_threads_get_their_own_workspace(scene, default_scenario):
    rng = np.random.default_rng(1)
    configurations = [scene.q_rest + rng.normal(0, 0.4, scene.model.nq) for _ in range(200)]
    cube = default_scenario.cube_start
    expected = [scene.collides(q, cube) for q in configurations]
    answers = {}

    def work(name):
        answers[name] = [scene.collides(q, cube) for q in configurations]

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert answers[0] == expected and answers[1] == expected


def test_with_cube_shares_the_models(scene, default_scenario):
    moved = scene.with_cube(Placement((0.3, -0.2, 0.93)), default_scenario.cube_goal)
    assert moved.model is scene.model
    assert moved.scenario.cube_start.xyz == (0.3, -0.2, 0.93)
    assert scene.scenario.cube_start == default_scenario.cube_start


def test_a_scene_is_shared_by_the_scenarios_of_its_world(scene, default_scenario):
    """Same world (robot, base, table, obstacles, box): the models are shared, whatever the
    cube's placements, name or seed; another world gets a Scene of its own."""
    assert scene.for_scenario(default_scenario) is scene
    other = default_scenario.replace(
        name="elsewhere", seed=7, cube_start=default_scenario.cube_goal
    )
    shared = scene.for_scenario(other)
    assert shared.model is scene.model and shared.scenario == other
    assert scene.scenario == default_scenario
    moved = default_scenario.replace(obstacles=())
    assert moved.world_key() != default_scenario.world_key()
    rebuilt = scene.for_scenario(moved)
    assert rebuilt.model is not scene.model and rebuilt.scenario == moved


def test_missing_model_file_is_named(tmp_path, default_scenario):
    from workbench.scene import Scene

    with pytest.raises(FileNotFoundError, match="NextageaOpen.urdf"):
        Scene(default_scenario, tmp_path)


def test_hands_against_the_cube_only_when_asked(scene, default_scenario):
    cube = default_scenario.cube_start
    q = solve_grasp(scene, cube).q
    assert not scene.collides(q, cube)  # holding it: the hands overlap its faces by design
    assert scene.collides(q, cube, hands_clearance=0.003)
    pairs = scene.collision_pairs(q, cube, hands_clearance=0.003)
    assert ("LARM_JOINT5_Link", "cube") in pairs and ("RARM_JOINT5_Link", "cube") in pairs
    assert not scene.collides(scene.q_rest, cube, hands_clearance=0.003)
    # Asked next without: the pairs not checked then are not reported from the last query.
    assert scene.collision_pairs(q, cube, hands_clearance=0.003)
    assert scene.collision_pairs(q, cube) == []


def test_hand_positions_are_the_hand_placements_row_by_row(scene):
    rng = np.random.default_rng(5)
    q = rng.uniform(*scene.sampling_bounds, size=(20, scene.model.nv))
    positions = scene.hand_positions(q)
    for row, configuration in zip(positions, q):
        left, right = scene.hand_placements(configuration)
        assert np.array_equal(row, [left.translation, right.translation])
    assert scene.hand_positions(q[:0]).shape == (0, 2, 3)


def test_the_visual_meshes_are_read_on_first_use_and_shared(default_scenario, assets_dir):
    from workbench.scene import Scene

    fresh = Scene(default_scenario, assets_dir)
    assert fresh._visual.model is None  # the headless stages never read them
    moved = fresh.with_cube(default_scenario.cube_goal, default_scenario.cube_start)
    names = [g.name for g in fresh.visual_model.geometryObjects]
    assert moved.visual_model is fresh.visual_model
    assert names[-3:] == ["table", "obstacle:wall", "cube"]
    assert len(names) > len(fresh.robot.hands)
