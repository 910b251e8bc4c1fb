"""The planner panel: options, Plan and Cancel, a progress bar, the live trees, the path.

The options are made from `workbench.planner.PlanOptions` itself (every int, float and
bool field, with its default), so the panel shows what the planner really takes. The
plan runs as a job in the worker; its events go to a `TreeBuffer` (the planner thread
only appends) and the redraw loop pushes the trees to the browser at `TREE_REDRAW_HZ`.
When the plan ends, the trees are redrawn from the result (the authoritative copy), the
path is drawn as a trail of translucent cubes, and the stats or the reason of the failure
are shown.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin
import trimesh

from panels.jobs import Job
from panels.tree_view import TreeBuffer, TreeView
from panels.widgets import failure, fan_out, set_disabled
from workbench import planner
from workbench.events import Event, TreeExtended
from workbench.options import OptionError

if TYPE_CHECKING:
    from panels.app import WorkbenchApp

TREE_REDRAW_HZ = 15.0
"""Highest rate at which the live trees are sent to the pages."""
TREE_EDGES_PER_S = 60_000
"""Each redraw sends whole trees: beyond this many edges a second the rate drops, so that
a 10,000-edge tree costs a page (parsing, rebuilding the line geometry) at most a few
updates a second."""
TRAIL_CUBES = 24
"""At most this many cubes along the drawn path (plus the centre line through all)."""
_LABELS = {"max_iterations": "Iteration cap", "time_limit": "Time limit (s)"}


class PlannerPanel:
    def __init__(self, app: WorkbenchApp):
        self.app = app
        server = app.server
        self.planner = planner  # the module: tests swap in a stand-in that blocks
        self.buffer = TreeBuffer()
        self.trees = TreeView(server, self.buffer)
        self._last_redraw = 0.0
        self._run_started: float | None = None
        self._run_options: Any = None
        self.option_inputs: dict[str, Any] = {}
        with server.gui.add_folder("Planner"):
            self._add_option_inputs(server)
            self.seed_input = server.gui.add_number(
                "Seed", int(app.state.snapshot().scenario.seed), min=0, step=1
            )
            self.plan_button = server.gui.add_button("Plan")
            self.cancel_button = server.gui.add_button("Cancel", disabled=True)
            self.progress = server.gui.add_progress_bar(0.0, visible=False)
            self.stats = server.gui.add_markdown("")
        self.plan_button.on_click(lambda _: self.plan())
        self.cancel_button.on_click(lambda _: self.app.jobs.cancel())
        self._trail = None
        self._trail_line = None

    def _add_option_inputs(self, server):
        with server.gui.add_folder("Options", expand_by_default=False):
            for field in dataclasses.fields(self.planner.PlanOptions):
                default = field.default
                label = _LABELS.get(field.name, field.name.replace("_", " ").capitalize())
                if isinstance(default, bool):
                    handle = server.gui.add_checkbox(label, default)
                elif isinstance(default, int):
                    handle = server.gui.add_number(label, default, min=1, step=1)
                elif isinstance(default, float):
                    step = 10 ** math.floor(math.log10(abs(default))) / 10 if default else 0.01
                    handle = server.gui.add_number(label, default, min=0.0, step=step)
                else:
                    continue  # structured fields (explicit bounds) stay at their defaults
                self.option_inputs[field.name] = (handle, type(default))

    # ------------------------------------------------------------------ state

    def options(self, **overrides):
        """The PlanOptions the inputs say, with `overrides` on top."""
        values = {name: kind(handle.value) for name, (handle, kind) in self.option_inputs.items()}
        values.update(overrides)
        return self.planner.PlanOptions(**values)

    def set_busy(self, long_job: str | None) -> None:
        set_disabled(self.plan_button, long_job is not None)
        set_disabled(self.cancel_button, long_job is None)

    def clear(self) -> None:
        """Forget the drawn plan (the cubes or the scene moved)."""
        self.buffer.reset()
        self._show_trail(None)
        self.progress.visible = False
        self.stats.content = ""

    # ------------------------------------------------------------------ planning

    def plan(self, **overrides) -> Job | None:
        """Plan from the start to the goal with the panel's options (in the worker)."""
        try:
            options = self.options(**overrides)
        except OptionError as error:  # out of its range: say which, plan nothing
            self.app.notifier.error("Planner options", error, trace=False)
            return None
        seed = int(self.seed_input.value)
        return self.app.jobs.submit(
            "plan",
            lambda cancel: self.run_plan(options, seed, cancel),
            on_done=self.show_result,
            on_error=lambda error: self.app.notifier.error("Planning failed", error),
            cancel_running=True,
        )

    def run_plan(self, options, seed: int, cancel, on_event=None):
        """The plan itself (worker thread); returns the PlanResult and stores it."""
        snapshot = self.app.state.snapshot()
        scenario = snapshot.scenario
        q_start = snapshot.start.q if snapshot.start is not None and snapshot.start.ok else None
        q_goal = snapshot.goal.q if snapshot.goal is not None and snapshot.goal.ok else None
        self.begin(options)
        self.app.notifier.info("Planning...")
        sink = fan_out(self.on_event, on_event)
        result = self.planner.plan_transport(
            snapshot.scene,
            scenario.cube_start.se3(),
            scenario.cube_goal.se3(),
            q_start,
            q_goal,
            options,
            np.random.default_rng(seed),
            on_event=sink,
            cancel=cancel,
        )
        self.app.state.update(plan=result, trajectory=None, control=None)
        return result

    def begin(self, options) -> None:
        """A plan starts (here or in the pipeline): clear the drawing, start the clock."""
        self.buffer.reset()
        self._show_trail(None)
        self._run_options = options
        self._run_started = time.monotonic()
        self.progress.value = 0.0
        self.progress.visible = True
        self.stats.content = "Planning..."

    def on_event(self, event: Event) -> None:
        """The planner's event sink: runs in the planner's thread at full speed."""
        if isinstance(event, TreeExtended):
            self.buffer.add(
                event.tree,
                event.parent_index,
                event.node_index,
                event.placement.translation,
                event.iteration,
            )

    def tick(self, now: float) -> None:
        """Redraw loop: push the trees and the progress at a bounded rate."""
        interval = max(1.0 / TREE_REDRAW_HZ, self.buffer.node_count / TREE_EDGES_PER_S)
        if now - self._last_redraw < interval:
            return
        self._last_redraw = now
        drew = self.trees.redraw()
        started, options = self._run_started, self._run_options
        if drew and started is not None and options is not None:
            fraction = max(
                self.buffer.iteration / max(1, options.max_iterations),
                (now - started) / max(1e-9, options.time_limit),
            )
            self.progress.value = float(min(99.0, 100.0 * fraction))

    def show_result(self, result) -> None:
        """Draw a PlanResult: final trees, path trail, stats or the reason it failed."""
        self._run_started = None
        self.buffer.set_segments([tree.segments() for tree in result.trees])
        self.trees.redraw()
        self.progress.value = 100.0
        self.progress.visible = False
        stats = result.stats
        figures = (
            f"{stats.nodes} nodes, {stats.iterations} iterations, {stats.ik_calls} IK calls, "
            f"{stats.seconds:.2f} s"
        )
        self.app.motion_panel.show_path(result.path if result.ok else None)
        if result.ok:
            self._show_trail(result.path)
            self.stats.content = f"**Path found**: {result.message}.  \n{figures}"
            self.app.notifier.info("Path found", result.message)
        else:
            self._show_trail(None)
            self.stats.content = (
                failure("No path", result.reason, result.message) + f".  \n{figures}"
            )
            self.app.notifier.info("No path", f"{result.reason}: {result.message}")

    def _show_trail(self, path) -> None:
        for handle in (self._trail, self._trail_line):
            if handle is not None:
                handle.remove()
        self._trail = self._trail_line = None
        if path is None or len(path) == 0:
            return
        positions = path.cube_positions
        picks = np.unique(np.linspace(0, len(path) - 1, min(len(path), TRAIL_CUBES)).astype(int))
        wxyzs = np.array([_wxyz(path.placements[i].rotation) for i in picks])
        box = trimesh.creation.box(extents=self.app.state.snapshot().scenario.cube.size)
        scene = self.app.server.scene
        self._trail = scene.add_batched_meshes_simple(
            "/plan/trail",
            box.vertices,
            box.faces,
            batched_wxyzs=wxyzs,
            batched_positions=positions[picks],
            batched_colors=(250, 200, 40),
            opacity=0.25,
            cast_shadow=False,
            receive_shadow=False,
        )
        if len(positions) > 1:
            self._trail_line = scene.add_line_segments(
                "/plan/path",
                points=np.stack([positions[:-1], positions[1:]], axis=1),
                colors=(230, 160, 0),
                thickness=4.0,
                thickness_units="screen",
            )


def _wxyz(rotation: np.ndarray) -> np.ndarray:
    return pin.Quaternion(rotation).coeffs()[[3, 0, 1, 2]]
