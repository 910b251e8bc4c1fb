"""The run panel: "Run all", recording, loading and saving scenarios.

"Run all" runs every stage of the pipeline in the worker process with the planner
panel's options and seed (so Plan, Build trajectory and Simulate give the same results
one by one); its results land in the panels that show them. With "Record runs" on, the
worker records the run with `workbench.record.Recorder` into the recordings folder, and
the panel names the file. Scenarios are loaded by name from a list of the library's
folders (re-read every `LIST_REFRESH_S`, so a file deleted meanwhile leaves it), and saved
under a validated plain name, only in the library's folders (`panels.library`).

"Replan on drop" (on by default): releasing a cube's gizmo where it may rest, with both
grasps found, runs Run all at once (the scene panel calls `dropped`, as the app wired
it; the running job is cancelled first), the trees grow live, the trajectory and the
simulation follow in the worker, and once delivered the robot plays the run
(panels.motion_panel). A red cube starts nothing. The status line gives each stage's
time as it finishes.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

from panels.camera import frame_all
from panels.context import ORDER, PageContext
from panels.jobs import Job
from panels.library import ScenarioAccessError, ScenarioExists
from panels.memory import release_freed_memory
from panels.runner import Ticket
from panels.scene_edits import SceneEdits
from panels.state import Notice, Snapshot, StageInputs
from panels.widgets import failure, refused_note, set_disabled
from workbench.pipeline import STAGES
from workbench.scenario import ScenarioError, load_scenario

LIST_REFRESH_S = 2.0
"""How often the scenario list is re-read from its folders."""
NO_SCENARIOS = "(none)"
LOAD_DRAWN_S = 30.0
"""How long a load waits for the page to draw it before it frees the old robot's memory."""


class RunPanel:
    def __init__(
        self,
        context: PageContext,
        inputs: Callable[[], StageInputs],
        edits: SceneEdits,
    ):
        """`inputs`: what Run all runs on (the planner panel's options and seed);
        `edits`: where a loaded scenario is made current."""
        self.context = context
        self.inputs = inputs
        self.edits = edits
        server = context.server
        names = tuple(context.library.names()) or (NO_SCENARIOS,)
        current = context.state.snapshot().scenario.name
        self._lock = threading.Lock()
        self._library_note = f"Scenarios folder: `{context.library.save_folder}`"
        self._listed_at = time.monotonic()
        self._shown_name = current
        self._select: str | None = None
        """A name to list and select at the next tick (a scenario just saved)."""
        with server.gui.add_folder("Run", order=ORDER["Run"]):
            self.run_button = server.gui.add_button("Run all", hint=f"Runs: {', '.join(STAGES)}")
            self.replan_checkbox = server.gui.add_checkbox(
                "Replan on drop",
                True,
                hint="Releasing a cube where it may rest runs all stages at once (the running "
                "job is cancelled), and the robot plays the delivery",
            )
            self.refused = server.gui.add_markdown("")
            self.run_status = server.gui.add_markdown("")
            self.record_checkbox = server.gui.add_checkbox(
                "Record runs (.rrd)",
                False,
                hint=f"Run all writes a rerun recording into {context.recordings_dir}; the oldest "
                f"go beyond {_bounds(context.recording_budget)}",
            )
            self.recording = server.gui.add_markdown("")
            self.scenario_dropdown = server.gui.add_dropdown(
                "Scenario",
                names,
                initial_value=current if current in names else names[0],
            )
            self.load_button = server.gui.add_button("Load", disabled=names == (NO_SCENARIOS,))
            self.save_name = server.gui.add_text(
                "Save as", current, hint=f"A file name in {context.library.save_folder}"
            )
            self.save_button = server.gui.add_button("Save")
            self.overwrite_button = server.gui.add_button(
                "Overwrite", visible=False, color="red", hint="Replace the file of that name"
            )
            self.library_status = server.gui.add_markdown(self._library_note)
        self._asked: str | None = None
        """The name whose file exists, which Save asked before overwriting."""
        self.run_button.on_click(lambda _: self.run_all(play=True))
        self.load_button.on_click(lambda _: self.load(self.scenario_dropdown.value))
        self.save_button.on_click(lambda _: self.save(self.save_name.value))
        self.overwrite_button.on_click(lambda _: self.overwrite())
        self.save_name.on_update(lambda _: self._ask(None))

    # ------------------------------------------------------------------ actions

    def run_all(self, record: bool | None = None, play: bool = False) -> Ticket | None:
        """Every stage, in the worker, with the planner panel's options and seed; `play`
        (a click, a drop): the robot plays the simulation once it is delivered."""
        record = bool(self.record_checkbox.value) if record is None else record
        inputs = self.inputs()
        return self.context.runner.start(
            "run", inputs, record_to=self.context.recordings_dir if record else None, play=play
        )

    def dropped(self) -> Ticket | None:
        """A cube's gizmo was released and its grasp checked (the preview thread calls
        this): with "Replan on drop" on, Run all at once and play the delivery, unless a
        cube is red (refused, or no grasp) or the scene is refused: a refused placement
        is never used (issue 25), and nothing runs on the one before it."""
        if not self.replan_checkbox.value:
            return None
        snapshot = self.context.state.snapshot()
        previews = (snapshot.start, snapshot.goal)
        if snapshot.refused or any(preview is None or not preview.ok for preview in previews):
            return None
        return self.run_all(play=True)

    def load(self, name: str) -> Job | None:
        """Load a scenario of the library by name (in the preview thread: it builds a Scene).
        The page is busy from the click on, so Plan and Run all are off (and refused from
        code) until the new scene is built, even while the preview thread finishes
        another job first."""
        try:
            path = self.context.library.path_of(name)
        except ScenarioAccessError as error:
            self._refuse("Load", error)
            return None
        self.context.state.update(busy="load")
        job = self.context.jobs.submit(
            "load",
            lambda cancel: self._load(path),
            on_error=lambda error: self.context.notifier.error(f"Loading {name}", error),
        )
        if job.outcome is not None:  # dropped at once (the preview thread is stopping)
            self.context.state.update(busy=None)
        return job

    def _load(self, path: Path):
        self.context.state.update(busy="load")
        try:
            scenario = load_scenario(path)
            self.edits.apply_scenario(scenario, seed=int(scenario.seed), history=(), recording=None)
            frame_all(self.context.server, self.context.state.snapshot())
        finally:
            self.context.state.update(busy=None)
        self.context.state.update(notice=Notice("Loaded", str(path), notify=True))
        if self.context.renderer.wait_rendered(LOAD_DRAWN_S):  # the old robot is drawn no more:
            release_freed_memory()  # its models and meshes go back to the system
        return scenario

    def save(self, name: str, overwrite: bool = False) -> Path | None:
        """Save the current scenario as `name` in the library's save folder. A file of
        that name is not replaced unless `overwrite`: the panel asks (its Overwrite
        button) and None is returned meanwhile."""
        self._ask(None)
        snapshot = self.context.state.snapshot()
        if snapshot.refused:  # the scenario holds the last valid placement, not the drop
            self._refuse("Save", ScenarioAccessError(snapshot.refused), "placement")
            return None
        scenario = snapshot.scenario
        try:
            path = self.context.library.save(scenario, name, overwrite=overwrite)
        except ScenarioExists as exists:
            self._ask(exists.path.stem)
            self._note(f"`{exists.path}` exists: **Overwrite** replaces it, or change the name")
            return None
        except ScenarioAccessError as error:
            self._refuse("Save", error)
            return None
        except (ScenarioError, OSError) as error:
            self.context.notifier.error("Save", error)
            return None
        with self._lock:
            self._select = path.stem
        self._note(f"Saved `{path}`")
        self.context.state.update(notice=Notice("Saved", str(path), notify=True))
        return path

    def overwrite(self) -> Path | None:
        """Save over the file Save asked about (None if it asked about none)."""
        with self._lock:
            asked = self._asked
        return None if asked is None else self.save(asked, overwrite=True)

    def _ask(self, name: str | None) -> None:
        with self._lock:
            self._asked = name
        self.context.renderer.invalidate()

    def _refuse(self, action: str, error: ScenarioAccessError, reason: str = "not allowed"):
        self._note(failure(f"{action} refused", reason, str(error)))
        self.context.notifier.error(f"{action} refused", error, trace=False)

    def _note(self, text: str) -> None:
        with self._lock:
            self._library_note = text
        self.context.renderer.invalidate()

    # ------------------------------------------------------------------ drawing

    def render(self, snapshot: Snapshot) -> None:
        busy, refused = snapshot.busy is not None, snapshot.refused
        set_disabled(self.run_button, busy or bool(refused))
        set_disabled(self.save_button, busy or bool(refused))
        self.refused.content = refused_note("Run all and Save", refused)
        set_disabled(self.load_button, busy or self.scenario_dropdown.value == NO_SCENARIOS)
        self.run_status.content = _run_status(snapshot)
        recorded = f"Recorded: `{snapshot.recording}`" if snapshot.recording else ""
        if recorded and snapshot.pruned:
            recorded += f"  \n{snapshot.pruned}"
        self.recording.content = recorded
        if snapshot.scenario.name != self._shown_name:
            self._shown_name = snapshot.scenario.name
            self.save_name.value = snapshot.scenario.name
        with self._lock:
            self.library_status.content = self._library_note
            asked = self._asked
        if self.overwrite_button.visible != (asked is not None):
            self.overwrite_button.visible = asked is not None
        if asked is not None and self.overwrite_button.label != f"Overwrite {asked}.toml":
            self.overwrite_button.label = f"Overwrite {asked}.toml"
        set_disabled(self.overwrite_button, busy or bool(refused))

    def tick(self, now: float, snapshot: Snapshot) -> None:
        with self._lock:
            select, self._select = self._select, None
        if select is None and now - self._listed_at < LIST_REFRESH_S:
            return
        self._listed_at = now
        names = tuple(self.context.library.names()) or (NO_SCENARIOS,)
        if tuple(self.scenario_dropdown.options) != names:
            self.scenario_dropdown.options = names
        if select in names:
            self.scenario_dropdown.value = select
        elif self.scenario_dropdown.value not in names:
            name = snapshot.scenario.name
            self.scenario_dropdown.value = name if name in names else names[0]
        set_disabled(self.load_button, snapshot.busy is not None or names == (NO_SCENARIOS,))


def _run_status(snapshot: Snapshot) -> str:
    times = stage_times(snapshot)
    if snapshot.busy == "run":
        return f"Running: {snapshot.stage or 'starting'}...  \n{times}".rstrip()
    ended = snapshot.run
    if ended is None:
        return ""
    if times:
        times = f"  \n{times}"
    if ended.state == "failed":
        return failure("Run failed", ended.reason, ended.message) + times
    if ended.failed_stage is not None:
        stopped = f"Run stopped at the {ended.failed_stage} stage"
        return failure(stopped, ended.reason, ended.message) + times
    if ended.state == "cancelled":
        return "**Run cancelled**" + times
    return f"**Run ok**: {', '.join(ended.stages)} in {ended.seconds:.1f} s" + times


def stage_times(snapshot: Snapshot) -> str:
    """Each finished stage's time, in words: "grasp 0.02 s, plan 0.24 s"."""
    return ", ".join(f"{name} {seconds:.2f} s" for name, seconds in snapshot.stage_times)


def _bounds(budget) -> str:
    """A recording budget in words: "20 files and 500 MB"."""
    bounds = [f"{budget.count} files"] if budget.count is not None else []
    bounds += [f"{budget.megabytes:g} MB"] if budget.megabytes is not None else []
    return " and ".join(bounds) or "no bound"
