"""The dual-arm robots of example-robot-data beyond Baxter (PR2, Tiago Pro, G1, Talos): continuous
joints kept continuous, collision pairs without an SRDF, profiles of the user's (by path,
from a plain model folder), visual meshes made to collide, a broken profile in the listing,
and the page's title following the robot."""

from __future__ import annotations

import json
import math
import shutil
import xml.etree.ElementTree as ElementTree
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from workbench import robot as robots
from workbench.cli import main
from workbench.files import PROJECT_DIR as PROJECT
from workbench.grasp import solve_grasp, verify_grasp
from workbench.robot import ProfileError, profile_status
from workbench.scenario import load_scenario
from workbench.scene import Scene
from workbench.sim import SimWorld

SCENARIOS = PROJECT / "assets" / "scenarios"


@pytest.fixture(scope="module")
def pr2_scene(robots_extra, assets_dir) -> Scene:
    return Scene(load_scenario(SCENARIOS / "pr2.toml"), assets_dir)


@pytest.fixture(scope="module")
def tiago_scene(robots_extra, assets_dir) -> Scene:
    return Scene(load_scenario(SCENARIOS / "tiago_pro.toml"), assets_dir)


ROLLS = ["l_forearm_roll_joint", "l_wrist_roll_joint", "r_forearm_roll_joint", "r_wrist_roll_joint"]


def test_pr2_keeps_its_rolls_continuous(pr2_scene):
    assert pr2_scene.continuous_joints == ROLLS
    model = pr2_scene.model
    assert (model.nq, model.nv) == (18, 14) and len(pr2_scene.joint_names) == 14
    index = [pr2_scene.joint_names.index(name) for name in ROLLS]
    assert np.all(np.isinf(pr2_scene.lower[index]))
    low, high = pr2_scene.sampling_bounds
    np.testing.assert_allclose(high[index] - low[index], 2 * math.pi)


def test_pr2_grasp_ik_turns_a_continuous_joint_past_half_a_turn(pr2_scene):
    """From a posture with a roll turned by a whole turn plus, the IK's steps add to the
    angle (pinocchio's integrate on the circle), and the grasp is the same up to the turn."""
    scenario = pr2_scene.scenario
    grasp = solve_grasp(pr2_scene, scenario.cube_start)
    assert grasp.ok
    roll = pr2_scene.joint_names.index("l_forearm_roll_joint")
    start = grasp.q.copy()
    start[roll] += 2 * math.pi
    turned = solve_grasp(pr2_scene, scenario.cube_start, start)
    assert turned.ok and turned.q[roll] > math.pi
    assert verify_grasp(pr2_scene, turned.q, scenario.cube_start).ok
    assert turned.q[roll] - 2 * math.pi == pytest.approx(grasp.q[roll], abs=1e-3)


def test_pybullet_reads_a_continuous_joint_as_its_angle(pr2_scene):
    q = pr2_scene.q_rest.copy()
    q[pr2_scene.joint_names.index("r_wrist_roll_joint")] = 4.0
    q[pr2_scene.joint_names.index("l_forearm_roll_joint")] = -3.5
    with SimWorld.for_scene(pr2_scene) as world:
        world.reset(q)
        measured, _ = world.state()
        np.testing.assert_allclose(measured, q, atol=1e-12)
        data = pr2_scene.model.createData()
        pin.framesForwardKinematics(pr2_scene.model, data, pr2_scene.pin_q(q))
        for frame in ("l_gripper_tool_frame", "r_gripper_tool_frame"):
            expected = data.oMf[pr2_scene.model.getFrameId(frame)].translation
            np.testing.assert_allclose(world.link_position(frame), expected, atol=1e-6)


def test_workbench_run_pr2_delivers_with_continuous_rolls(pr2_scene, assets_dir, tmp_path, capsys):
    """The whole pipeline on PR2 (IK, planner, trajectory, simulator) with the forearm and
    wrist rolls continuous: a verified delivery."""
    report = tmp_path / "pr2.json"
    argv = ["run", "pr2", "--no-record", "--json", str(report), "--assets", str(assets_dir)]
    assert main([*argv, "--offline"]) == 0, capsys.readouterr().out
    stages = json.loads(report.read_text())["stages"]
    assert all(stages[name]["verified"] for name in ("plan", "trajectory", "control"))
    assert stages["control"]["final_position_error_m"] < 0.02


def test_adjacent_links_are_not_checked_without_an_srdf(tiago_scene):
    """Tiago Pro ships no SRDF: links on a joint and on its parent joint touch where they
    join, so their pairs are left out; the rest posture is then free."""
    model, collision = tiago_scene.model, tiago_scene.collision_model
    objects = collision.geometryObjects
    for pair in collision.collisionPairs:
        a, b = objects[pair.first].parentJoint, objects[pair.second].parentJoint
        if pair.first < tiago_scene.robot_geometry_count > pair.second:
            assert model.parents[a] != b and model.parents[b] != a
    far = pin.SE3(np.eye(3), np.array([5.0, 5.0, 5.0]))
    assert tiago_scene.collision_pairs(tiago_scene.q_rest, far, clearance=0.0) == []


def _user_profile(tmp_path, robots_extra, extra: str = "", srdf: str | None = None):
    """A Tiago Pro profile of the user's, its model from a plain folder (the package's
    robots folder, by its absolute path), beside a scenario that names it by a relative
    path."""
    text = (PROJECT / "assets" / "robots" / "tiago_pro.toml").read_text()
    folder = robots_extra / "example-robot-data" / "robots"
    text = text.replace('source = "example-robot-data"', f'source = "{folder}"')
    if srdf is not None:
        text = text.replace('urdf = "', f'srdf = "{srdf}"\nurdf = "', 1)
    (tmp_path / "mine").mkdir(parents=True)
    (tmp_path / "mine" / "robot.toml").write_text(text + extra)
    scenario = (SCENARIOS / "tiago_pro.toml").read_text()
    path = tmp_path / "scenario.toml"
    path.write_text(scenario.replace('profile = "tiago_pro"', 'profile = "mine/robot.toml"'))
    return path


def test_a_profile_by_path_with_its_model_in_a_folder(robots_extra, tmp_path, assets_dir):
    scenario = load_scenario(_user_profile(tmp_path, robots_extra))
    assert scenario.robot == str(tmp_path / "mine" / "robot.toml")
    scene = Scene(scenario, assets_dir)
    assert scene.robot.name == "robot" and scene.robot.folder is not None
    assert solve_grasp(scene, scenario.cube_start).ok
    with SimWorld.for_scene(scene) as world:  # the locked joints' copy finds the meshes
        assert len(world.joint_indices) == 14


def test_a_profile_disables_pairs_by_link_name(robots_extra, tmp_path, assets_dir):
    pair = ("arm_left_1_link", "arm_left_3_link")
    extra = f'\n[collision]\ndisable = [["{pair[0]}", "{pair[1]}"]]\n'
    scene = Scene(load_scenario(_user_profile(tmp_path, robots_extra, extra)), assets_dir)
    objects = scene.collision_model.geometryObjects
    names = {
        frozenset(scene.model.frames[objects[i].parentFrame].name for i in (p.first, p.second))
        for p in scene.collision_model.collisionPairs
    }
    assert frozenset(pair) not in names
    bad = '\n[collision]\ndisable = [["arm_left_1_link", "tail_link"]]\n'
    with pytest.raises(ProfileError, match="tail_link") as error:
        Scene(load_scenario(_user_profile(tmp_path / "b", robots_extra, bad)), assets_dir)
    assert error.value.field == "collision.disable[0]"


def test_an_srdf_naming_links_the_model_lacks_is_an_error(robots_extra, tmp_path, assets_dir):
    srdf = tmp_path / "other.srdf"
    srdf.write_text(
        '<robot name="other"><disable_collisions link1="arm_left_1_link" '
        'link2="l_hip_link" reason="Adjacent"/></robot>'
    )
    path = _user_profile(tmp_path, robots_extra, srdf=str(srdf))
    with pytest.raises(ProfileError, match="l_hip_link") as error:
        Scene(load_scenario(path), assets_dir)
    assert error.value.field == "model.srdf"


def test_the_listing_names_a_broken_profile(tmp_path, monkeypatch, capsys):
    for path in robots.ROBOTS_DIR.glob("*.toml"):
        shutil.copy(path, tmp_path / path.name)
    (tmp_path / "broken.toml").write_text('[model]\nsource = "lab"\n')
    monkeypatch.setattr(robots, "ROBOTS_DIR", tmp_path)
    status = profile_status("broken", None)
    assert not status.available and "is missing" in status.detail
    assert main(["robots"]) == 0
    out = capsys.readouterr().out
    assert "broken" in out and "nextage" in out


def test_visual_meshes_made_to_collide_in_the_scene_and_the_simulator(robots_extra, assets_dir):
    """G1's rubber hands have a visual mesh only: `collision.from_visual` gives them its
    convex hull in the scene, and a collision element in the simulator's URDF; its base
    stands on its soles (`base.soles`)."""
    from workbench.sim import _robot_urdf

    scene = Scene(load_scenario(SCENARIOS / "g1.toml"), assets_dir)
    names = {g.name for g in scene.collision_model.geometryObjects}
    assert {"left_rubber_hand_0_hull", "right_rubber_hand_0_hull"} <= names
    with _robot_urdf(scene.robot, scene.robot_files) as urdf:
        links = {link.get("name"): link for link in ElementTree.parse(urdf).getroot().iter("link")}
        assert links["left_rubber_hand"].find("collision/geometry/mesh") is not None
    # The pelvis's height derived from the locked legs: the soles' lowest points on the
    # floor, 0.792 m up (a hand-worked 0.793 before); the scene's own scenario again
    # gives the same scene (the placement's z is not the base's).
    assert scene.scenario.robot_base.xyz[2] == pytest.approx(0.7919, abs=1e-4)
    again = Scene(scene.scenario, assets_dir)
    assert again.scenario.robot_base == scene.scenario.robot_base
    # The squeeze's frames are the hooks: their midpoint is the box's centre while held.
    grasp = solve_grasp(scene, scene.scenario.cube_start)
    assert grasp.ok
    left, right = scene.hook_positions(grasp.q)
    np.testing.assert_allclose((left + right) / 2, scene.scenario.cube_start.xyz, atol=2e-3)


def test_the_page_title_follows_the_loaded_robot(pr2_scene, tiago_scene):
    from panels.app import _Title, workbench_label

    labels = []
    server = SimpleNamespace(gui=SimpleNamespace(set_panel_label=labels.append))
    title = _Title(server, workbench_label(pr2_scene))
    for scene in (pr2_scene, tiago_scene, tiago_scene):
        title.render(SimpleNamespace(scene=scene))
    assert workbench_label(pr2_scene) == "PR2 Workbench"
    assert labels == ["Tiago Pro Workbench"]


def test_the_view_frames_a_robot_with_continuous_joints(pr2_scene):
    """The camera's framing runs the kinematics at the rest posture in pinocchio's
    coordinates: PR2's 14 angles are 18 coordinates there (it raised at every Load of PR2)."""
    from panels.camera import framed_points, framing

    points = framed_points(pr2_scene, pr2_scene.scenario)
    view = framing(pr2_scene, pr2_scene.scenario)
    assert np.isfinite(points).all() and np.isfinite(view.position).all()
    assert points[:, 2].max() > 1.2  # the shoulders, 20 cm of torso lift above the table


@pytest.mark.parametrize("name", ["tiago_pro", "pr2", "talos", "g1"])
def test_the_rest_posture_clears_every_box_of_the_case_file(name, robots_extra, assets_dir):
    """The robot starts and ends at rest with the box resting at either end: a rest that
    touches a resting box refuses the case before planning (Tiago Pro's old rest, its
    forearms low over the table, touched 5 of its case file's 20 placements)."""
    from workbench.cases import load_cases
    from workbench.task.plan import TaskOptions, resting_placement

    scene = Scene(load_scenario(SCENARIOS / f"{name}.toml"), assets_dir)
    options = TaskOptions()
    touching = [
        (case.name, end)
        for case in load_cases(PROJECT / "assets" / "cases" / f"{name}.toml").cases
        for end, placement in (("start", case.start), ("goal", case.goal))
        if scene.collides(
            scene.q_rest,
            resting_placement(scene.scenario, placement),
            options.clearance,
            options.hands_clearance,
        )
    ]
    assert touching == []
