"""Measure the browser workbench: start-up, grasp-preview rate, tree redraw, memory.

    python examples/measure_ui.py [--assets DIR] [--no-browser]

Prints, for the default scenario:

- time from building the server to a page (headless Chromium, /usr/bin/chromium) that
  shows its panels and then draws the robot;
- grasp-preview rate while "dragging" the start cube (updates sent at 120 Hz through the
  same handler as the gizmo, for 3 s): IK solves drawn per second, and updates dropped as
  stale;
- tree redraws per second, the redraw loop's CPU and the whole server's CPU while the
  planner grows 10,000 nodes (options with no way over the wall, cancelled at 10,000);
- resident memory before and after 20 plans in a row.

Numbers depend on the machine; with software WebGL the browser competes with the server
for the CPU.
"""

from __future__ import annotations

import argparse
import io
import os
import threading
import time
from pathlib import Path

import numpy as np

from panels import WorkbenchApp
from workbench.assets import find_assets
from workbench.scenario import Placement

PROJECT = Path(__file__).resolve().parent.parent
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
    "--disable-sync",
]
LONG_PLAN = {"lift": 0.0, "margin_xy": 0.3, "time_limit": 600.0, "max_iterations": 10**7}


def resident_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def robot_drawn(app, png: bytes) -> bool:
    """Whether the robot's projected region differs from the background colour."""
    from PIL import Image

    image = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    camera = list(app.server.get_clients().values())[-1].camera
    w, x, y, z = np.asarray(camera.wxyz, dtype=float)
    rotation = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    joints = np.array([m.translation for m in app.scene_panel.robot._visualizer.data.oMi[1:]])
    local = (joints - camera.position) @ rotation
    focal = (camera.image_height / 2) / np.tan(camera.fov / 2)
    u = focal * local[:, 0] / local[:, 2] + camera.image_width / 2
    v = focal * local[:, 1] / local[:, 2] + camera.image_height / 2
    region = image[max(int(v.min()), 0) : int(v.max()) + 1, max(int(u.min()), 0) : int(u.max()) + 1]
    background = np.median(image[:40, 350:850].reshape(-1, 3), axis=0)
    return float(np.mean(np.abs(region - background).max(axis=2) > 30)) > 0.15


def measure_startup(assets, browser) -> tuple[WorkbenchApp, object]:
    started = time.perf_counter()
    app = WorkbenchApp(PROJECT / "assets/scenarios/default.toml", assets, port=0)
    built = time.perf_counter() - started
    print(f"server built and listening: {built:.2f} s ({app.url})")
    if browser is None:
        return app, None
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    page.goto(app.url)
    page.get_by_text("Start cube").wait_for()
    print(f"page shows its panels:      {time.perf_counter() - started:.2f} s")
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not robot_drawn(app, page.screenshot()):
        pass
    print(f"page draws the robot:       {time.perf_counter() - started:.2f} s")
    return app, page


def measure_preview_rate(app, seconds: float = 3.0, input_hz: float = 120.0):
    assert app.wait_idle(30)
    scenario = app.state.snapshot().scenario
    x0, y0, _ = scenario.cube_start.xyz
    jobs = []
    ticker = threading.Event()
    started = time.monotonic()
    count = 0
    while time.monotonic() - started < seconds:
        phase = 2 * np.pi * count / (input_hz * 1.5)  # a 3 cm circle every 1.5 s
        placement = Placement(
            (x0 + 0.03 * np.cos(phase) - 0.03, y0 + 0.03 * np.sin(phase), scenario.cube_rest_z),
            0.2 * np.sin(phase),
        )
        jobs.append(app.scene_panel.move_cube("start", placement, final=False))
        count += 1
        ticker.wait(1.0 / input_hz)  # the pace of a mouse, not a wait for a result
    assert app.wait_idle(30)
    elapsed = time.monotonic() - started
    done = sum(job.outcome.state == "done" for job in jobs)
    ok = sum(job.outcome.state == "done" and job.outcome.result.ok for job in jobs)
    print(
        f"grasp preview while dragging: {done / elapsed:.0f} updates/s drawn "
        f"({ok} verified grasps), {len(jobs) - done} of {len(jobs)} stale updates dropped "
        f"(input {input_hz:.0f} Hz)"
    )
    app.scene_panel.move_cube("start", scenario.cube_start)
    assert app.wait_idle(30)


def thread_cpu_seconds(native_id: int) -> float:
    """User + system CPU time of one thread of this process (Linux /proc)."""
    fields = Path(f"/proc/self/task/{native_id}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure_tree(app, nodes: int = 10_000):
    panel = app.planner_panel
    for name, (handle, _) in panel.option_inputs.items():
        if name in LONG_PLAN:
            handle.value = LONG_PLAN[name]
    redraws_before = panel.trees.redraws
    redraw_cpu = thread_cpu_seconds(app.ticker.native_id)
    cpu, wall = time.process_time(), time.perf_counter()
    job = panel.plan()
    reached = panel.buffer.wait_for_nodes(nodes, 600)
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    redraw_cpu = thread_cpu_seconds(app.ticker.native_id) - redraw_cpu
    app.jobs.cancel()
    job.wait(60)
    redraws = panel.trees.redraws - redraws_before
    print(
        f"planning {nodes} nodes{'' if reached else ' (not reached)'}: {wall:.1f} s, "
        f"{redraws / wall:.1f} tree redraws/s (last at {panel.trees.edges_drawn} edges), "
        f"redraw loop CPU {100 * redraw_cpu / wall:.1f} %, "
        f"server process CPU {100 * cpu / wall:.0f} % of one core (planner included)"
    )
    defaults = panel.planner.PlanOptions()
    for name, (handle, _) in panel.option_inputs.items():
        handle.value = getattr(defaults, name)


def measure_memory(app, runs: int = 20):
    assert app.wait_idle(30)
    before = resident_mb()
    for seed in range(runs):
        app.planner_panel.seed_input.value = seed
        outcome = app.planner_panel.plan().wait(120)
        assert outcome is not None and outcome.state == "done", outcome
    assert app.wait_idle(30)
    print(f"resident memory: {before:.0f} MB before, {resident_mb():.0f} MB after {runs} plans")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--assets", help="model files folder (default: found as usual)")
    parser.add_argument("--no-browser", action="store_true", help="skip the page timings")
    args = parser.parse_args()
    assets = find_assets(args.assets).package_dir
    if args.no_browser:
        app, _ = measure_startup(assets, None)
        run(app)
        return
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS, headless=True
        )
        app, _ = measure_startup(assets, browser)
        run(app)
        browser.close()


def run(app):
    try:
        measure_preview_rate(app)
        measure_tree(app)
        measure_memory(app)
    finally:
        app.stop()


if __name__ == "__main__":
    main()
