"""The carry's trajectory build against toppra's time-optimal parametrisation, path by path.

    python examples/compare_toppra.py [--seeds 5] [--toppra-python /tmp/toppra-venv/bin/python]

Plans the default task with seeds 0..N-1, takes each carry's path (its joint waypoints) and
times it twice: with `build_trajectory` (the fit, the timing and the verification) and with
toppra 0.6 (TOPP-RA over a cubic spline through the same waypoints, under the same joint
velocity and acceleration limits), in a Python of its own: toppra is not a dependency of
the project, install it in a scratch venv (``python3 -m venv /tmp/toppra-venv &&
/tmp/toppra-venv/bin/pip install "toppra>=0.6,<0.7"``). Without it, the script says so and
stops (exit 0). Prints each path's durations and compute times and their ratios (the
median of three builds each).

toppra's trajectory is timed, not verified: it meets the limits on its grid and follows its
own spline through the waypoints (no check of the hands on the hooks nor of collisions),
where `build_trajectory`'s time includes `verify_trajectory`'s checks.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve()
DEFAULT_TOPPRA_PYTHON = "/tmp/toppra-venv/bin/python"
REPEATS = 3


def _toppra_child() -> None:
    """Run in toppra's Python: time each path read from stdin, write the results to stdout."""
    import numpy as np
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    ta.setup_logging("WARNING")
    results = []
    for problem in json.load(sys.stdin):
        q = np.array(problem["q"])
        velocity = np.array(problem["velocity"])
        acceleration = np.array(problem["acceleration"])
        steps = np.abs(np.diff(q, axis=0) / velocity).max(axis=1)
        ss = np.concatenate([[0.0], np.cumsum(np.maximum(steps, 1e-9))])
        ss /= ss[-1]
        seconds, duration = [], None
        for _ in range(REPEATS):
            started = time.perf_counter()
            path = ta.SplineInterpolator(ss, q)
            limits = [
                constraint.JointVelocityConstraint(np.stack([-velocity, velocity], axis=1)),
                constraint.JointAccelerationConstraint(
                    np.stack([-acceleration, acceleration], axis=1)
                ),
            ]
            trajectory = algo.TOPPRA(limits, path).compute_trajectory(0.0, 0.0)
            seconds.append(time.perf_counter() - started)
            duration = None if trajectory is None else float(trajectory.duration)
        results.append({"duration_s": duration, "seconds": statistics.median(seconds)})
    from importlib.metadata import version

    json.dump({"version": version("toppra"), "results": results}, sys.stdout)


def _toppra_available(python: str) -> str | None:
    """Why toppra cannot be used from `python`, or None."""
    if not Path(python).is_file():
        return f"no Python at {python}"
    probe = subprocess.run(
        [python, "-c", "import toppra"],
        capture_output=True,
        text=True,
        check=False,
    )
    if probe.returncode != 0:
        return f"{python} cannot import toppra"
    return None


def main(seeds: int, toppra_python: str) -> int:
    missing = _toppra_available(toppra_python)
    if missing is not None:
        print(f"toppra not available ({missing}): skipped. See this script's docstring.")
        return 0

    import workbench as wb
    from workbench.pipeline import run_pipeline
    from workbench.trajectory import TrajectoryOptions, build_trajectory, limits

    scenario = wb.load_scenario(HERE.parent.parent / "assets" / "scenarios" / "default.toml")
    scene = wb.Scene(scenario, wb.ensure_assets().package_dir)
    velocity, acceleration = limits(scene, TrajectoryOptions())
    paths, ours = [], []
    for seed in range(seeds):
        plan = run_pipeline(scene, "plan", seed=seed).results["plan"]
        if not plan.ok:
            print(f"seed {seed}: the task plan failed ({plan.reason}): left out")
            continue
        carry = next(phase for phase in plan.phases if phase.name == "carry")
        builds = [build_trajectory(scene, carry.path) for _ in range(REPEATS)]
        if not builds[-1].ok:
            print(f"seed {seed}: the carry's trajectory failed ({builds[-1].reason}): left out")
            continue
        seconds = statistics.median(build.seconds for build in builds)
        ours.append((seed, len(carry.path), builds[-1].duration_s, seconds))
        paths.append(
            {
                "q": carry.path.q.tolist(),
                "velocity": velocity.tolist(),
                "acceleration": acceleration.tolist(),
            }
        )
    child = subprocess.run(
        [toppra_python, str(HERE), "--toppra-child"],
        input=json.dumps(paths),
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ, "PYTHONPATH": ""},
    )
    answer = json.loads(child.stdout)
    print(f"toppra {answer['version']}, {len(ours)} carry paths of the default task")
    print("seed  waypoints  duration ours / toppra (s)  ratio   compute ours / toppra (ms)  ratio")
    duration_ratios, compute_ratios = [], []
    for (seed, waypoints, duration, seconds), theirs in zip(ours, answer["results"]):
        if theirs["duration_s"] is None:
            print(f"{seed:4d}  {waypoints:9d}  toppra found no parametrisation")
            continue
        duration_ratios.append(duration / theirs["duration_s"])
        compute_ratios.append(seconds / theirs["seconds"])
        print(
            f"{seed:4d}  {waypoints:9d}  {duration:8.3f} / {theirs['duration_s']:6.3f}"
            f"           {duration_ratios[-1]:5.3f}   {seconds * 1e3:8.1f} / "
            f"{theirs['seconds'] * 1e3:6.1f}              {compute_ratios[-1]:5.1f}"
        )
    if duration_ratios:
        print(
            "duration ratio (ours / toppra) "
            f"{min(duration_ratios):.3f}-{max(duration_ratios):.3f}, "
            f"compute ratio {min(compute_ratios):.1f}-{max(compute_ratios):.1f}"
        )
    return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument(
        "--toppra-python",
        default=os.environ.get("TOPPRA_PYTHON", DEFAULT_TOPPRA_PYTHON),
        help="a Python that has toppra 0.6 (default: $TOPPRA_PYTHON or %(default)s)",
    )
    parser.add_argument("--toppra-child", action="store_true", help=argparse.SUPPRESS)
    arguments = parser.parse_args()
    if arguments.toppra_child:
        _toppra_child()
    else:
        sys.exit(main(arguments.seeds, arguments.toppra_python))
