"""The run panel: "Run all", loading and saving scenarios, recording.

"Run all" runs `workbench.pipeline.run_pipeline` (grasp, plan, trajectory, control: the
stages it has) as one job, its events routed to the panels that draw them, so a run looks
the same as doing each step by hand. Scenarios are loaded by name from a dropdown and
saved under a validated plain name, only in the library's folders (`panels.library`).
The recording toggle adds `workbench.record.Recorder` as one more event sink, when that
module is there, and shows the file it wrote.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import TYPE_CHECKING

from panels.jobs import Job
from panels.library import ScenarioAccessError
from panels.state import GraspPreview, Snapshot
from panels.widgets import failure, fan_out, set_disabled
from workbench.events import Event, StageFinished, StageStarted, TreeExtended
from workbench.options import OptionError
from workbench.pipeline import STAGES, PipelineOptions, run_pipeline
from workbench.record import Recorder, RecorderOptions
from workbench.scenario import ScenarioError
from workbench.scene import Scene

if TYPE_CHECKING:
    from panels.app import WorkbenchApp


class RunPanel:
    def __init__(self, app: WorkbenchApp):
        self.app = app
        server = app.server
        self._long_job: str | None = None
        names = app.library.names()
        current = app.state.snapshot().scenario.name
        with server.gui.add_folder("Run"):
            self.run_button = server.gui.add_button("Run all", hint=f"Runs: {', '.join(STAGES)}")
            self.run_status = server.gui.add_markdown("")
            self.record_checkbox = server.gui.add_checkbox(
                "Record runs (.rrd)",
                False,
                hint=f"Run all writes a rerun recording into {app.recordings_dir}",
            )
            self.recording = server.gui.add_markdown("")
            self.scenario_dropdown = server.gui.add_dropdown(
                "Scenario",
                tuple(names) or ("(none)",),
                initial_value=current if current in names else (names[0] if names else "(none)"),
            )
            self.load_button = server.gui.add_button("Load", disabled=not names)
            self.save_name = server.gui.add_text("Save as", current)
            self.save_button = server.gui.add_button("Save")
            self.library_status = server.gui.add_markdown(
                f"Scenarios folder: `{app.library.save_folder}`"
            )
        self.run_button.on_click(lambda _: self.run_all())
        self.load_button.on_click(lambda _: self.load(self.scenario_dropdown.value))
        self.save_button.on_click(lambda _: self.save(self.save_name.value))

    def set_busy(self, long_job: str | None) -> None:
        self._long_job = long_job
        busy = long_job is not None
        set_disabled(self.run_button, busy)
        set_disabled(self.load_button, busy or not self.app.library.names())
        set_disabled(self.save_button, busy)

    # ------------------------------------------------------------------ run all

    def run_all(self) -> Job | None:
        planner = self.app.planner_panel
        try:
            options = PipelineOptions(plan=planner.options())
        except OptionError as error:  # out of its range: say which, run nothing
            self.app.notifier.error("Run all", error, trace=False)
            return None
        seed = int(planner.seed_input.value)
        record = bool(self.record_checkbox.value)
        return self.app.jobs.submit(
            "run",
            lambda cancel: self.run_pipeline(options, seed, cancel, record),
            on_done=self.show_report,
            on_error=lambda error: self.app.notifier.error("Run all", error),
            cancel_running=True,
        )

    def run_pipeline(self, options, seed: int, cancel: threading.Event, record: bool = False):
        snapshot = self.app.state.snapshot()
        self.app.clear_results()
        self.run_status.content = "Running..."
        router = _Router(self.app, options)
        recorder = self._recorder(snapshot, seed) if record else None
        try:
            report = run_pipeline(
                snapshot.scene,
                STAGES,
                options,
                seed,
                on_event=fan_out(router, recorder),
                cancel=cancel,
            )
        finally:
            written = recorder.close() if recorder is not None else None
        if written is not None:
            self.app.state.update(recording=str(written))
        return report

    def _recorder(self, snapshot: Snapshot, seed: int):
        options = RecorderOptions(directory=self.app.recordings_dir)
        return Recorder(snapshot.scene, seed=seed, options=options)

    def show_report(self, report) -> None:
        if report.ok:
            self.run_status.content = (
                f"**Run ok**: {', '.join(report.stages)} in {report.seconds:.1f} s"
            )
        else:
            stage = report.failed_stage
            result = report.results.get(stage)
            message = result.message if result is not None else "not run"
            self.run_status.content = failure(f"Run stopped at {stage}", report.reason, message)
        recording = self.app.state.snapshot().recording
        if recording:
            self.recording.content = f"Recorded: `{recording}`"

    # ------------------------------------------------------------------ scenarios

    def load(self, name: str) -> Job | None:
        """Load a scenario of the library by name (in the worker: it builds a Scene)."""
        try:
            path = self.app.library.path_of(name)
        except ScenarioAccessError as error:
            self._refuse("Load", error)
            return None
        return self.app.jobs.submit(
            "load",
            lambda cancel: self._load(path),
            on_error=lambda error: self.app.notifier.error(f"Loading {name}", error),
            cancel_running=True,
        )

    def _load(self, path: Path):
        from workbench.scenario import load_scenario

        scenario = load_scenario(path)
        scene = Scene(scenario, self.app.assets_dir)
        self.app.state.update(scenario=scenario, scene=scene, start=None, goal=None)
        self.app.clear_results()
        self.app.scene_panel.show(scenario, scene)
        self.app.planner_panel.seed_input.value = int(scenario.seed)
        self.save_name.value = scenario.name
        self.app.scene_panel.refresh_previews()
        self.app.notifier.info("Loaded", str(path), notify=True)
        return scenario

    def save(self, name: str) -> Path | None:
        """Save the current scenario as `name` in the library's save folder."""
        scenario = self.app.state.snapshot().scenario
        try:
            path = self.app.library.save(scenario, name)
        except ScenarioAccessError as error:
            self._refuse("Save", error)
            return None
        except (ScenarioError, OSError) as error:
            self.app.notifier.error("Save", error)
            return None
        names = self.app.library.names()
        self.scenario_dropdown.options = tuple(names)
        self.scenario_dropdown.value = path.stem
        set_disabled(self.load_button, self._long_job is not None)
        self.library_status.content = f"Saved `{path}`"
        self.app.notifier.info("Saved", str(path), notify=True)
        return path

    def _refuse(self, action: str, error: ScenarioAccessError):
        self.library_status.content = failure(f"{action} refused", "not allowed", str(error))
        self.app.notifier.error(f"{action} refused", error, trace=False)


class _Router:
    """Sends the pipeline's events to the panels that draw them (the worker's thread)."""

    def __init__(self, app: WorkbenchApp, options):
        self.app = app
        self.options = options

    def __call__(self, event: Event) -> None:
        app = self.app
        if isinstance(event, TreeExtended):
            app.planner_panel.on_event(event)
        elif isinstance(event, StageStarted):
            app.run_panel.run_status.content = f"Running: {event.name}..."
            if event.name == "plan":
                app.planner_panel.begin(self.options.plan)
            elif event.name == "control":
                app.motion_panel.begin_simulation()
        elif isinstance(event, StageFinished):
            self._finished(event.name, event.result)
        else:
            app.motion_panel.on_event(event)

    def _finished(self, name: str, result) -> None:
        app = self.app
        if name == "grasp":
            for which in ("start", "goal"):
                grasp = getattr(result, which, None)
                if grasp is None:
                    continue
                placement = getattr(app.state.snapshot().scenario, f"cube_{which}")
                preview = GraspPreview(
                    placement, grasp.ok, grasp.reason, grasp.message, grasp.q, grasp.seconds
                )
                app.state.update(**{which: preview})
                app.scene_panel.show_preview(which, preview)
        elif name == "plan":
            app.state.update(plan=result)
            app.planner_panel.show_result(result)
        elif name == "trajectory":
            app.state.update(trajectory=result)
            app.motion_panel.show_trajectory(result)
        elif name == "control":
            app.state.update(control=result)
            app.motion_panel.show_control(result)
