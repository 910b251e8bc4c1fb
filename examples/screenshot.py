"""Take the README's screenshot: the page after Run all, the whole task drawn.

    python examples/screenshot.py [SCENARIO] [--out assets/screenshots/workbench.png]
                                  [--at SECONDS] [--seed N] [--time-limit SECONDS]

Starts the workbench on a free port (loopback), runs every stage in its worker, shows the
simulated run at `--at` seconds (the robot and the cube where they were then; the trees,
the carry's trail and the hands' paths of the other phases as planned), and saves a
1280x800 screenshot taken by headless Chromium (Debian's, /usr/bin/chromium). With
software WebGL the robot's meshes take some seconds to appear: the script waits until two
screenshots a second apart are the same.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import time
from pathlib import Path

import numpy as np
from PIL import Image
from playwright.sync_api import Error as PlaywrightError
from playwright.sync_api import sync_playwright

from panels import WorkbenchApp
from workbench.assets import ensure_assets
from workbench.cases import scenario_path
from workbench.scenario import load_scenario
from workbench.scene import Scene

PROJECT = Path(__file__).resolve().parent.parent
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking"]
VIEWPORT = {"width": 1280, "height": 800}


def main(
    scenario_name: str, out: Path, at: float, seed: int | None, time_limit: float | None
) -> None:
    scenario = load_scenario(scenario_path(scenario_name, PROJECT / "assets" / "scenarios"))
    app = WorkbenchApp(Scene(scenario, ensure_assets().package_dir), port=0)
    try:
        if seed is not None:
            app.planner_panel.seed_input.value = seed
        if time_limit is not None:
            app.planner_panel.set_option("time_limit", time_limit)
        ended = app.run_panel.run_all(record=False).wait(600)
        print(f"run all: {ended.state} {getattr(ended, 'reason', '')}")
        app.wait_idle(60)
        motion = app.motion_panel
        if "simulation" not in motion.timelines:  # the plan (or a later stage) failed
            snapshot = app.state.snapshot()
            failed = next(
                (r for r in (snapshot.plan, snapshot.trajectory) if r is not None and not r.ok),
                None,
            )
            why = f"{failed.reason}: {failed.message}" if failed is not None else ended.state
            raise SystemExit(
                f"Run all did not simulate ({why}); nothing written. On a busy machine, "
                "try --time-limit 30."
            )
        motion.source.value = "simulation"
        motion.time_slider.value = min(at, motion.timelines["simulation"].duration)
        app.renderer.invalidate()
        app.wait_idle(60)
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(
                executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS, headless=True
            )
            page = browser.new_context(viewport=VIEWPORT).new_page()
            page.goto(app.url)
            page.get_by_text("Start cube").wait_for(timeout=60_000)
            notice = page.get_by_text("Software WebGL rendering detected")
            with contextlib.suppress(PlaywrightError):  # only shown without a GPU
                notice.wait_for(timeout=20_000)
                page.locator(".mantine-Notification-root", has=notice).locator("button").click()
            last, deadline = None, time.monotonic() + 120
            while time.monotonic() < deadline:
                time.sleep(1.0)  # a second between two looks at a page that keeps drawing
                frame = np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB"))
                if last is not None and np.abs(frame.astype(int) - last).max() < 8:
                    break
                last = frame.astype(int)
            out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(out))
            browser.close()
        print(f"wrote {out}")
    finally:
        app.stop()


if __name__ == "__main__":  # the page's worker is a spawned process: guard the top level
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default="default")
    parser.add_argument("--out", type=Path, default=PROJECT / "assets/screenshots/workbench.png")
    parser.add_argument("--at", type=float, default=8.0, help="simulated time shown (s)")
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument(
        "--time-limit", type=float, default=None, help="the whole plan's limit (s; default 10)"
    )
    args = parser.parse_args()
    main(args.scenario, args.out, args.at, args.seed, args.time_limit)
