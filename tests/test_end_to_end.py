"""The whole pipeline on the lab's scenario, from the command line: the cube is delivered,
and the run's recording reads back with every simulated step of every joint."""

from __future__ import annotations

import json
from collections import defaultdict

import pytest
from rerun.chunk import RrdReader

from workbench.cli import main
from workbench.record import entities as e


@pytest.fixture(scope="module")
def run(assets_dir, tmp_path_factory):
    folder = tmp_path_factory.mktemp("run")
    report = folder / "report.json"
    code = main(
        [
            "run",
            "--seed",
            "1",
            "--json",
            str(report),
            "--recordings-dir",
            str(folder / "rec"),
            "--assets",
            str(assets_dir),
            "--offline",
        ]
    )
    return code, json.loads(report.read_text()), folder / "rec"


def test_the_cube_is_delivered(run):
    code, report, _ = run
    assert code == 0 and report["ok"], report
    control = report["stages"]["control"]
    assert control["verified"]
    assert control["final_position_error_m"] < 0.02
    assert control["lifted_m"] > 0.01
    assert control["obstacle_contacts"] == 0
    for stage in ("grasp", "plan", "trajectory", "control"):
        assert stage in report["stages"]


def test_the_recording_holds_every_step_of_every_joint(run):
    _, report, folder = run
    recordings = sorted(folder.glob("*.rrd"))
    assert len(recordings) == 1 and recordings[0].name.startswith("default-")
    assert not list(folder.glob("*.part"))
    sidecar = json.loads(recordings[0].with_suffix(".json").read_text())
    assert sidecar["seed"] == 1 and sidecar["complete"]

    rows = defaultdict(int)
    entities, timelines = set(), set()
    for chunk in RrdReader(recordings[0]).stream().to_chunks():
        batch = chunk.to_record_batch()
        timelines.update(name for name in batch.schema.names if ":" not in name)
        entities.add(chunk.entity_path.lstrip("/"))
        if not chunk.is_static:  # the static rows are styles (names, colours)
            rows[chunk.entity_path.lstrip("/")] += batch.num_rows
    steps = round(report["stages"]["control"]["duration_s"] / 1e-3)
    for group, quantity in (("left_arm", "q"), ("right_arm", "tau"), ("torso", "q_ref")):
        entity = e.joints(e.SIM_JOINTS, group, quantity)
        assert rows[entity] == steps, entity
    assert {"sim_time", "plan_iteration"} <= timelines
    assert any(name.startswith(f"{e.TREES}/") for name in entities)
    assert any(name.startswith(f"{e.ROBOT}/") for name in entities)
    assert {e.CUBE, e.obstacle("wall"), e.TABLE} <= entities
