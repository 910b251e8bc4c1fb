"""Robot profiles (workbench/robot.py): the shipped ones, every rejected field, the checks
against the model, the example-robot-data extra missing, and Baxter's scene."""

from __future__ import annotations

import importlib.metadata
import json
import shutil

import numpy as np
import pinocchio as pin
import pybullet
import pytest

from workbench import robot as robots
from workbench.cli import EXIT_USAGE, main
from workbench.files import PROJECT_DIR as PROJECT
from workbench.grasp import solve_grasp
from workbench.robot import (
    INSTALL_ROBOTS,
    ProfileError,
    RobotModelMissing,
    load_profile,
    profile_names,
)
from workbench.scenario import ScenarioError, load_scenario
from workbench.scene import Scene
from workbench.sim import SimWorld


def test_the_shipped_profiles_load():
    assert {"nextage", "baxter"} <= set(profile_names())
    for name in profile_names():
        profile = load_profile(name)
        assert profile.name == name and profile.source in robots.SOURCES
        for hand in profile.hands:
            assert np.linalg.norm(hand.approach) == pytest.approx(1.0)


def test_the_nextage_profile_is_the_labs_robot(scene):
    assert len(scene.joint_names) == 15
    assert scene.hand_frames == ("LARM_EFF", "RARM_EFF")
    assert [scene.joint_names[i] for i in scene.still_indices] == ["HEAD_JOINT0", "HEAD_JOINT1"]
    assert scene.redundant_direction[scene.joint_names.index("CHEST_JOINT0")] == 1.0
    assert np.count_nonzero(scene.redundant_direction) == 1
    groups = dict(scene.joint_groups)
    assert groups["torso"] == ("CHEST_JOINT0", "HEAD_JOINT0", "HEAD_JOINT1")
    assert groups["left_arm"] == tuple(f"LARM_JOINT{i}" for i in range(6))
    assert groups["right_arm"] == tuple(f"RARM_JOINT{i}" for i in range(6))
    assert scene.q_rest[scene.joint_names.index("LARM_JOINT5")] == -1.19
    assert np.all(scene.acceleration_limit == 2.0)


# ---------------------------------------------------------------------------- bad profiles


@pytest.fixture()
def robots_dir(tmp_path, monkeypatch):
    """A profile folder holding copies of the shipped profiles, in place of assets/robots."""
    for path in robots.ROBOTS_DIR.glob("*.toml"):
        shutil.copy(path, tmp_path / path.name)
    monkeypatch.setattr(robots, "ROBOTS_DIR", tmp_path)
    return tmp_path


def _edited(robots_dir, old: str, new: str, name: str = "nextage") -> str:
    path = robots_dir / f"{name}.toml"
    text = path.read_text()
    assert old in text, old
    path.write_text(text.replace(old, new, 1))
    return name


BAD_FIELDS = [
    ('source = "lab"', 'source = "the attic"', "model.source"),
    ('frame = "LARM_EFF"', 'frame = "LARM_EFF"\npalm = 1', "hands.left.palm"),
    ("approach = [0.0, -1.0, 0.0]", "approach = [0.0, -2.0, 0.0]", "hands.left.approach"),
    ('links = ["LARM_JOINT5_Link"]', "links = []", "hands.left.links"),
    ("acceleration = 2.0", "acceleration = -1.0", "limits.acceleration"),
    ("acceleration = 2.0", "acceleration = nan", "limits.acceleration"),
    ('still = ["HEAD_JOINT0", "HEAD_JOINT1"]', 'still = "HEAD_JOINT0"', "joints.still"),
    ("redundant = { CHEST_JOINT0 = 1.0 }", "redundant = { CHEST_JOINT0 = true }", "joints"),
    ("[hands.right]", "[hands.middle]", "hands"),
    ("[base]", "[basement]", "basement"),
    ("exact_contacts = true", 'exact_contacts = "yes"', "sim.exact_contacts"),
    ("exact_contacts = true", "exact_contact = true", "sim.exact_contact"),
]


@pytest.mark.parametrize(("old", "new", "field"), BAD_FIELDS)
def test_a_bad_field_is_named(robots_dir, old, new, field):
    name = _edited(robots_dir, old, new)
    with pytest.raises(ProfileError) as error:
        load_profile(name)
    assert error.value.field.startswith(field), error.value
    assert error.value.source.endswith("nextage.toml")


def test_a_locked_joint_cannot_also_be_still(robots_dir):
    name = _edited(robots_dir, "[joints]", "[joints]\nlocked = { HEAD_JOINT0 = 0.0 }")
    with pytest.raises(ProfileError, match="HEAD_JOINT0 is locked") as error:
        load_profile(name)
    assert error.value.field == "joints.rest"


NOT_IN_THE_MODEL = [
    ('frame = "LARM_EFF"', 'frame = "LARM_PALM"', "hands.left.frame", "LARM_PALM"),
    ('links = ["RARM_JOINT5_Link"]', 'links = ["RARM_PAW"]', "hands.right.links", "RARM_PAW"),
    ("CHEST_JOINT0 = 0.0,", "CHEST_JOINT9 = 0.0,", "joints.rest", "CHEST_JOINT9"),
    ('still = ["HEAD_JOINT0",', 'still = ["NECK",', "joints.still", "NECK"),
    ("[limits]", "[limits]\nvelocity = { ELBOW = 1.0 }", "limits.velocity", "ELBOW"),
    ("[joints]", "[joints]\nlocked = { TAIL = 0.0 }", "joints.locked", "TAIL"),
]


@pytest.mark.parametrize(("old", "new", "field", "name"), NOT_IN_THE_MODEL)
def test_names_the_model_lacks_are_named(
    robots_dir, default_scenario, assets_dir, old, new, field, name
):
    _edited(robots_dir, old, new)
    with pytest.raises(ProfileError, match=name) as error:
        Scene(default_scenario, assets_dir)
    assert error.value.field == field


PR2 = """description = "PR2, its base fixed"
[model]
source = "example-robot-data"
urdf = "pr2_description/urdf/pr2.urdf"
[base]
placement = { xyz = [0.0, 0.0, 0.0] }
[hands.left]
frame = "l_gripper_tool_frame"
links = ["l_gripper_palm_link"]
[hands.right]
frame = "r_gripper_tool_frame"
links = ["r_gripper_palm_link"]
"""


def test_continuous_joints_stay_continuous(robots_extra, robots_dir, tmp_path, assets_dir):
    """The PR2's forearm and wrist rolls are continuous (cos and sin in pinocchio's q, one
    velocity): the workbench's q has one coordinate each, their angle, unbounded, and
    `Scene.pin_q` gives pinocchio's configuration by `pin.integrate`."""
    (robots_dir / "pr2.toml").write_text(PR2)
    scenario = tmp_path / "scenarios" / "pr2.toml"
    scenario.parent.mkdir()
    text = (PROJECT / "assets" / "scenarios" / "default.toml").read_text()
    scenario.write_text(text.replace("[robot]", '[robot]\nprofile = "pr2"'))
    scene = Scene(load_scenario(scenario), assets_dir)
    rolls = ["l_forearm_roll_joint", "l_wrist_roll_joint", "r_forearm_roll_joint"]
    assert scene.continuous_joints == [*rolls, "r_wrist_roll_joint"]
    model = scene.model
    assert model.nq == model.nv + 4 and scene.q_rest.shape == (model.nv,)
    index = [scene.joint_names.index(name) for name in rolls]
    assert np.all(np.isinf(scene.lower[index])) and np.all(np.isinf(scene.upper[index]))
    q = scene.configuration({"l_forearm_roll_joint": 4.0, "l_wrist_roll_joint": -0.5})
    joint = model.joints[model.getJointId("l_forearm_roll_joint")]
    assert scene.pin_q(q)[joint.idx_q : joint.idx_q + 2] == pytest.approx(
        [np.cos(4.0), np.sin(4.0)]
    )
    assert scene.from_pin_q(scene.pin_q(q))[index[0]] == pytest.approx(4.0 - 2 * np.pi)
    # The hand follows the angle: a whole turn of the roll puts it back where it was.
    turned = q.copy()
    turned[index[0]] += 2 * np.pi
    assert scene.hand_placements(turned)[0].isApprox(scene.hand_placements(q)[0], 1e-9)


def test_an_unknown_profile_is_named_by_the_scenario(tmp_path):
    text = (PROJECT / "assets" / "scenarios" / "default.toml").read_text()
    path = tmp_path / "s.toml"
    path.write_text(text.replace("[robot]", '[robot]\nprofile = "r2d2"'))
    with pytest.raises(ScenarioError, match="r2d2.*known: .*nextage") as error:
        load_scenario(path)
    assert error.value.field == "robot.profile"


def test_the_base_defaults_to_the_profiles(tmp_path):
    text = (PROJECT / "assets" / "scenarios" / "default.toml").read_text()
    path = tmp_path / "s.toml"
    path.write_text(text.replace("base = { xyz = [0.0, 0.0, 0.85], yaw = 0.0 }", ""))
    assert load_scenario(path).robot_base == load_profile("nextage").base


# ---------------------------------------------------------------------------- the extra missing


@pytest.fixture()
def without_the_extra(monkeypatch):
    """example-robot-data as if it were not installed."""
    real = importlib.metadata.distribution

    def distribution(name):
        if name == robots.ROBOTS_EXTRA:
            raise importlib.metadata.PackageNotFoundError(name)
        return real(name)

    monkeypatch.setattr(importlib.metadata, "distribution", distribution)


def test_baxter_without_the_extra_says_how_to_install_it(
    without_the_extra, baxter_scenario, assets_dir, capsys
):
    with pytest.raises(RobotModelMissing, match=r"'baxter'.*not installed") as error:
        Scene(baxter_scenario, assets_dir)
    assert INSTALL_ROBOTS in str(error.value)
    code = main(["run", "baxter", "--no-record", "--assets", str(assets_dir), "--offline"])
    captured = capsys.readouterr()
    assert code == EXIT_USAGE and "Traceback" not in captured.err
    assert captured.err.count(INSTALL_ROBOTS) == 1 and captured.out.strip() == ""


def test_workbench_robots_lists_the_profiles_and_their_files(without_the_extra, assets_dir, capsys):
    assert main(["robots", "--assets", str(assets_dir)]) == 0
    out = capsys.readouterr().out
    assert "nextage" in out and "lab: available" in out
    assert "baxter" in out and "example-robot-data: missing" in out
    assert f"install the example-robot-data robots with: {INSTALL_ROBOTS}" in out


# ---------------------------------------------------------------------------- Baxter


def test_baxter_moves_its_arms_only(baxter_scene):
    names = baxter_scene.joint_names
    assert len(names) == 14 and not any("finger" in n or n == "head_pan" for n in names)
    groups = dict(baxter_scene.joint_groups)
    assert set(groups) == {"left_arm", "right_arm"}  # no torso: its redundancy is in the arms
    assert groups["left_arm"][0] == "left_s0" and groups["right_arm"][-1] == "right_w2"
    turned = {names[i]: v for i, v in enumerate(baxter_scene.redundant_direction) if v}
    assert turned == {"left_e0": 1.0, "right_e0": -1.0}
    assert baxter_scene.still_indices.size == 0


def test_baxter_grasps_its_box_at_both_ends(baxter_scene, baxter_scenario):
    rest = baxter_scene.q_rest
    for placement in (baxter_scenario.cube_start, baxter_scenario.cube_goal):
        assert not baxter_scene.collides(rest, placement)
        grasp = solve_grasp(baxter_scene, placement)
        assert grasp.ok, grasp.message
    # The hooks are at the centres of the faces across the box's y axis; the gripper frames
    # hold them from 3.5 mm outside (the grasp offset: where the paddles end).
    for side, (hook, held) in enumerate(
        zip(baxter_scenario.cube.hooks(), baxter_scene.hook_offsets)
    ):
        sign = 1.0 if side == 0 else -1.0
        np.testing.assert_allclose(hook.translation, [0.0, sign * 0.1, 0.0])
        np.testing.assert_allclose(held.translation, [0.0, sign * 0.1035, 0.0], atol=1e-12)


def test_baxter_mirrored_joints_give_mirrored_hands(baxter_scene):
    """The right grasp offset is the left one mirrored: mirrored joint values (s0, e0, w0,
    w2 negated) put the right gripper where the left one's mirror image is."""
    q = baxter_scene.q_rest
    left, right = baxter_scene.hand_placements(q)
    mirror = np.diag([1.0, -1.0, 1.0])
    np.testing.assert_allclose(right.translation, mirror @ left.translation, atol=1e-9)
    np.testing.assert_allclose(right.rotation, mirror @ left.rotation @ mirror, atol=1e-9)


def test_baxters_locked_joints_are_fixed_in_pybullet(baxter_scene):
    with SimWorld.for_scene(baxter_scene) as world:
        client = world._client
        kinds = {
            pybullet.getJointInfo(world.robot, i, physicsClientId=client)[1].decode(): (
                pybullet.getJointInfo(world.robot, i, physicsClientId=client)[2]
            )
            for i in range(pybullet.getNumJoints(world.robot, physicsClientId=client))
        }
        for name in baxter_scene.robot.locked:
            assert kinds[name] == pybullet.JOINT_FIXED, name
        # The fingers are where the profile locks them: the gripper frames agree.
        q = baxter_scene.q_rest
        world.reset(q)
        data = baxter_scene.model.createData()
        pin.framesForwardKinematics(baxter_scene.model, data, q)
        for frame in ("l_gripper_l_finger_tip", "r_gripper_r_finger_tip"):
            expected = data.oMf[baxter_scene.model.getFrameId(frame)].translation
            np.testing.assert_allclose(world.link_position(frame), expected, atol=1e-6)


def test_the_box_comes_from_the_scenario(baxter_scene, baxter_scenario):
    box = baxter_scenario.cube
    assert box.size == (0.2, 0.2, 0.3) and box.mass == 0.4
    with SimWorld.for_scene(baxter_scene) as world:
        info = pybullet.getDynamicsInfo(world.cube, -1, physicsClientId=world._client)
        assert info[0] == pytest.approx(box.mass)
        low, high = (
            np.array(v) for v in pybullet.getAABB(world.cube, physicsClientId=world._client)
        )
        np.testing.assert_allclose(high - low, box.size, atol=8e-3)  # a hull: AABB with margins


def test_workbench_run_baxter_delivers_the_box(baxter_scene, assets_dir, tmp_path, capsys):
    """The whole pipeline on Baxter's scenario, from the command line: a verified delivery."""
    report = tmp_path / "baxter.json"
    argv = ["run", "baxter", "--no-record", "--json", str(report), "--assets", str(assets_dir)]
    assert main([*argv, "--offline"]) == 0, capsys.readouterr().out
    stages = json.loads(report.read_text())["stages"]
    assert all(stages["grasp"][end]["verified"] for end in ("start", "goal"))
    assert all(stages[name]["verified"] for name in ("plan", "trajectory", "control"))
    assert stages["control"]["final_position_error_m"] < 0.02
    assert stages["control"]["obstacle_contacts"] == 0
