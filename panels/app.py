"""The workbench server: every panel on one viser server, the heavy stages in a worker.

`WorkbenchApp` builds it all in-process (tests and scripts use it directly; a script
must guard its top level with `if __name__ == "__main__":`, since the worker process is
spawned and imports the script's main module); `serve` is what `workbench serve` calls:
it builds the app, says where it serves, and blocks until interrupted. Everything the
panels draw lives at the server level (`server.scene`, `server.gui`), so every open tab
shows the same state, and a tab that closes mid-job changes nothing.

Processes and threads:
- the worker process (panels.stage_worker): Plan, Build trajectory, Simulate and Run all, one
  at a time (panels.runner), so that no tab ever waits on the planner's GIL;
- viser's threads: GUI callbacks, which only change the state or start jobs;
- the preview thread (panels.jobs): grasp previews while dragging (a few ms), obstacle
  moves, Undo and loads (each builds a Scene here, ~0.25 s);
- the worker's listener: results into the state, events into the live buffers;
- the renderer (panels.renderer): the only writer to the page, from the state.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

import viser

from panels.context import PageContext
from panels.jobs import JobRunner
from panels.library import ScenarioLibrary, default_scenarios_dir
from panels.live import LivePlan, LiveRun
from panels.motion_panel import MotionPanel
from panels.notify import Notifier
from panels.planner_panel import PlannerPanel
from panels.renderer import Renderer
from panels.run_panel import RunPanel
from panels.runner import PipelineRunner
from panels.scene_edits import SceneEdits
from panels.scene_panel import ScenePanel
from panels.state import WorkbenchState
from workbench.cases import SCENARIOS_DIR
from workbench.recordings import RecordingBudget, default_recordings_dir
from workbench.scenario import Scenario, load_scenario
from workbench.scene import Scene

log = logging.getLogger("panels")


class WorkbenchApp:
    """The whole workbench on a viser server at `host:port` (the next free port if taken:
    see `port`, `url` and `port_taken`).

    `scenario` is a Scenario, a Scene (its assets are used), or a path to a scenario file.
    `recording_budget` bounds what the recordings folder keeps (the oldest go).
    `scenario_dirs` are the folders the page may load from and save to, before the
    project's `assets/scenarios/` (listed, never written); saves go to the first, by
    default the user's scenarios folder (`panels.library.default_scenarios_dir`).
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
        recording_budget: RecordingBudget = RecordingBudget(),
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
        self.recording_budget = recording_budget
        self.library = scenario_library(scenario_dirs)
        self.state = WorkbenchState(scenario, scene)

        # The title names the robot (Baxter's page said "Nextage Workbench"), and follows
        # the robot of a scenario loaded later (`_Title`).
        self.server = viser.ViserServer(host=host, port=port, label=workbench_label(scene))
        self.requested_port = port
        self.server.gui.configure_theme(control_width="large", show_share_button=False)
        # A hemisphere light instead of viser's image-based lighting: it looks much the
        # same, and a software-rendered tab, which viser redraws once a second, then takes
        # less than half the CPU from the worker beside it (47% of a core idle against
        # 109%: examples/measure_ui.py --only idle-tab).
        self.server.scene.configure_environment_map(None)
        self.server.scene.add_light_hemisphere(
            "/hemisphere", sky_color=(255, 255, 255), ground_color=(160, 150, 140), intensity=1.5
        )
        self.notifier = Notifier(self.server, self.state)
        self.jobs = JobRunner(name="workbench-previews")
        self.renderer = Renderer(self.state)
        live_plan, live_run = LivePlan(), LiveRun()
        self.runner = PipelineRunner(
            self.state,
            self.assets_dir,
            live=[live_plan.on_event, live_run.on_event],
            budget=recording_budget,
        )
        self.runner.prepare(scenario)
        context = PageContext(
            server=self.server,
            state=self.state,
            notifier=self.notifier,
            jobs=self.jobs,
            runner=self.runner,
            renderer=self.renderer,
            live_plan=live_plan,
            live_run=live_run,
            library=self.library,
            assets_dir=self.assets_dir,
            recordings_dir=self.recordings_dir,
            recording_budget=recording_budget,
        )
        # Each panel gets what it needs of another in its constructor; `ORDER` keeps
        # their folders in reading order (the run panel is built before the scene panel,
        # which calls its `dropped`).
        self.edits = SceneEdits(context)
        self.planner_panel = PlannerPanel(context)
        self.run_panel = RunPanel(context, inputs=self.planner_panel.inputs, edits=self.edits)
        self.scene_panel = ScenePanel(context, self.edits, on_drop=self.run_panel.dropped)
        self.scene_panel.reset_view()  # the robot, the cubes, the goal in sight
        self.motion_panel = MotionPanel(context, robot=self.scene_panel.robot_view)
        # The scene after every panel's GUI: a new tab shows the panel before the meshes.
        self.scene_panel.draw_scene()
        self.motion_panel.draw_scene()
        panels = (self.scene_panel, self.planner_panel, self.motion_panel, self.run_panel)
        title = _Title(self.server, workbench_label(scene))
        self.renderer.start((self.notifier, title, *panels))
        self.edits.refresh_previews()
        log.info("workbench serving %s at %s", scenario.name, self.url)

    # ------------------------------------------------------------------ API

    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def port_taken(self) -> bool:
        """Whether the port asked for was taken (the server took the next free one)."""
        return self.requested_port not in (0, self.port)

    @property
    def url(self) -> str:
        host = self.server.get_host()
        host = "127.0.0.1" if host in ("0.0.0.0", "") else host
        return f"http://{host}:{self.port}"

    def clear_results(self) -> None:
        """Forget the stage results (and stop the job computing more of them)."""
        self.runner.cancel(discard=True)
        self.state.clear_results()

    def wait_idle(self, timeout: float | None = 60.0) -> bool:
        """Block until nothing runs (previews, worker jobs) and the page shows the result
        (tests, scripts); False on timeout."""
        return (
            self.jobs.wait_idle(timeout)
            and self.runner.wait_idle(timeout)
            and self.jobs.wait_idle(timeout)
            and self.renderer.wait_rendered(timeout)
        )

    def stop(self) -> None:
        self.renderer.stop()
        self.jobs.stop()
        self.runner.stop()
        self.motion_panel.stop()
        self.server.stop()

    def __enter__(self) -> WorkbenchApp:
        return self

    def __exit__(self, *exc_info) -> None:
        self.stop()


def scenario_library(scenario_dirs: Sequence[str | Path] = ()) -> ScenarioLibrary:
    """The page's scenarios: `scenario_dirs` (default: the user's scenarios folder), saved
    into the first, then the project's shipped ones, listed but never written."""
    folders = list(scenario_dirs) or [default_scenarios_dir()]
    return ScenarioLibrary([*folders, SCENARIOS_DIR], read_only=[SCENARIOS_DIR])


def workbench_label(scene: Scene) -> str:
    """The page's title for the scene's robot: "PR2 Workbench", "Tiago Pro Workbench"."""
    robot = scene.robot.name.replace("_", " ")
    return f"{robot.upper() if len(robot) <= 3 else robot.title()} Workbench"


class _Title:
    """Keeps the panel's label on the current scene's robot (a Load may change it)."""

    def __init__(self, server: viser.ViserServer, label: str):
        self.server = server
        self.label = label

    def render(self, snapshot) -> None:
        label = workbench_label(snapshot.scene)
        if label != self.label:
            self.label = label
            self.server.gui.set_panel_label(label)

    def tick(self, now: float, snapshot) -> None:
        """Nothing live to draw."""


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
    is printed on `console` (anything with `print`, e.g. a rich Console) if given, with a
    word when the port asked for was taken.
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
            if app.port_taken:
                console.print(f"port {port} is taken (another server?): using {app.port}")
            console.print(f"Nextage workbench at {app.url} (Ctrl-C to stop)")
            console.print(f"scenarios are saved in {app.library.save_folder}")
        (stop or threading.Event()).wait()
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
