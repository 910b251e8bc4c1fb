"""The planner panel: options, seed, Plan and Cancel, a progress bar, the live trees, the task.

The options are made from `workbench.planner.CarryOptions` itself (every int, float and
bool field, with its default and its unit) and the task plan's time limit
(`TaskOptions.time_limit`), so the panel shows what the planner really takes. Plan
runs the pipeline's grasp and plan stages in the worker process with these options and
the seed, the same way Run all does. Tree nodes stream into a `TreeBuffer`
(the worker's listener only appends) and the renderer pushes the trees to the page at
most `TREE_REDRAW_HZ`; when the plan ends the trees are redrawn from the result (the
authoritative copy), the path is drawn as a trail of translucent cubes, with the stats
or the reason it failed. Plan plans the whole task (`workbench.task`): the carry's trees
and its cube trail, and the hands' paths of the phases around it (approach, close, lift,
set down, release, retreat), so what the page shows is the motion the robot will make.
Everything drawn comes from the state: no plan, no trees.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import trimesh

from panels.context import ORDER, PageContext
from panels.rotations import wxyz
from panels.runner import JOBS, Ticket
from panels.state import Snapshot, StageInputs
from panels.tree_view import TreeView
from panels.widgets import failure, in_mm, legend, refused_note, set_disabled
from workbench import palette
from workbench.pipeline import PipelineOptions
from workbench.planner import CarryOptions
from workbench.task import TaskOptions

TREE_REDRAW_HZ = 10.0
"""Highest rate at which the live trees are sent to the pages (each redraw sends the
chunks that grew: panels.tree_view)."""
TRAIL_CUBES = 24
"""At most this many cubes along the drawn path (plus the centre line through all)."""
LABELS = {
    "max_iterations": "Most iterations",
    "time_limit": "Time limit, whole plan (s)",
    "translation_step": "Cube step (m)",
    "rotation_step": "Cube turn step (deg)",
    "joint_step": "Joint step (deg)",
    "extend_distance": "Reach per extension (m)",
    "goal_bias": "Aim at the other tree (0-1)",
    "bidirectional": "Grow from both ends",
    "lift": "Highest carry above the table (m)",
    "margin_xy": "Search room around the cubes (m)",
    "margin_yaw": "Search room in turn (deg)",
    "shortcut_attempts": "Shortcut tries",
}
"""The inputs' labels in plain words, with their units (fields not here get their name);
each input's hint names the option's field (`carry.rotation_step`: what `--set` takes)."""
TASK_INPUTS = ("time_limit",)
"""The inputs that are the task plan's options (`task.*`), not the carry's."""
DEGREES = frozenset({"rotation_step", "joint_step", "margin_yaw"})
"""Angles shown in degrees (the options hold radians)."""


class PlannerPanel:
    def __init__(self, context: PageContext):
        self.context = context
        server = context.server
        self.live = context.live_plan
        self.buffer = self.live.trees
        self.trees = TreeView(server, buffer=self.buffer)
        self._last_redraw = 0.0
        self._drawn_plan = None
        self.trail = None
        """The carried cube along the carry as drawn (batched boxes), None without a plan."""
        self._trail_line = None
        self.hand_paths: list = []
        """The hands' paths drawn, one line-segments object per phase but the carry."""
        self.option_inputs: dict = {}
        self._radians: dict[str, float] = {}
        """Each angle's value last set (radians), which its input shows in `_degrees`."""
        with server.gui.add_folder("Planner", order=ORDER["Planner"]):
            # The options in plain sight: a collapsed folder of them looks like an empty input.
            self._add_option_inputs(server)
            self.seed_input = server.gui.add_number(
                "Seed", int(context.state.snapshot().seed), min=0, step=1
            )
            self.plan_button = server.gui.add_button("Plan")
            self.refused = server.gui.add_markdown("")
            self.cancel_button = server.gui.add_button("Cancel", disabled=True)
            self.progress = server.gui.add_progress_bar(0.0, visible=False)
            self.stats = server.gui.add_markdown("")
            self.legend = server.gui.add_markdown(legend())
        self.plan_button.on_click(lambda _: self.plan())
        self.cancel_button.on_click(lambda _: self.context.runner.cancel())
        self.seed_input.on_update(lambda _: context.state.update(seed=int(self.seed_input.value)))

    def _add_option_inputs(self, server):
        carry = [("carry", field) for field in dataclasses.fields(CarryOptions)]
        task = [("task", f) for f in dataclasses.fields(TaskOptions) if f.name in TASK_INPUTS]
        for group, field in [carry[0], *task, *carry[1:]]:  # the two bounds side by side
            default = field.default
            label = LABELS.get(field.name, field.name.replace("_", " ").capitalize())
            hint = f"{group}.{field.name}"
            if isinstance(default, bool):
                handle = server.gui.add_checkbox(label, default, hint=hint)
            elif isinstance(default, int):
                handle = server.gui.add_number(label, default, min=1, step=1, hint=hint)
            elif isinstance(default, float):
                if field.name in DEGREES:
                    self._radians[field.name] = default
                    default = _degrees(default)
                step = 10 ** math.floor(math.log10(abs(default))) / 10 if default else 0.01
                handle = server.gui.add_number(label, default, min=0.0, step=step, hint=hint)
            else:
                continue  # structured fields (explicit bounds) stay at their defaults
            self.option_inputs[field.name] = (handle, type(default))

    def option_value(self, name: str):
        """What input `name` says, in the option's own unit (radians for the angles: the
        very value set, while the input still shows it, else its degrees converted)."""
        handle, kind = self.option_inputs[name]
        value = kind(handle.value)
        if name not in DEGREES:
            return value
        radians = self._radians[name]
        return radians if value == _degrees(radians) else math.radians(value)

    def set_option(self, name: str, value) -> None:
        """Set input `name` from a value in the option's own unit."""
        handle, _ = self.option_inputs[name]
        if name in DEGREES:
            self._radians[name] = value
            value = _degrees(value)
        handle.value = value

    # ------------------------------------------------------------------ actions

    def options(self, **overrides) -> PipelineOptions:
        """The options the inputs say (the carry's, the task plan's time limit), with
        `overrides` on top."""
        values = {name: self.option_value(name) for name in self.option_inputs}
        values.update(overrides)
        task = TaskOptions(**{name: values.pop(name) for name in TASK_INPUTS})
        return PipelineOptions(carry=CarryOptions(**values), task=task)

    def inputs(self, **overrides) -> StageInputs:
        """What Plan and Run all run on: the scenario, the panel's options, the seed."""
        snapshot = self.context.state.snapshot()
        return StageInputs(snapshot.scenario, self.options(**overrides), snapshot.seed)

    def plan(self, **overrides) -> Ticket | None:
        """Plan from the start to the goal (the grasp and plan stages, in the worker)."""
        return self.context.runner.start("plan", self.inputs(**overrides))

    # ------------------------------------------------------------------ drawing

    def render(self, snapshot: Snapshot) -> None:
        busy = snapshot.busy is not None
        set_disabled(self.plan_button, busy or bool(snapshot.refused))
        self.refused.content = refused_note("Plan", snapshot.refused)
        set_disabled(self.cancel_button, snapshot.busy not in JOBS)
        if int(self.seed_input.value) != snapshot.seed:
            self.seed_input.value = snapshot.seed
        planning = snapshot.stage == "plan"
        self.progress.visible = planning
        plan = snapshot.plan
        if plan is not self._drawn_plan:
            self._drawn_plan = plan
            carry = plan.carry if plan is not None else None
            if carry is not None:
                self.buffer.set_segments([tree.segments() for tree in carry.trees])
            ok = plan is not None and plan.ok
            self._show_trail(plan.phase("carry").path if ok else None, snapshot)
            self._show_hands(plan if ok else None, snapshot)
        if plan is None and not planning and self.buffer.node_count:
            self.buffer.reset()
        if not planning:  # a result or a clear: draw it now, not at the next live redraw
            self.trees.redraw()
        self.stats.content = in_mm(_stats(snapshot))

    def tick(self, now: float, snapshot: Snapshot) -> None:
        """Push the trees and the progress at a bounded rate."""
        if now - self._last_redraw < 1.0 / TREE_REDRAW_HZ:
            return
        self._last_redraw = now
        self.trees.redraw()
        (started, attempt), inputs = self.live.progress(), snapshot.inputs
        if snapshot.stage == "plan" and started is not None and inputs is not None:
            carry, task = inputs.options.carry, inputs.options.task
            fraction = max(
                self.buffer.iteration / max(1, carry.max_iterations),
                (now - started) / max(1e-9, task.time_limit),
            )
            self.progress.value = float(min(99.0, 100.0 * fraction))
            self.stats.content = _planning(attempt, task, now - started)

    def _show_hands(self, plan, snapshot: Snapshot) -> None:
        """The hands' paths (left and right) of each phase of the task but the carry."""
        for handle in self.hand_paths:
            handle.remove()
        self.hand_paths = []
        if plan is None:
            return
        scene = snapshot.scene
        for phase in plan.phases:
            if phase.name == "carry" or len(phase.path) < 2:
                continue
            hands = np.array(
                [[h.translation for h in scene.hand_placements(q)] for q in phase.path.q]
            )
            segments = np.concatenate(
                [np.stack([hands[:-1, side], hands[1:, side]], axis=1) for side in (0, 1)]
            )
            self.hand_paths.append(
                self.context.server.scene.add_line_segments(
                    f"/plan/hands/{phase.name}",
                    points=segments,
                    colors=palette.PHASES.get(phase.name, palette.CARRIED),
                    thickness=3.0,
                    thickness_units="screen",
                )
            )

    def _show_trail(self, path, snapshot: Snapshot) -> None:
        for handle in (self.trail, self._trail_line):
            if handle is not None:
                handle.remove()
        self.trail = self._trail_line = None
        if path is None or len(path) == 0:
            return
        positions = path.cube_positions
        picks = np.unique(np.linspace(0, len(path) - 1, min(len(path), TRAIL_CUBES)).astype(int))
        wxyzs = wxyz(np.array([path.placements[i].rotation for i in picks]))
        box = trimesh.creation.box(extents=snapshot.scenario.cube.size)
        scene = self.context.server.scene
        self.trail = scene.add_batched_meshes_simple(
            "/plan/trail",
            box.vertices,
            box.faces,
            batched_wxyzs=wxyzs,
            batched_positions=positions[picks],
            batched_colors=palette.CARRIED,
            opacity=0.25,
            cast_shadow=False,
            receive_shadow=False,
        )
        if len(positions) > 1:
            self._trail_line = scene.add_line_segments(
                "/plan/path",
                points=np.stack([positions[:-1], positions[1:]], axis=1),
                colors=palette.CARRIED,
                thickness=4.0,
                thickness_units="screen",
            )


def _stats(snapshot: Snapshot) -> str:
    """The planner panel's text: what runs, the plan's figures, or why there is none."""
    if snapshot.stage == "plan":
        return "Planning..."
    plan = snapshot.plan
    if plan is not None:
        figures = f"{'planned' if plan.ok else 'gave up'} after {plan.seconds:.2f} s"
        if plan.carry is not None:
            stats = plan.carry.stats
            figures += (
                f"; carry: {stats.nodes} nodes, {stats.iterations} iterations, "
                f"{stats.ik_calls} IK calls"
            )
        phases = ", ".join(f"{p.name} ({p.message})" for p in plan.phases if p.name != "carry")
        if plan.ok:
            return f"**Task planned**: {plan.message}.  \n{figures}.  \n{phases}"
        return failure("No task plan", plan.reason, plan.message) + f".  \n{figures}"
    if snapshot.failure is not None and snapshot.failure.stage == "grasp":
        return failure("No task plan", snapshot.failure.reason, snapshot.failure.message)
    if snapshot.busy in ("plan", "run") and snapshot.stage == "grasp":
        return "Checking the grasps..."
    return ""


def _planning(attempt: int, options: TaskOptions, elapsed: float) -> str:
    """The planner panel's line while a plan runs: the phase, the carry attempt, the time
    left of the plan's time limit (which bounds the whole task plan)."""
    left = max(0.0, options.time_limit - elapsed)
    attempts = options.carry_attempts
    what = (
        "the ends (grasps, approach)" if not attempt else f"carry attempt {attempt} of {attempts}"
    )
    return f"**Planning**: {what}; {left:.1f} s of the {options.time_limit:g} s limit left"


def _degrees(radians: float) -> float:
    """An angle as its input shows it: degrees to 6 places."""
    return round(math.degrees(radians), 6)
