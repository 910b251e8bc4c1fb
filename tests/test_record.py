"""The recorder: feed it a synthetic run, read the .rrd back, check entities, timelines, rows.

The run is made of the stages' real result types (grasp, plan, trajectory, control) with
known, synthetic contents, so that every logged value can be checked.
"""

from __future__ import annotations

import json
import os
import socket
import time
from collections import defaultdict
from dataclasses import dataclass
from datetime import datetime, timezone

import numpy as np
import pinocchio as pin
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from workbench.control import ControlMetrics, ControlResult
from workbench.curves import Bezier, PiecewiseBezier
from workbench.events import (
    PathFound,
    PathImproved,
    SimSteps,
    StageFinished,
    StageStarted,
    TreeExtended,
)
from workbench.grasp import solve_grasp
from workbench.path import GraspPath
from workbench.planner import PlanResult, PlanStats, Tree
from workbench.record import Recorder, RecorderOptions
from workbench.record import entities as e
from workbench.recordings import format_recordings, list_recordings, recording_name
from workbench.robot_visuals import load_robot_visuals
from workbench.stages import GraspStageResult
from workbench.task import PHASES, Phase, TaskPlan
from workbench.trajectory import CubeMotion, Trajectory, TrajectoryResult

STARTED = datetime(2026, 1, 31, 12, 0, 0, tzinfo=timezone.utc)
STEPS = 2000
DT = 1e-3
BATCH = 250
TREE_NODES = 30
CARRY_S = 0.8
LEFT_CHAIN = ["world/robot/CHEST_JOINT0_Link"]
for _joint in range(6):
    LEFT_CHAIN.append(f"{LEFT_CHAIN[-1]}/LARM_JOINT{_joint}_Link")
"""The left arm's link entities, chest to hand: they nest as the kinematic tree."""


# ---------------------------------------------------------------------------- a synthetic run


def xyzquat(placement: pin.SE3) -> np.ndarray:
    return np.asarray(pin.SE3ToXYZQUAT(placement))


def sim_steps(scene, count=STEPS) -> SimSteps:
    """A known run: q = q_rest + 0.1 sin(t + joint), q_ref = q + 0.01, phases in sevenths."""
    t = np.arange(count) * DT
    nq = scene.model.nq
    offsets = np.arange(nq)
    q = scene.q_rest + 0.1 * np.sin(t[:, None] + offsets)
    start = xyzquat(scene.scenario.cube_start.se3())
    goal = xyzquat(scene.scenario.cube_goal.se3())
    s = (t / t[-1])[:, None]
    cube = start + s * (goal - start)
    return SimSteps(
        t=t,
        phase=len(PHASES) * np.arange(count) // count,
        q=q,
        dq=0.1 * np.cos(t[:, None] + offsets),
        tau=np.tile(offsets.astype(float), (count, 1)),
        q_ref=q + 0.01,
        dq_ref=np.zeros((count, nq)),
        cube=cube,
        cube_ref=cube,
        hand_errors=np.tile([1e-3, 2e-3, 3e-3, 4e-3], (count, 1)),
        force=np.full(count, 20.0),
        contacts=np.tile([0, 0, 2], (count, 1)),
    )


@dataclass(frozen=True)
class Run:
    """The events of a whole run, in the order the pipeline emits them."""

    events: tuple
    steps: SimSteps
    path: GraspPath
    """The carry's."""
    plan: TaskPlan


@pytest.fixture(scope="module")
def grasps(scene):
    scenario = scene.scenario
    start = solve_grasp(scene, scenario.cube_start)
    goal = solve_grasp(scene, scenario.cube_goal, start.q)
    assert start.ok and goal.ok
    return start, goal


@pytest.fixture(scope="module")
def visuals(scene):
    return load_robot_visuals(scene)


def planner_trees(start_q, roots, rng) -> tuple[Tree, ...]:
    """Two random trees of TREE_NODES nodes around the given root positions."""
    trees = []
    for root in roots:
        positions = root + rng.normal(0, 0.05, (TREE_NODES, 3))
        parents = np.array([-1] + [int(rng.integers(0, i)) for i in range(1, TREE_NODES)])
        q = np.tile(start_q, (TREE_NODES, 1))
        trees.append(Tree(positions, np.zeros(TREE_NODES), parents, q))
    return tuple(trees)


@pytest.fixture(scope="module")
def run(scene, grasps) -> Run:
    start, goal = grasps
    scenario = scene.scenario
    placements = [
        pin.SE3.Interpolate(scenario.cube_start.se3(), scenario.cube_goal.se3(), s)
        for s in np.linspace(0, 1, 11)
    ]
    path = GraspPath(tuple(placements), np.linspace(start.q, goal.q, 11))
    grasp = GraspStageResult(True, "ok", "verified", start, goal, 0.01)
    events = [StageStarted("grasp"), StageFinished("grasp", grasp), StageStarted("plan")]
    roots = (placements[0].translation, placements[-1].translation)
    trees = planner_trees(start.q, roots, np.random.default_rng(0))
    for node in range(TREE_NODES):
        for index, tree in enumerate(trees):
            placement = pin.SE3(np.eye(3), tree.positions[node])
            parent = int(tree.parents[node])
            events.append(TreeExtended(index, parent, node, placement, start.q, iteration=node))
    events.append(PathFound(path, iteration=TREE_NODES - 1, seconds=0.1))
    events.append(PathImproved(path, seconds=0.2))
    stats = PlanStats(iterations=TREE_NODES, nodes=2 * TREE_NODES, ik_calls=100)
    carry = PlanResult(True, "ok", "found", path, trees, stats)
    plan = TaskPlan(True, "ok", "planned", task_phases(scene, path), carry)
    events.append(StageFinished("plan", plan))
    # q and the cube move linearly from the start to the goal in CARRY_S.
    trajectory = Trajectory(
        PiecewiseBezier.from_segments([Bezier(np.stack([start.q, goal.q]), CARRY_S)]),
        CubeMotion(np.array([0.0, CARRY_S]), (placements[0], placements[-1])),
    )
    timed = TrajectoryResult(True, "ok", "verified", trajectory, duration_s=CARRY_S)
    events += [StageStarted("trajectory"), StageFinished("trajectory", timed)]
    events.append(StageStarted("control"))
    steps = sim_steps(scene)
    for first in range(0, STEPS, BATCH):
        events.append(_take(steps, slice(first, first + BATCH)))
    metrics = ControlMetrics(0.004, 0.01, 0.1, 0.002, 0, 0.01, 0.01, STEPS * DT, 0.3)
    events.append(StageFinished("control", ControlResult(True, "ok", "delivered", steps, metrics)))
    return Run(tuple(events), steps, path, plan)


def task_phases(scene, carry: GraspPath) -> tuple[Phase, ...]:
    """The carry, and the other phases as two waypoints each: rest -> start grasp before
    it, goal grasp -> rest after it, the cube resting at its ends."""
    start, goal = carry.placements[0], carry.placements[-1]
    q_rest, q_start, q_goal = scene.q_rest, carry.q[0], carry.q[-1]
    phases = []
    for name in PHASES:
        if name == "carry":
            phases.append(Phase(name, carry, True, 0.1))
            continue
        before = PHASES.index(name) < PHASES.index("carry")
        ends = (q_rest, q_start) if before else (q_goal, q_rest)
        cube = start if before else goal
        q = (
            np.array([ends[0], ends[1]])
            if name in ("approach", "retreat")
            else np.array([ends[1 if before else 0]] * 2)
        )
        phases.append(Phase(name, GraspPath((cube, cube), q), name in ("lift", "set_down"), 0.01))
    return tuple(phases)


def _take(steps: SimSteps, rows) -> SimSteps:
    return SimSteps(**{n: getattr(steps, n)[rows] for n in SimSteps.__dataclass_fields__})


def options(tmp_path, **changes) -> RecorderOptions:
    return RecorderOptions(directory=tmp_path, tree_every=10, **changes)


# ---------------------------------------------------------------------------- reading back


class Recording:
    """An .rrd read back: the chunks of each entity."""

    def __init__(self, path):
        reader = RrdReader(path)
        self.recordings = reader.recordings()
        self.blueprints = reader.blueprints()
        self.chunks = defaultdict(list)
        for chunk in reader.stream().to_chunks():
            self.chunks[chunk.entity_path.lstrip("/")].append(chunk)

    @property
    def entities(self) -> set[str]:
        return set(self.chunks)

    def column(self, entity: str, component: str, timeline: str):
        """(times, values) of every row of `entity` indexed on `timeline`, sorted by time."""
        times, values = [], []
        for chunk in self.chunks[entity]:
            batch = chunk.to_record_batch()
            if timeline not in batch.schema.names or component not in batch.schema.names:
                continue
            times += batch.column(timeline).to_pylist()
            values += batch.column(component).to_pylist()
        order = sorted(range(len(times)), key=lambda i: times[i])
        return [times[i] for i in order], [values[i] for i in order]

    def static(self, entity: str, component: str):
        """The last static value of a component (its first instance), or None."""
        values = []
        for chunk in self.chunks[entity]:
            batch = chunk.to_record_batch()
            if chunk.is_static and component in batch.schema.names:
                values += batch.column(component).to_pylist()
        return values[-1][0] if values else None


@pytest.fixture(scope="module")
def recorded(scene, run, visuals, tmp_path_factory):
    """The synthetic run recorded to a file, the recorder, and the file read back."""
    directory = tmp_path_factory.mktemp("recordings")
    recorder = Recorder(scene, seed=7, options=options(directory), visuals=visuals, started=STARTED)
    partial_seen = []
    for event in run.events:
        if isinstance(event, StageFinished) and event.name == "control":
            partial_seen.append(sorted(p.name for p in directory.iterdir()))
        recorder(event)
    return recorder, Recording(recorder.path), partial_seen


# ---------------------------------------------------------------------------- tests


def test_the_file_appears_only_when_the_run_finishes(recorded, scene):
    recorder, _, partial_seen = recorded
    name = recording_name(scene.scenario.name, STARTED, 7)
    assert partial_seen == [[f"{name}.rrd.part"]]
    assert recorder.closed
    assert recorder.path.name == f"{name}.rrd"
    assert sorted(p.name for p in recorder.path.parent.iterdir()) == [
        f"{name}.json",
        f"{name}.rrd",
    ]
    assert recorder.errors == ()
    assert recorder.warnings == ()


def test_recording_has_the_documented_entities_and_a_blueprint(recorded):
    _, recording, _ = recorded
    assert len(recording.recordings) == 1
    assert len(recording.blueprints) == 1
    # Spelled out, not read from workbench.record.entities: these paths are the file's
    # format (the read-back, the plots and users' own scripts read them), so renaming one in
    # entities.py must fail here.
    expected = {
        "world",
        "world/table",
        "world/obstacles/wall",
        "world/cube",
        "world/cube_ref",
        "world/cube_start",
        "world/cube_goal",
        LEFT_CHAIN[-1],
        f"{LEFT_CHAIN[-1]}/LARM_JOINT5_Link_0",
        "world/robot/nextage_base/nextage_base_0",
        "world/plan/trees/0",
        "world/plan/trees/1",
        "world/plan/path_found",
        "world/plan/path",
        "world/trajectory/cube",
        "plan/tree_nodes",
        "plan/path/joints/left_arm/q",
        "trajectory/joints/right_arm/ddq",
        "sim/hands/position_error",
        "sim/hands/rotation_error",
        "sim/cube/goal_position_error",
        "sim/cube/goal_rotation_error",
        "sim/grasp/force",
        "sim/contacts",
        "sim/phase",
        "log",
        "report",
    }
    for group in ("torso", "left_arm", "right_arm"):
        for quantity in ("q", "q_ref", "dq", "dq_ref", "tau", "tracking_error"):
            expected.add(f"sim/joints/{group}/{quantity}")
    assert expected <= recording.entities
    # One mesh entity per visual of the robot (19 for the Nextage).
    meshes = [e for e in recording.entities if recording.static(e, "Mesh3D:vertex_positions")]
    assert len(meshes) == 19
    assert recording.static(f"{LEFT_CHAIN[-1]}/LARM_JOINT5_Link_0", "Mesh3D:vertex_positions")


def test_the_joint_limits_are_in_the_file(recorded, scene):
    _, recording, _ = recorded
    model = scene.model
    for group, prefix in (("left_arm", "LARM"), ("right_arm", "RARM")):
        batch = recording.chunks[e.limits(group)][0].to_record_batch()
        joints = batch.column("joint").to_pylist()[0]
        assert joints == [f"{prefix}_JOINT{i}" for i in range(6)]
        ids = [model.getJointId(name) for name in joints]
        v = [model.joints[i].idx_v for i in ids]
        q = [model.joints[i].idx_q for i in ids]
        np.testing.assert_allclose(batch.column("effort").to_pylist()[0], model.effortLimit[v])
        np.testing.assert_allclose(
            batch.column("upper").to_pylist()[0], model.upperPositionLimit[q]
        )


def test_every_simulated_step_is_logged_once_per_joint(recorded, run, scene):
    _, recording, _ = recorded
    times, values = recording.column(
        e.joints(e.SIM_JOINTS, "left_arm", "q"), "Scalars:scalars", "sim_time"
    )
    assert len(times) == STEPS  # batches logged, the final result's copy not logged again
    assert all(len(v) == 6 for v in values)
    left = [scene.model.joints[scene.model.getJointId(f"LARM_JOINT{i}")].idx_q for i in range(6)]
    np.testing.assert_allclose(values[0], run.steps.q[0, left])
    np.testing.assert_allclose(values[-1], run.steps.q[-1, left])
    assert times[1].total_seconds() == pytest.approx(DT)
    _, errors = recording.column(
        e.joints(e.SIM_JOINTS, "torso", "tracking_error"), "Scalars:scalars", "sim_time"
    )
    assert len(errors) == STEPS and all(len(v) == 3 for v in errors)
    np.testing.assert_allclose(np.array(errors), 0.01)
    _, tau = recording.column(
        e.joints(e.SIM_JOINTS, "right_arm", "tau"), "Scalars:scalars", "sim_time"
    )
    np.testing.assert_allclose(tau[0], np.arange(9, 15))
    _, force = recording.column(e.GRASP_FORCE, "Scalars:scalars", "sim_time")
    assert len(force) == STEPS and force[0] == [20.0]
    _, phases = recording.column(e.SIM_PHASE, "TextLog:text", "sim_time")
    assert phases == [[p] for p in PHASES]
    # Stage events are on every timeline, where the run had got to.
    times, events = recording.column("log", "TextLog:text", "sim_time")
    assert events[-1] == ["control: ok: delivered"]
    assert times[-1].total_seconds() == pytest.approx((STEPS - 1) * DT)
    iterations, events = recording.column("log", "TextLog:text", "plan_iteration")
    assert (iterations[0], events[0]) == (0, ["grasp: started"])
    assert iterations[-1] == TREE_NODES


def test_robot_and_cube_are_posed_at_the_transform_rate(recorded, run, scene):
    _, recording, _ = recorded
    # The links nest as the kinematic tree: composing their transforms is pinocchio's FK.
    chain = LEFT_CHAIN[:5]  # down to LARM_JOINT3_Link
    placement = pin.SE3.Identity()
    for entity in chain:
        times, translations = recording.column(entity, "Transform3D:translation", "sim_time")
        _, quaternions = recording.column(entity, "Transform3D:quaternion", "sim_time")
        # 2 s at 50 Hz, plus the last step, plus the rest posture at t = 0 logged first.
        assert len(times) == 2 * 50 + 1 + 1
        quaternion = pin.Quaternion(np.array(quaternions[-1][0], dtype=float))
        placement = placement * pin.SE3(
            quaternion.normalized().matrix(), np.array(translations[-1][0])
        )
    data = scene.model.createData()
    pin.forwardKinematics(scene.model, data, run.steps.q[-1])
    expected = pin.updateFramePlacement(scene.model, data, scene.model.getFrameId(chain[-1][-16:]))
    np.testing.assert_allclose(placement.translation, expected.translation, atol=1e-5)
    np.testing.assert_allclose(placement.rotation, expected.rotation, atol=1e-5)
    times, cube = recording.column(e.CUBE, "Transform3D:translation", "sim_time")
    np.testing.assert_allclose(cube[-1][0], run.steps.cube[-1, :3], atol=1e-6)
    _, along_path = recording.column(e.CUBE, "Transform3D:translation", "path_waypoint")
    # The start placement at index 0, then the task's waypoints (each phase's first one is
    # the one before's last).
    assert len(along_path) == run.plan.waypoints - (len(PHASES) - 1) + 1


def test_planner_trees_are_snapshots_every_n_iterations(recorded, run):
    _, recording, _ = recorded
    iterations, strips = recording.column(e.tree(0), "LineStrips3D:strips", "plan_iteration")
    # tree_every = 10: at iterations 10 and 20, then the whole tree when planning ends.
    assert iterations == [10, 20, TREE_NODES]
    assert [len(s) for s in strips] == [10, 20, TREE_NODES - 1]  # edges: nodes minus the root
    assert all(len(segment) == 2 for segment in strips[-1])
    iterations, _ = recording.column(e.PATH, "LineStrips3D:strips", "path_waypoint")
    assert iterations == [0]
    _, q = recording.column(
        e.joints(e.PATH_JOINTS, "right_arm", "q"), "Scalars:scalars", "path_waypoint"
    )
    assert len(q) == run.plan.waypoints - (len(PHASES) - 1) and len(q[0]) == 6
    starts, names = recording.column(e.PATH_PHASE, "TextLog:text", "path_waypoint")
    assert names == [[p] for p in PHASES]
    assert starts[PHASES.index("carry")] == 3  # approach 0-1, close 1-2, lift 2-3


def test_trajectory_starts_with_the_run(recorded, run):
    _, recording, _ = recorded
    times, q = recording.column(
        e.joints(e.TRAJECTORY_JOINTS, "left_arm", "q"), "Scalars:scalars", "sim_time"
    )
    assert times[0].total_seconds() == pytest.approx(0.0)
    assert times[-1].total_seconds() == pytest.approx(CARRY_S)
    assert len(times) == 81  # 0.8 s at 100 Hz, both ends


def test_sidecar_and_report(recorded, run):
    recorder, recording, _ = recorded
    sidecar = json.loads(recorder.sidecar_path.read_text())
    assert sidecar["scenario"] == "default"
    assert sidecar["seed"] == 7
    assert sidecar["utc_time"] == "2026-01-31T12:00:00Z"
    assert sidecar["complete"] is True
    assert list(sidecar["stages"]) == ["grasp", "plan", "trajectory", "control"]
    assert sidecar["stages"]["control"] == {
        "name": "control",
        "ok": True,
        "reason": "ok",
        "message": "delivered",
    }
    assert sidecar["metrics"]["plan"]["ik_calls"] == 100  # the carry's
    assert sidecar["metrics"]["plan"]["carry_waypoints"] == 11
    assert sidecar["metrics"]["plan"]["waypoints"] == run.plan.waypoints
    assert list(sidecar["metrics"]["plan"]["phases"]) == list(PHASES)
    assert sidecar["metrics"]["trajectory"]["duration_s"] == CARRY_S
    assert sidecar["metrics"]["control"]["final_position_error_m"] == 0.004
    recorded_sim = sidecar["metrics"]["control"]["recorded"]
    assert recorded_sim["steps"] == STEPS
    assert recorded_sim["max_tracking_error_rad"] == pytest.approx(0.01)
    assert recorded_sim["max_carry_hand_position_error_m"] == pytest.approx(3e-3)
    assert sidecar["metrics"]["grasp"]["start"]["hand_errors"]["left_position"] < 1e-3
    assert sidecar["sim_duration_s"] == pytest.approx((STEPS - 1) * DT)
    assert sidecar["duration_s"] > 0  # bounded above in test_the_duration_is_..._to_close
    report = recording.static("report", "TextDocument:text")
    assert "| control | yes | ok | delivered |" in report
    assert "plan.ik_calls: 100" in report


def test_list_recordings_reads_sidecars_and_survives_bad_ones(recorded, tmp_path):
    recorder, _, _ = recorded
    infos = list_recordings(recorder.path.parent)
    assert len(infos) == 1
    info = infos[0]
    assert (info.path, info.scenario, info.seed) == (recorder.path, "default", 7)
    assert [(s.name, s.ok) for s in info.stages] == [
        ("grasp", True),
        ("plan", True),
        ("trajectory", True),
        ("control", True),
    ]
    assert info.ok and info.verdict == "ok" and info.problem is None
    assert info.duration_s is not None and info.size_bytes > 0

    # A corrupt sidecar, a missing one, an unfinished file and a stray file.
    (tmp_path / "default-20260101T000000Z-3.rrd").write_bytes(b"x")
    (tmp_path / "default-20260101T000000Z-3.json").write_text("{not json")
    (tmp_path / "two-words-20260102T000000Z-4.rrd").write_bytes(b"x")
    (tmp_path / "default-20260103T000000Z-5.rrd.part").write_bytes(b"x")
    (tmp_path / "odd.rrd").write_bytes(b"x")
    (tmp_path / "odd.json").write_text('["a list"]')
    infos = list_recordings(tmp_path)
    by_name = {i.path.name: i for i in infos}
    assert set(by_name) == {
        "default-20260101T000000Z-3.rrd",
        "two-words-20260102T000000Z-4.rrd",
        "odd.rrd",
    }
    corrupt = by_name["default-20260101T000000Z-3.rrd"]
    assert corrupt.problem.startswith("corrupt sidecar")
    assert (corrupt.scenario, corrupt.seed, corrupt.utc_time) == (
        "default",
        3,
        "2026-01-01T00:00:00Z",
    )
    missing = by_name["two-words-20260102T000000Z-4.rrd"]
    assert (missing.problem, missing.scenario, missing.seed) == ("no sidecar", "two-words", 4)
    odd = by_name["odd.rrd"]
    assert odd.problem.startswith("corrupt sidecar") and odd.scenario is None
    table = format_recordings(infos)
    assert "two-words-20260102T000000Z-4.rrd" in table and "no sidecar" in table
    assert list_recordings(tmp_path / "nowhere") == []


def test_final_result_fills_in_steps_no_batch_carried(scene, run, visuals, tmp_path):
    """A control stage that emits no batches: the whole run comes from its result."""
    events = [e for e in run.events if not isinstance(e, SimSteps)]
    recorder = Recorder(scene, options=options(tmp_path), visuals=visuals)
    for event in events:
        recorder(event)
    times, _ = Recording(recorder.path).column(
        e.joints(e.SIM_JOINTS, "torso", "q"), "Scalars:scalars", "sim_time"
    )
    assert len(times) == STEPS
    assert recorder.errors == ()


def record_a_failed_plan(scene, grasps, visuals, directory, reason: str) -> Recorder:
    """A recorder that saw both grasps verified, then the plan end with `reason`."""
    start, goal = grasps
    recorder = Recorder(scene, options=options(directory), visuals=visuals)
    recorder(StageStarted("grasp"))
    recorder(StageFinished("grasp", GraspStageResult(True, "ok", "", start, goal, 0.01)))
    recorder(StageStarted("plan"))
    carry = PlanResult(False, reason, reason, None, (), PlanStats(iterations=500))
    recorder(StageFinished("plan", TaskPlan(False, reason, reason, carry=carry)))
    return recorder


def test_a_failed_stage_closes_the_recording_with_its_verdict(scene, grasps, visuals, tmp_path):
    recorder = record_a_failed_plan(scene, grasps, visuals, tmp_path, "no_path")
    assert recorder.closed and recorder.path.is_file() and recorder.run_finished
    assert recorder.path.name == f"{recorder.name}.rrd"  # failed, but the run ended there
    recorder(StageStarted("trajectory"))  # ignored: the recording is closed
    info = list_recordings(tmp_path)[0]
    assert info.verdict == "plan: no_path"
    assert not info.ok
    sidecar = json.loads(recorder.sidecar_path.read_text())
    assert sidecar["complete"] is False
    assert list(sidecar["stages"]) == ["grasp", "plan"]


def test_a_cancelled_run_is_kept_under_a_name_that_says_it_is_incomplete(
    scene, grasps, visuals, tmp_path
):
    recorder = record_a_failed_plan(scene, grasps, visuals, tmp_path, "cancelled")
    assert recorder.closed and not recorder.run_finished
    assert recorder.path == tmp_path / f"{recorder.name}.incomplete.rrd"
    assert recorder.path.is_file() and recorder.sidecar_path.is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        f"{recorder.name}.incomplete.json",
        f"{recorder.name}.incomplete.rrd",
    ]
    (info,) = list_recordings(tmp_path)
    assert info.incomplete and info.verdict == "incomplete (plan: cancelled)"
    assert (info.scenario, info.seed) == (scene.scenario.name, recorder.seed)
    assert json.loads(recorder.sidecar_path.read_text())["file"] == recorder.path.name
    # The next recorder of that name in the same second does not take over the file.
    again = Recorder(scene, options=options(tmp_path), visuals=visuals, started=recorder.started)
    assert again.close() == tmp_path / f"{recorder.name}_2.incomplete.rrd"


def test_the_duration_is_the_runs_wall_time_from_its_first_event_to_close(
    scene, grasps, visuals, tmp_path
):
    """Not the recorder's own setup (its meshes, the scene): only the run's time."""
    recorder = Recorder(scene, options=options(tmp_path), visuals=visuals)
    started = time.monotonic()
    start, goal = grasps
    recorder(StageStarted("grasp"))
    recorder(StageFinished("grasp", GraspStageResult(True, "ok", "", start, goal, 0.01)))
    recorder.close()
    elapsed = time.monotonic() - started
    duration = json.loads(recorder.sidecar_path.read_text())["duration_s"]
    assert 0 < duration <= elapsed


def test_close_without_events_and_twice(scene, visuals, tmp_path):
    with Recorder(scene, options=options(tmp_path), visuals=visuals) as recorder:
        partial = tmp_path / f"{recorder.name}.rrd.part"
        assert partial.is_file() and recorder.path is None
        assert list_recordings(tmp_path) == []
    assert not partial.exists()
    assert recorder.close() == recorder.path
    recording = Recording(recorder.path)
    # The scene alone, posed at index 0 of every timeline.
    for timeline in ("plan_iteration", "path_waypoint", "sim_time"):
        times, _ = recording.column(e.CUBE, "Transform3D:translation", timeline)
        assert len(times) == 1
    assert list_recordings(tmp_path)[0].verdict == "incomplete"


def test_recorders_in_one_process_write_their_own_files(scene, visuals, tmp_path):
    first = Recorder(scene, seed=1, options=options(tmp_path), visuals=visuals, started=STARTED)
    second = Recorder(scene, seed=1, options=options(tmp_path), visuals=visuals, started=STARTED)
    assert first.recording_id != second.recording_id
    first(StageStarted("grasp"))
    first.close()
    second.close()
    assert first.path.name == f"{first.name}.incomplete.rrd"  # closed before the run ended
    assert second.path.name == f"{first.name}_2.incomplete.rrd"
    assert rr.get_global_data_recording() is None
    ids = {Recording(r.path).recordings[0].recording_id for r in (first, second)}
    assert ids == {first.recording_id, second.recording_id}
    assert [i.seed for i in list_recordings(tmp_path)] == [1, 1]


def test_explicit_path_and_no_file(scene, visuals, tmp_path):
    target = tmp_path / "sub" / "mine.rrd"
    recorder = Recorder(scene, options=RecorderOptions(path=target), visuals=visuals)
    kept = tmp_path / "sub" / "mine.incomplete.rrd"  # closed before the run ended
    assert recorder.close() == kept and kept.is_file()
    assert (tmp_path / "sub" / "mine.incomplete.json").is_file()
    nothing = Recorder(scene, options=RecorderOptions(save=False), visuals=visuals)
    assert not nothing.enabled
    nothing(StageStarted("grasp"))
    assert nothing.close() is None


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_streams_to_a_running_viewer_and_still_saves(scene, visuals, tmp_path):
    # A gRPC server in this process stands in for the viewer (rerun's own, as a viewer hosts).
    server = rr.RecordingStream("viewer_stand_in", recording_id="stand-in")
    serve = getattr(server, "serve_relay", None) or server.serve_grpc  # renamed in 0.47
    url = serve(grpc_port=free_port())
    try:
        recorder = Recorder(scene, options=options(tmp_path, connect=url), visuals=visuals)
        assert recorder.streaming_to == url and recorder.warnings == ()
        recorder(StageStarted("grasp"))
        assert recorder.close().is_file()
        assert recorder.errors == ()
    finally:
        server.disconnect()


def test_an_absent_viewer_is_a_warning_not_a_stall(scene, visuals, tmp_path, monkeypatch):
    port = free_port()  # nothing listens there
    recorder = Recorder(
        scene,
        options=options(tmp_path, connect=f"rerun+http://127.0.0.1:{port}/proxy"),
        visuals=visuals,
    )
    assert recorder.streaming_to is None
    assert "no rerun viewer answers" in recorder.warnings[0]
    assert recorder.close().is_file()
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    spawned = Recorder(scene, options=options(tmp_path, spawn=True), visuals=visuals)
    assert spawned.warnings and spawned.warnings[0].startswith("no viewer spawned")
    spawned.close()
    sidecar = json.loads(spawned.sidecar_path.read_text())
    assert sidecar["warnings"] == list(spawned.warnings)


def test_rerun_switched_off_records_nothing_and_says_so(scene, visuals, tmp_path, monkeypatch):
    monkeypatch.setenv("RERUN", "off")
    recorder = Recorder(scene, options=options(tmp_path), visuals=visuals)
    assert not recorder.enabled and "RERUN=off" in recorder.warnings[0]
    recorder(StageStarted("grasp"))
    assert recorder.close() is None
    assert list(tmp_path.iterdir()) == []


def test_a_bad_event_is_kept_as_an_error_not_raised(scene, visuals, tmp_path):
    recorder = Recorder(scene, options=options(tmp_path), visuals=visuals)
    recorder(StageFinished("control", ControlResult(True, "ok", "", "not steps", None)))
    assert recorder.closed and recorder.path.is_file()
    assert recorder.errors and "AttributeError" in recorder.errors[0]
    assert json.loads(recorder.sidecar_path.read_text())["errors"] == list(recorder.errors)


def _thread_count() -> int:
    return len(os.listdir("/proc/self/task"))


def test_closing_a_recorder_ends_its_streams_threads(scene, visuals, tmp_path):
    """A closed recorder leaves behind at most rerun's in-memory blueprint (its two threads
    live as long as the process: rerun-io/rerun#2116), not its own stream's two as well."""
    for _ in range(2):  # rerun's first recording starts its runtime's threads
        Recorder(scene, options=options(tmp_path), visuals=visuals).close()
    before = _thread_count()
    runs = 3
    for _ in range(runs):
        Recorder(scene, options=options(tmp_path), visuals=visuals).close()
    assert _thread_count() - before <= 2 * runs
