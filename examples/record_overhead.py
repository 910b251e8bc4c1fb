"""How much recording costs a simulated run: the recorder's time against the simulation's.

    python examples/record_overhead.py            # synthetic 10 s run (10,001 steps)
    python examples/record_overhead.py --real     # also a real grasp/plan/trajectory/sim run

The synthetic run feeds a `Recorder` what the control stage emits for 10 s at 1 kHz: SimSteps
batches of 100 steps (15 joints, every series), then the control stage's result, then
closes the recording. The recorder's time is what it spends in its calls on the worker
thread plus closing (flushing the file, renaming, the sidecar). The target: under 10% of
the simulation's wall time (the simulator runs 5-10x faster than real time: 1-2 s for 10 s).
`--real` runs the default scenario's stages and simulates the carry twice, without and with
the recorder, so the figures also include rerun's background threads on this machine.

Wall times swing with whatever else runs on the machine (the synthetic simulator's share is
fixed, the recorder's is not); the calling thread's CPU time does not, so both are shown.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from workbench.assets import ensure_assets
from workbench.control import ControlMetrics, ControlResult
from workbench.events import SimSteps, StageFinished, StageStarted
from workbench.record import Recorder, RecorderOptions
from workbench.robot_visuals import load_robot_visuals
from workbench.scenario import Placement, load_scenario
from workbench.scene import Scene
from workbench.task import PHASES

PROJECT = Path(__file__).resolve().parent.parent


class TimedSink:
    """Wraps a sink and adds up the time spent in it."""

    def __init__(self, sink):
        self.sink = sink
        self.seconds = 0.0
        self.cpu_seconds = 0.0
        """CPU time of the calling thread: what the recorder costs the worker thread itself,
        less sensitive than wall time to other processes on the machine."""
        self.calls = 0

    def __call__(self, event):
        started, cpu = time.perf_counter(), time.thread_time()
        self.sink(event)
        self.seconds += time.perf_counter() - started
        self.cpu_seconds += time.thread_time() - cpu
        self.calls += 1


def synthetic_steps(scene: Scene, seconds: float, dt: float = 1e-3) -> SimSteps:
    """A plausible run: every joint moving, phases in fifths, the cube gliding to the goal."""
    count = int(round(seconds / dt)) + 1
    t = np.arange(count) * dt
    nq = scene.model.nq
    wave = np.sin(t[:, None] * 2.0 + np.arange(nq))
    q = scene.q_rest + 0.2 * wave
    start = np.array([*scene.scenario.cube_start.xyz, 0, 0, 0, 1.0])
    goal = np.array([*scene.scenario.cube_goal.xyz, 0, 0, 0, 1.0])
    cube = start + (t / t[-1])[:, None] * (goal - start)
    return SimSteps(
        t=t,
        phase=len(PHASES) * np.arange(count) // count,
        q=q,
        dq=0.4 * np.cos(t[:, None] * 2.0 + np.arange(nq)),
        tau=5.0 * wave,
        q_ref=q + 1e-3 * wave,
        dq_ref=np.zeros((count, nq)),
        cube=cube,
        cube_ref=cube,
        hand_errors=np.abs(1e-3 * wave[:, :4]),
        force=np.full(count, 15.0),
        contacts=np.zeros((count, 3)),
    )


def simulate_work(until: float):
    """Stand-in for the simulator between two batches: the thread computes until `until`
    (perf_counter), as pybullet and the control law would, rather than idling."""
    while time.perf_counter() < until:
        pass


def bench_overhead(
    scene: Scene,
    seconds: float = 10.0,
    sim_wall_s: float = 1.0,
    batch_steps: int = 100,
    directory: Path | None = None,
    options: RecorderOptions | None = None,
    visuals=None,
) -> dict:
    """Record `seconds` of synthetic simulation the way the control stage emits it, its
    batches spread over `sim_wall_s` of computing (a simulator 10x faster than real time
    by default); return the recorder's times (s) and the file's size."""
    steps = synthetic_steps(scene, seconds)
    with tempfile.TemporaryDirectory() as temporary:
        directory = Path(directory or temporary)
        options = options or RecorderOptions(directory=directory)
        visuals = visuals if visuals is not None else load_robot_visuals(scene)
        started = time.perf_counter()
        recorder = Recorder(scene, options=options, visuals=visuals, stages=("control",))
        setup = time.perf_counter() - started
        sink = TimedSink(recorder)
        sink(StageStarted("control"))
        firsts = range(0, len(steps), batch_steps)
        clock = time.perf_counter()
        for number, first in enumerate(firsts):
            # The simulator's share of the wall time, plus whatever the recorder took so far.
            simulate_work(clock + sim_wall_s * (number + 1) / len(firsts) + sink.seconds)
            rows = slice(first, first + batch_steps)
            sink(SimSteps(**{n: getattr(steps, n)[rows] for n in SimSteps.__dataclass_fields__}))
        batches, batches_cpu = sink.seconds, sink.cpu_seconds
        metrics = ControlMetrics(0.0, 0.0, 0.1, 0.0, 0, 0.0, 0.0, seconds, 1.0)
        # The last StageFinished closes the recording: flush, rename, sidecar.
        sink(StageFinished("control", ControlResult(True, "ok", "", steps, metrics)))
        finish = sink.seconds - batches
        assert recorder.closed and not recorder.errors, recorder.errors
        return {
            "steps": len(steps),
            "sim_wall_s": sim_wall_s,
            "setup_s": setup,
            "batches_s": batches,
            "batches_cpu_s": batches_cpu,
            "finish_and_close_s": finish,
            "finish_and_close_cpu_s": sink.cpu_seconds - batches_cpu,
            "total_s": batches + finish,
            "total_cpu_s": sink.cpu_seconds,
            "file_mb": recorder.path.stat().st_size / 1e6,
        }


def real_run(scene: Scene, visuals, directory: Path) -> dict:
    """The scene's stages; the simulation run without and with the recorder."""
    from workbench.control import simulate_task
    from workbench.sim import SimWorld
    from workbench.task import plan_task
    from workbench.task_trajectory import build_task_trajectory

    scenario = scene.scenario
    rng = np.random.default_rng(scenario.seed)
    plan = plan_task(scene, scenario.cube_start, scenario.cube_goal, rng=rng)
    if not plan.ok:
        return {"problem": f"plan failed: {plan.message}"}
    timed = build_task_trajectory(scene, plan)
    if not timed.ok:
        return {"problem": f"trajectory failed: {timed.message}"}

    def simulate(on_event):
        started, cpu = time.perf_counter(), time.thread_time()
        result = simulate_task(
            scene, lambda: SimWorld.for_scene(scene), timed.trajectory, on_event=on_event
        )
        return result, time.perf_counter() - started, time.thread_time() - cpu

    bare, bare_wall, bare_cpu = simulate(None)
    if not len(bare.steps):
        return {"problem": f"nothing simulated: {bare.reason}: {bare.message}"}
    recorder = Recorder(
        scene, options=RecorderOptions(directory=directory), visuals=visuals, stages=("control",)
    )
    sink = TimedSink(recorder)
    sink(StageStarted("control"))
    recorded, recorded_wall, _ = simulate(sink)
    during, during_cpu = sink.seconds, sink.cpu_seconds
    sink(StageFinished("control", recorded))
    return {
        "sim_s": bare.metrics.duration_s,
        "steps": len(bare.steps),
        "control_ok": bare.ok,
        "wall_without_recorder_s": bare_wall,
        "cpu_without_recorder_s": bare_cpu,
        "wall_with_recorder_s": recorded_wall,
        "recorder_during_sim_s": during,
        "recorder_finish_and_close_s": sink.seconds - during,
        "recorder_cpu_s": sink.cpu_seconds,
        "recorder_cpu_during_sim_s": during_cpu,
        "file_mb": recorder.path.stat().st_size / 1e6,
        "errors": list(recorder.errors),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated seconds")
    parser.add_argument("--repeat", type=int, default=5, help="runs per simulator speed")
    parser.add_argument("--real", action="store_true", help="also time a real simulated run")
    args = parser.parse_args()
    scenario = load_scenario(PROJECT / "assets" / "scenarios" / "default.toml")
    scene = Scene(scenario, ensure_assets().package_dir)
    visuals = load_robot_visuals(scene)

    # Other processes inflate wall times (not thread CPU times): say how busy the machine is.
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"synthetic run: {args.seconds:g} s at 1 kHz, 15 joints, every series, 100-step batches")
    for speed in (10.0, 5.0):
        wall = args.seconds / speed
        runs = [
            bench_overhead(scene, args.seconds, wall, visuals=visuals) for _ in range(args.repeat)
        ]
        total = sorted(r["total_s"] for r in runs)
        cpu = sorted(r["total_cpu_s"] for r in runs)
        median = runs[[r["total_s"] for r in runs].index(total[len(total) // 2])]
        print(f"  simulator {speed:g}x real time ({wall:g} s of wall), median of {args.repeat}:")
        print(f"    in batch calls     {median['batches_s'] * 1e3:6.1f} ms")
        print(f"    result + close     {median['finish_and_close_s'] * 1e3:6.1f} ms")
        print(
            f"    total              {median['total_s'] * 1e3:6.1f} ms = "
            f"{100 * median['total_s'] / wall:4.1f} % of the simulation "
            f"(best {100 * total[0] / wall:.1f} %, worst {100 * total[-1] / wall:.1f} %)"
        )
        print(
            f"    thread CPU         {cpu[len(cpu) // 2] * 1e3:6.1f} ms = "
            f"{100 * cpu[len(cpu) // 2] / wall:4.1f} %"
        )
    print(f"  recorder setup, once per run (meshes, blueprint): {median['setup_s'] * 1e3:.0f} ms")
    print(f"  file: {median['file_mb']:.1f} MB")
    if args.real:
        with tempfile.TemporaryDirectory() as directory:
            figures = real_run(scene, visuals, Path(directory))
            if "problem" in figures:
                # A shorter carry that the controller handles (its own tests' 10 cm move).
                print(f"real run, default scenario: {figures['problem']}")
                start = scenario.cube_start
                goal = Placement((start.xyz[0] + 0.1, *start.xyz[1:]), start.yaw)
                scene = Scene(scenario.replace(cube_goal=goal), scene.package_dir)
                print("real run, cube goal 10 cm from its start instead:")
                figures = real_run(scene, visuals, Path(directory))
        if "problem" in figures:
            print(f"real run: {figures['problem']}")
            return
        bare, with_recorder = figures["wall_without_recorder_s"], figures["wall_with_recorder_s"]
        recorder_total = figures["recorder_during_sim_s"] + figures["recorder_finish_and_close_s"]
        print(
            f"real run: {figures['sim_s']:.2f} s simulated, {figures['steps']} steps, "
            f"delivered: {figures['control_ok']}"
        )
        print(f"  simulation wall, no recorder {bare:7.2f} s")
        print(f"  simulation wall, recorder    {with_recorder:7.2f} s")
        print(f"  recorder in its calls        {figures['recorder_during_sim_s'] * 1e3:7.1f} ms")
        print(
            f"  final result + close         {figures['recorder_finish_and_close_s'] * 1e3:7.1f} ms"
        )
        print(f"  recorder / simulation        {100 * recorder_total / bare:7.1f} %")
        cpu_share = 100 * figures["recorder_cpu_s"] / figures["cpu_without_recorder_s"]
        print(f"  thread CPU: recorder / sim   {cpu_share:7.1f} %")
        print(f"  wall difference              {100 * (with_recorder - bare) / bare:7.1f} %")
        print(f"  file                         {figures['file_mb']:7.1f} MB")


if __name__ == "__main__":
    main()
