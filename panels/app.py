"""The workbench server: every panel on one viser server, one job worker, one redraw loop.

`WorkbenchApp` builds it all in-process (tests and scripts use it directly); `serve` is
what `workbench serve` calls: it builds the app, reports it ready, and blocks until
interrupted. Everything the panels draw lives at the server level (`server.scene`,
`server.gui`), so every open tab shows the same state, and a tab that closes mid-job
changes nothing for the server or the others.

Threads: viser's own (callbacks), the job worker (grasp previews, scene rebuilds, plans,
trajectories, simulations, runs: one at a time, `panels.jobs`), and the redraw loop
(`panels.ticker`). The shared scenario, scene and results are in `WorkbenchState`.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import viser

from panels.jobs import JobRunner
from panels.library import ScenarioLibrary
from panels.motion_panel import MotionPanel
from panels.notify import Notifier
from panels.planner_panel import PlannerPanel
from panels.run_panel import RunPanel
from panels.scene_panel import ScenePanel
from panels.state import WorkbenchState
from panels.ticker import Ticker
from workbench.cases import SCENARIOS_DIR
from workbench.record import default_recordings_dir
from workbench.scenario import Scenario, load_scenario
from workbench.scene import Scene

log = logging.getLogger("panels")

LONG_JOBS = ("plan", "trajectory", "simulate", "run", "load")
"""Jobs during which the buttons that start another are disabled (grasp previews and
scene rebuilds are short and do not count)."""


class WorkbenchApp:
    """The whole workbench on a viser server at `host:port` (the next free port if taken:
    see `port` / `url`).

    `scenario` is a Scenario, a Scene (its assets are used), or a path to a scenario file.
    `scenario_dirs` are the folders the page may load from and save to, before the
    project's `assets/scenarios/` (saves go to the first).
    """

    def __init__(
        self,
        scenario: Scenario | Scene | str | Path,
        assets_dir: str | Path | None = None,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        scenario_dirs: Sequence[str | Path] = (),
        recordings_dir: str | Path | None = None,
    ):
        if isinstance(scenario, Scene):
            scene = scenario
            scenario = scene.scenario
            assets_dir = scene.package_dir
        else:
            if not isinstance(scenario, Scenario):
                scenario = load_scenario(scenario)
            if assets_dir is None:
                from workbench.assets import find_assets

                assets_dir = find_assets().package_dir
            scene = Scene(scenario, assets_dir)
        self.assets_dir = Path(assets_dir)
        self.recordings_dir = Path(recordings_dir or default_recordings_dir())
        self.library = ScenarioLibrary([*scenario_dirs, SCENARIOS_DIR])
        self.state = WorkbenchState(scenario, scene)

        self.server = viser.ViserServer(host=host, port=port, label="Nextage Workbench")
        self.server.gui.configure_theme(control_width="large", show_share_button=False)
        # Looking at the middle of the cube's start and goal from the front right, above.
        middle = (np.array(scenario.cube_start.xyz) + scenario.cube_goal.xyz) / 2
        look_at = middle + np.array([0.0, 0.0, 0.05])
        self.server.initial_camera.look_at = tuple(look_at)
        self.server.initial_camera.position = tuple(look_at + np.array([1.14, -1.09, 0.62]))
        self.notifier = Notifier(self.server)
        self.jobs = JobRunner(on_change=self._jobs_changed, name="workbench-jobs")
        self.scene_panel = ScenePanel(self)
        self.planner_panel = PlannerPanel(self)
        self.motion_panel = MotionPanel(self)
        self.run_panel = RunPanel(self)
        self.ticker = Ticker([self.planner_panel.tick, self.motion_panel.tick])
        self.scene_panel.refresh_previews()
        log.info("workbench serving %s at %s", scenario.name, self.url)

    # ------------------------------------------------------------------ API

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        host = self.server.get_host()
        host = "127.0.0.1" if host in ("0.0.0.0", "") else host
        return f"http://{host}:{self.port}"

    def clear_results(self) -> None:
        """The cubes or the scene moved: the plan and what followed no longer apply."""
        self.state.clear_results()
        self.planner_panel.clear()
        self.motion_panel.clear()

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Block until the job worker has nothing to do (tests, scripts)."""
        return self.jobs.wait_idle(timeout)

    def stop(self) -> None:
        self.ticker.stop()
        self.jobs.stop()
        self.motion_panel.stop()
        self.server.stop()

    def __enter__(self) -> WorkbenchApp:
        return self

    def __exit__(self, *exc_info) -> None:
        self.stop()

    # ------------------------------------------------------------------ internals

    def _jobs_changed(self, key: str | None) -> None:
        long_job = key if key in LONG_JOBS else None
        for panel in (self.planner_panel, self.motion_panel, self.run_panel):
            panel.set_busy(long_job)


def serve(
    scenario_path: str | Path,
    assets_dir: str | Path | None = None,
    host: str = "127.0.0.1",
    port: int = 8080,
    scenario_dirs: Sequence[str | Path] = (),
    ready: Callable[[WorkbenchApp], None] | None = None,
    stop: threading.Event | None = None,
    recordings_dir: str | Path | None = None,
    scenarios_dir: str | Path | None = None,
    console=None,
) -> None:
    """Serve the workbench until Ctrl-C (or until `stop` is set).

    `scenarios_dir` (the CLI's --scenarios-dir) goes before `scenario_dirs`. `ready(app)`
    is called once the page can be opened (`app.url`, `app.port`); without it, the address
    is printed on `console` (anything with `print`, e.g. a rich Console) if given.
    """
    folders = [scenarios_dir] if scenarios_dir is not None else []
    app = WorkbenchApp(
        scenario_path,
        assets_dir,
        host=host,
        port=port,
        scenario_dirs=[*folders, *scenario_dirs],
        recordings_dir=recordings_dir,
    )
    try:
        if ready is not None:
            ready(app)
        elif console is not None:
            console.print(f"Nextage workbench at {app.url} (Ctrl-C to stop)")
        (stop or threading.Event()).wait()
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
