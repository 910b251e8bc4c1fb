"""The vectorised frame positions are pinocchio's forward kinematics, row for row."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from workbench import frame_positions
from workbench.frame_positions import FramePositions
from workbench.scenario import load_scenario
from workbench.scene import Scene

SCENARIOS = Path(__file__).resolve().parent.parent / "assets" / "scenarios"


def _pinocchio_positions(scene, frames, qs):
    data = scene.model.createData()
    rows = []
    for q in qs:
        pin.forwardKinematics(scene.model, data, scene.pin_q(q))
        rows.append([pin.updateFramePlacement(scene.model, data, f).translation for f in frames])
    return np.array(rows)


def _random_configurations(scene, count, seed=0):
    rng = np.random.default_rng(seed)
    low = np.maximum(scene.lower, -np.pi)  # unbounded joints (PR2's) within a turn
    high = np.minimum(scene.upper, np.pi)
    return rng.uniform(low, high, (count, scene.model.nv))


@pytest.mark.parametrize("name", ["default", "baxter", "pr2", "tiago_pro"])
def test_hands_and_hooks_agree_with_pinocchio(name, request, assets_dir):
    """The Nextage (revolute joints about x, y, z), Baxter, PR2 (unbounded joints) and Tiago
    Pro (a joint about an unaligned axis), vectorised and row by row."""
    if name != "default":
        request.getfixturevalue("robots_extra")  # example-robot-data's robots
    scene = Scene(load_scenario(SCENARIOS / f"{name}.toml"), assets_dir)
    frames = (*scene.hand_ids, *scene.hook_ids)
    positions = FramePositions(scene.model, frames, scene.pin_q)
    assert positions.vectorised
    qs = _random_configurations(scene, frame_positions.VECTORISED_FROM + 20)
    expected = _pinocchio_positions(scene, frames, qs)
    assert np.allclose(positions(qs), expected, rtol=0, atol=1e-12)  # vectorised
    assert np.allclose(positions(qs[:5]), expected[:5], rtol=0, atol=1e-12)  # row by row


def test_the_rest_posture_puts_the_hands_where_the_scene_does(scene):
    positions = FramePositions(scene.model, scene.hand_ids, scene.pin_q)
    qs = np.repeat(scene.q_rest[None], frame_positions.VECTORISED_FROM, axis=0)
    left, right = scene.hand_placements(scene.q_rest)
    assert np.allclose(positions(qs)[0], [left.translation, right.translation], atol=1e-12)


def test_other_joints_fall_back_to_pinocchio_row_by_row():
    """A model with a joint of another kind (pinocchio's sample humanoid: a free flyer,
    spherical joints) is computed by pinocchio, row by row, and says so."""
    model = pin.buildSampleModelHumanoid()
    model.lowerPositionLimit[:3], model.upperPositionLimit[:3] = -1.0, 1.0  # the free flyer's
    frames = [model.getFrameId("larm_effector_body"), model.getFrameId("rarm_effector_body")]
    positions = FramePositions(model, frames, lambda q: q)  # the model's own coordinates
    assert not positions.vectorised
    count = frame_positions.VECTORISED_FROM
    qs = np.array([pin.randomConfiguration(model) for _ in range(count)])
    data = model.createData()
    expected = []
    for q in qs:
        pin.forwardKinematics(model, data, q)
        expected.append([pin.updateFramePlacement(model, data, f).translation for f in frames])
    assert np.allclose(positions(qs), expected, rtol=0, atol=1e-12)
