"""Measure the browser workbench: panels, an idle tab's CPU, previews, cancel, kills, memory.

    python examples/measure_ui.py [--assets DIR] [--no-browser] [--rounds 5] [--runs 20]
        [--plan-seconds 60] [--idle-tab-query QUERY] [--only MEASURE ...]

    python examples/measure_ui.py --only panel-beside-a-tab --rounds 3 --plan-seconds 60
    python examples/measure_ui.py --only idle-tab --rounds 3 --idle-tab-query '?fixedDpr=0.5'

Prints, for the default scenario (medians over `--rounds`, with the range):

- time from opening a new tab (headless Chromium, /usr/bin/chromium) to its panel, on an
  idle server and during a long plan (options with no way over the wall, 30 s limit), in
  interleaved rounds so that the machine's other load weighs on both alike;
- the same with a first tab open and rendering beside the new one (it draws the growing
  trees during the plan), during a `--plan-seconds` plan against idle: what a user who
  opens a second tab sees (issue 24);
- the CPU that one open tab takes while nothing changes (the server idle, the scene
  loaded): viser redraws it once a second, and a software-rendered frame is what the
  worker beside the browser goes without;
- grasp-preview rate while "dragging" the start cube (updates sent at 120 Hz through the
  same handler as the gizmo, for 3 s): IK solves drawn per second, and updates dropped;
- what the server process does while the worker plans: its CPU, the tree redraws a
  second and the edges they send;
- how long a cancel takes to stop a plan in the worker (cancel to the job's end);
- a worker killed with SIGKILL mid-plan: time until the page says so, and how long the
  next Plan takes (the fresh worker included) and whether it finds its path;
- threads and resident memory of the server and of the worker before and after `--runs`
  recorded Run all in a row.

Numbers depend on the machine; with software WebGL the browser competes with the server
and the worker for the CPU.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

PROJECT = Path(__file__).resolve().parent.parent
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
    "--disable-sync",
]
WAIT = 600.0
"""The bound on every wait, which only a hang reaches (on a loaded shared machine the
worker, which yields the CPU to everything else, may grow a tree slowly)."""
MEASURES = (
    "panel",
    "panel-beside-a-tab",
    "idle-tab",
    "previews",
    "server",
    "cancel",
    "killed-worker",
    "recorded-runs",
)
"""What `--only` may choose (default: all of them)."""
LONG_PLAN = {"lift": 0.0, "margin_xy": 0.3, "time_limit": 30.0, "max_iterations": 10**7}


def resident_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def threads(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/task"))


def spread(values) -> str:
    return f"{statistics.median(values):.2f} s (range {min(values):.2f}-{max(values):.2f})"


def set_options(app, values: dict) -> None:
    from workbench.planner import CarryOptions
    from workbench.task import TaskOptions

    defaults = {**vars(CarryOptions()), "time_limit": TaskOptions().time_limit}
    for name in app.planner_panel.option_inputs:  # set_option: the angles shown in degrees
        app.planner_panel.set_option(name, values.get(name, defaults[name]))


def long_plan(app):
    """Start a plan that only ends when cancelled (or at 30 s); returns it once it grows."""
    set_options(app, LONG_PLAN)
    ticket = app.planner_panel.plan()
    set_options(app, {})
    assert app.planner_panel.buffer.wait_for_nodes(50, WAIT), "the long plan does not grow"
    return ticket


def stop(app, ticket) -> None:
    app.runner.cancel()
    ticket.wait(60)
    assert app.wait_idle(60)


def measure_time_to_panel(app, browser, rounds: int) -> None:
    open_tab(app, browser)  # the browser's first tab is slower
    idle, planning = [], []
    for _ in range(rounds):
        idle.append(open_tab(app, browser))
        ticket = long_plan(app)
        planning.append(open_tab(app, browser))
        assert app.runner.running == "plan", "the plan ended before the tab had its panel"
        stop(app, ticket)
    ratio = statistics.median(planning) / statistics.median(idle)
    print(f"time to panel, new tab, idle server:  {spread(idle)}")
    print(f"time to panel, new tab, during a plan: {spread(planning)} ({ratio:.2f}x idle)")


def measure_time_to_panel_beside_a_tab(app, browser, rounds: int, plan_seconds: float) -> None:
    """A new tab's seconds to its panel's text while a first tab is open (and, during the
    plan, drawing the trees), idle server against a `plan_seconds` plan, interleaved."""
    with tab(app, browser):  # the first tab, open and rendering throughout
        open_tab(app, browser)  # the browser's second tab is slower
        idle, planning = [], []
        for _ in range(rounds):
            idle.append(open_tab(app, browser))
            set_options(app, {**LONG_PLAN, "time_limit": plan_seconds})
            ticket = app.planner_panel.plan()
            set_options(app, {})
            # The plan stage has begun (with a tab rendering beside it, the worker, which
            # yields the CPU, may grow its trees slowly: that is the point of the page).
            assert app.state.wait_for(lambda s: s.stage == "plan", WAIT), "no plan runs"
            planning.append(open_tab(app, browser))
            assert app.runner.running == "plan", "the plan ended before the tab had its panel"
            stop(app, ticket)
    ratio = statistics.median(planning) / statistics.median(idle)
    print(f"time to panel beside a rendering tab, idle server:  {spread(idle)}")
    print(
        f"time to panel beside a rendering tab, during a {plan_seconds:g} s plan: "
        f"{spread(planning)} ({ratio:.2f}x idle)"
    )


@contextlib.contextmanager
def tab(app, browser, query: str = "") -> Iterator[float]:
    """A new tab open on the page (its address followed by `query`) while inside; yields
    the seconds from opening it to its panel's text visible."""
    from playwright.sync_api import expect

    context = browser.new_context(viewport={"width": 1280, "height": 800})
    try:
        page = context.new_page()
        started = time.perf_counter()
        page.goto(app.url + query)
        expect(page.get_by_text("Start cube")).to_be_visible(timeout=WAIT * 1000)
        yield time.perf_counter() - started
    finally:
        context.close()


def open_tab(app, browser) -> float:
    """Seconds from opening a new tab to its panel's text visible (the tab is closed)."""
    with tab(app, browser) as seconds:
        return seconds


def chromium_cpu_seconds() -> float:
    """CPU seconds used so far by this machine's Chromium processes (from /proc)."""
    ticks = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            if "chrom" not in Path(f"/proc/{pid}/comm").read_text():
                continue
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:  # ended meanwhile
            continue
        total += (int(fields[11]) + int(fields[12])) / ticks
    return total


def measure_idle_tab(app, browser, rounds: int, query: str = "", seconds: float = 10.0) -> None:
    """Chromium's CPU, in % of a core, over `seconds` with one tab open on the idle server
    (at the page's address followed by `query`), once its scene has loaded (the first 20
    s), in `rounds` windows."""
    with tab(app, browser, query):
        time.sleep(20.0)  # the meshes arrive and the scene fades in
        shares = []
        for _ in range(rounds):
            used, started = chromium_cpu_seconds(), time.perf_counter()
            time.sleep(seconds)
            shares.append(100 * (chromium_cpu_seconds() - used) / (time.perf_counter() - started))
        median, low, high = statistics.median(shares), min(shares), max(shares)
        print(
            f"one idle tab{' at ' + query if query else ''}: Chromium uses {median:.0f}% of a "
            f"core (range {low:.0f}-{high:.0f}%)"
        )


def measure_preview_rate(app, seconds: float = 3.0, input_hz: float = 120.0) -> None:
    from workbench.scenario import Placement

    assert app.wait_idle(30)
    scenario = app.state.snapshot().scenario
    x0, y0, _ = scenario.cube_start.xyz
    jobs = []
    pace = threading.Event()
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
        pace.wait(1.0 / input_hz)  # the pace of a mouse, not a wait for a result
    assert app.wait_idle(30)
    elapsed = time.monotonic() - started
    done = sum(job.outcome.state == "done" for job in jobs)
    ok = sum(job.outcome.state == "done" and job.outcome.result.ok for job in jobs)
    print(
        f"grasp previews while dragging: {done / elapsed:.0f} a second drawn "
        f"({ok} verified grasps), {len(jobs) - done} of {len(jobs)} stale updates dropped "
        f"(input {input_hz:.0f} Hz)"
    )
    app.scene_panel.move_cube("start", scenario.cube_start)
    assert app.wait_idle(30)


def measure_server_during_plan(app, seconds: float = 5.0) -> None:
    trees = app.planner_panel.trees
    ticket = long_plan(app)
    redraws, sent = trees.redraws, trees.edges_sent
    cpu, wall = time.process_time(), time.perf_counter()
    pace = threading.Event()
    pace.wait(seconds)  # a plan of `seconds`, watched
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    nodes = app.planner_panel.buffer.node_count
    redraws, sent = trees.redraws - redraws, trees.edges_sent - sent
    stop(app, ticket)
    print(
        f"while the worker plans ({nodes} nodes after {wall:.0f} s): server process CPU "
        f"{100 * cpu / wall:.0f} % of a core, {redraws / wall:.1f} tree redraws a second, "
        f"{sent / wall:.0f} edges sent a second"
    )


def measure_cancel(app, rounds: int) -> None:
    latencies = []
    for _ in range(rounds):
        ticket = long_plan(app)
        started = time.perf_counter()
        app.runner.cancel()
        ended = ticket.wait(60)
        latencies.append(time.perf_counter() - started)
        assert ended.state == "cancelled", ended
        assert app.wait_idle(60)
    print(
        f"cancel a plan in the worker: {1e3 * statistics.median(latencies):.0f} ms median "
        f"(range {1e3 * min(latencies):.0f}-{1e3 * max(latencies):.0f} ms, {rounds} plans)"
    )


def measure_killed_worker(app) -> None:
    worker = app.runner.worker
    killed = worker.pid
    ticket = long_plan(app)
    started = time.perf_counter()
    worker.kill()
    ended = ticket.wait(60)
    noticed = time.perf_counter() - started
    assert app.wait_idle(60)
    status = app.notifier.status.content
    started = time.perf_counter()
    again = app.planner_panel.plan().wait(120)
    took = time.perf_counter() - started
    assert app.wait_idle(60)
    plan = app.state.snapshot().plan
    print(
        f"worker {killed} killed (SIGKILL) mid-plan: the job ended '{ended.state}' "
        f"{1e3 * noticed:.0f} ms later, status line: {status!r}"
    )
    print(
        f"next Plan on the fresh worker {worker.pid}: {took:.2f} s, "
        f"{'path found' if plan is not None and plan.ok else 'no path'} "
        f"({again.stages}, {plan.message if plan is not None else again.message})"
    )


def measure_recorded_runs(app, runs: int) -> None:
    server = os.getpid()
    app.run_panel.record_checkbox.value = True
    counts, memory, outcomes = {}, {}, []
    for number in range(runs + 1):
        ended = app.run_panel.run_all().wait(600)
        assert ended is not None and ended.recording is not None, ended
        assert app.wait_idle(60)
        outcomes.append(ended)
        if number in (0, runs // 2, runs):  # after the first, half of them, all of them
            counts[number], memory[number] = threads(server), resident_mb(server)
    app.run_panel.record_checkbox.value = False
    worker = app.runner.worker.pid
    delivered = sum(ended.failed_stage is None for ended in outcomes)
    files = {ended.recording for ended in outcomes}
    print(
        f"{runs} recorded Run all after a first ({delivered} of {runs + 1} delivered, "
        f"{len(files)} files): server threads "
        + " -> ".join(f"{counts[n]}" for n in sorted(counts))
        + ", resident "
        + " -> ".join(f"{memory[n]:.0f}" for n in sorted(memory))
        + f" MB (after the first run, {runs // 2} and {runs} runs later); a fresh worker "
        f"after each recorded run ({threads(worker)} threads, {resident_mb(worker):.0f} MB now)"
    )


def main():
    from panels import WorkbenchApp
    from workbench.assets import find_assets

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--assets", help="model files folder (default: found as usual)")
    parser.add_argument("--no-browser", action="store_true", help="skip the page timings")
    parser.add_argument("--rounds", type=int, default=5, help="repetitions of each timing")
    parser.add_argument("--runs", type=int, default=20, help="recorded runs in a row")
    parser.add_argument(
        "--plan-seconds",
        type=float,
        default=60.0,
        help="the long plan's time limit beside a rendering tab (s)",
    )
    parser.add_argument(
        "--idle-tab-query",
        default="",
        help="what follows the idle tab's address, e.g. '?fixedDpr=0.5' (viser's resolution)",
    )
    parser.add_argument(
        "--only", choices=MEASURES, action="append", help="only these measures (repeatable)"
    )
    args = parser.parse_args()
    chosen = set(args.only or MEASURES)
    assets = find_assets(args.assets).package_dir
    started = time.perf_counter()
    app = WorkbenchApp(PROJECT / "assets/scenarios/default.toml", assets, port=0)
    assert app.wait_idle(60)
    print(f"server built and idle: {time.perf_counter() - started:.2f} s ({app.url})")
    try:
        pages = {"panel", "panel-beside-a-tab", "idle-tab"} & chosen
        if pages and not args.no_browser:
            from playwright.sync_api import sync_playwright

            with sync_playwright() as playwright:
                browser = playwright.chromium.launch(
                    executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS, headless=True
                )
                if "panel" in chosen:
                    measure_time_to_panel(app, browser, args.rounds)
                if "panel-beside-a-tab" in chosen:
                    measure_time_to_panel_beside_a_tab(app, browser, args.rounds, args.plan_seconds)
                if "idle-tab" in chosen:
                    measure_idle_tab(app, browser, args.rounds, args.idle_tab_query)
                browser.close()
        if "previews" in chosen:
            measure_preview_rate(app)
        if "server" in chosen:
            measure_server_during_plan(app)
        if "cancel" in chosen:
            measure_cancel(app, args.rounds)
        if "killed-worker" in chosen:
            measure_killed_worker(app)
        if "recorded-runs" in chosen:
            measure_recorded_runs(app, args.runs)
    finally:
        app.stop()


if __name__ == "__main__":
    main()
