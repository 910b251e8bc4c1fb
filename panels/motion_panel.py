"""The trajectory and simulation panel: build, simulate, scrub, plot, judge.

"Build trajectory" and "Simulate" ask the worker for the next stages of the run that
made the plan (the same options, seed and random generator: the same results as Run
all). While the simulation runs, a progress bar follows it; the robot is not drawn
moving meanwhile (see `PROGRESS_HZ`). A time slider with play/pause and speed then
scrubs the path, the trajectory or the simulation (the simulated cube, not the planned
one). Plots show the tracking error (mrad), the torques (N m) and the hand-to-hook error
(mm) of the simulated run against its time in seconds, with a line at the slider's time,
and the delivery verdict.

A run started by a click (Simulate, Run all) or by a dropped cube ("Replan on drop") plays
its simulation as soon as it is delivered, from the start, as Play would.

The robot is drawn here: the chosen timeline at the slider's time, else the start cube's
grasp; with the results cleared, nothing of them stays on screen.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pinocchio as pin

from panels import timeline as timelines
from panels.context import ORDER, PageContext
from panels.plots import TimePlot
from panels.robot_view import RobotView
from panels.rotations import wxyz_of_xyzw
from panels.runner import Ticket
from panels.state import Snapshot
from panels.widgets import failure, in_mm, said_once, set_disabled
from workbench import palette
from workbench.control import HELD

SOURCES = ("path", "trajectory", "simulation")
SPEEDS = {"0.25x": 0.25, "0.5x": 0.5, "1x": 1.0, "2x": 2.0, "4x": 4.0}
PLOT_POINTS = 800
"""Samples per plotted series: enough for the eye, small enough to resend with the cursor."""
CURSOR_HZ = 8.0
"""Highest rate at which the plots' time line follows the slider (each move resends them)."""
LAYOUT_HZ = 1.0
"""Rate at which the plots are laid out again while they show a run (`TimePlot.lay_out`)."""
PROGRESS_HZ = 10.0
"""Highest rate at which the running simulation's progress bar moves. Its robot is not
drawn as it runs: at 8-13x real time the poses would flash by, and each one redraws every
open tab, whose software WebGL (no GPU) takes the CPU the simulation runs on. Drawn at
10 Hz, they made the default run's simulation take 2.5-4.7 s in the page (median 3.0)
instead of 1.4-1.9 s (1.7), and the drop-to-playing of tests/test_browser.py 3.6-6.2 s
(4.6) instead of 2.3-3.0 s (2.8), five runs each. The delivered run is played from its
timeline at the renderer's rate."""


class MotionPanel:
    def __init__(self, context: PageContext, robot: Callable[[], RobotView | None]):
        self.context = context
        self.robot = robot
        """The robot as drawn now (the scene panel's: another after a load)."""
        server = context.server
        self.timelines: dict[str, timelines.Timeline] = {}
        self._sources_of: dict[str, object] = {}
        self._live = context.live_run
        self._playing = False
        self._clock: float | None = None
        self._cursor_at = 0.0
        self._layout_at = 0.0
        self._progress_at = 0.0
        self._drawn_control = None
        self._slider_line: timelines.Timeline | None = None
        with server.gui.add_folder(
            "Trajectory and simulation", order=ORDER["Trajectory and simulation"]
        ):
            self.trajectory_button = server.gui.add_button("Build trajectory", disabled=True)
            self.simulate_button = server.gui.add_button("Simulate", disabled=True)
            self.progress = server.gui.add_progress_bar(0.0, visible=False)
            self.verdict = server.gui.add_markdown("")
            self.source = server.gui.add_dropdown("Show", ("path",), initial_value="path")
            self.time_slider = server.gui.add_slider(
                "Time (s)", min=0.0, max=1.0, step=0.01, initial_value=0.0, disabled=True
            )
            self.play_button = server.gui.add_button("Play", disabled=True)
            self.speed = server.gui.add_dropdown("Speed", tuple(SPEEDS), initial_value="1x")
            self.plots = {
                "tracking": TimePlot(
                    server.gui, "Tracking error, max |q - q_ref|", "mrad", ("error",)
                ),
                "torque": TimePlot(
                    server.gui, "Torque, max |tau|", "N m", ("left arm", "right arm", "torso")
                ),
                "hands": TimePlot(
                    server.gui,
                    "Hand-to-hook error while holding (lift, carry, set down)",
                    "mm",
                    ("left", "right"),
                ),
            }
        self.trajectory_button.on_click(lambda _: self.trajectory())
        self.simulate_button.on_click(lambda _: self.simulate(play=True))
        self.source.on_update(lambda _: self._source_changed())
        self.time_slider.on_update(lambda _: context.renderer.invalidate())
        self.play_button.on_click(lambda _: self.toggle_play())
        self.cube = None

    def draw_scene(self) -> None:
        """The simulated cube (hidden until a run plays), after every panel's GUI."""
        self.cube = self.context.server.scene.add_box(
            "/playback/cube",
            dimensions=self.context.state.snapshot().scenario.cube.size,
            color=palette.CARRIED,
            visible=False,
        )

    # ------------------------------------------------------------------ actions

    def trajectory(self) -> Ticket | None:
        """Build the trajectory of the plan on the page (the run's next stage)."""
        return self.context.runner.start("trajectory", self.context.state.snapshot().inputs)

    def simulate(self, play: bool = False) -> Ticket | None:
        """Simulate the trajectory on the page (the run's next stage); `play` (a click):
        the robot plays the simulation once it is delivered."""
        inputs = self.context.state.snapshot().inputs
        return self.context.runner.start("simulate", inputs, play=play)

    def toggle_play(self) -> None:
        """Play or pause (the renderer moves the slider)."""
        self._clock = None
        self._playing = not self._playing and self.source.value in self.timelines
        self.context.renderer.invalidate()

    def stop(self) -> None:
        self._playing = False

    # ------------------------------------------------------------------ drawing

    def render(self, snapshot: Snapshot) -> None:
        idle = snapshot.busy is None and not snapshot.refused
        plan, trajectory, control = snapshot.plan, snapshot.trajectory, snapshot.control
        set_disabled(self.trajectory_button, not (idle and plan is not None and plan.ok))
        set_disabled(self.simulate_button, not (idle and trajectory is not None and trajectory.ok))
        size = snapshot.scenario.cube.size
        if tuple(self.cube.dimensions) != tuple(size):
            self.cube.dimensions = size
        simulating = snapshot.stage == "control"
        self.progress.visible = simulating
        self.verdict.content = in_mm(_verdict(snapshot))
        if self._update_timelines(snapshot) == "simulation" and _plays(snapshot):
            self._playing, self._clock = True, None  # a clicked or dropped run: play it
        self.play_button.label = "Pause" if self._playing else "Play"
        if control is not self._drawn_control:
            self._drawn_control = control
            self._plot(snapshot)
        self._draw_placement(snapshot)

    def tick(self, now: float, snapshot: Snapshot) -> None:
        """Advance the playback, move the simulation's progress bar and the plots' line."""
        if self._playing:
            self._advance(now)
            self._draw_placement(snapshot)
        elif snapshot.stage == "control" and now - self._progress_at >= 1.0 / PROGRESS_HZ:
            self._progress_at = now
            self.progress.value = float(np.clip(100.0 * self._live.fraction(), 0.0, 100.0))
        if now - self._cursor_at >= 1.0 / CURSOR_HZ:
            self._cursor_at = now
            at = float(self.time_slider.value) if self.source.value == "simulation" else 0.0
            for plot in self.plots.values():
                plot.cursor(at)
        if now - self._layout_at >= 1.0 / LAYOUT_HZ:
            self._layout_at = now
            for plot in self.plots.values():
                plot.lay_out()

    def _update_timelines(self, snapshot: Snapshot) -> str | None:
        """The scrubbable runs of the results on the page, made once per result; returns
        the source of the newest, if one is new."""
        plan, trajectory, control = snapshot.plan, snapshot.trajectory, snapshot.control
        wanted = {
            "path": plan if plan is not None and plan.ok else None,
            "trajectory": trajectory if trajectory is not None and trajectory.ok else None,
            "simulation": control if control is not None and len(control.steps) > 1 else None,
        }
        newest = None
        for source, result in wanted.items():
            if result is None:
                self.timelines.pop(source, None)
                self._sources_of.pop(source, None)
            elif self._sources_of.get(source) is not result:
                self.timelines[source] = self._timeline(source, result, snapshot)
                self._sources_of[source] = result
                newest = source
        available = tuple(s for s in SOURCES if s in self.timelines)
        options = available or ("path",)
        if tuple(self.source.options) != options:  # viser sends every assignment of it
            self.source.options = options
        if newest is not None:
            self.source.value = newest
        elif self.source.value not in available and available:
            self.source.value = available[-1]
        self._configure_slider()
        return newest

    def _timeline(self, source: str, result, snapshot: Snapshot) -> timelines.Timeline:
        if source == "path":
            return timelines.from_path(result.path)
        if source == "trajectory":
            resting = pin.SE3ToXYZQUAT(snapshot.scenario.cube_start.se3())
            return timelines.from_trajectory(result.trajectory, resting)
        return timelines.from_steps(result.steps)

    def _source_changed(self) -> None:
        """The dropdown's callback: the next render sets the slider for the new source."""
        self.context.renderer.invalidate()

    def _configure_slider(self) -> None:
        """Fit the slider to the chosen timeline when it changed (rewound to 0)."""
        line = self.timelines.get(self.source.value)
        if line is self._slider_line:
            return
        self._slider_line = line
        self._playing = False
        usable = line is not None
        self.time_slider.disabled = not usable
        self.play_button.disabled = not usable
        self.time_slider.value = 0.0  # no result: no range of one either
        self.time_slider.max = max(math.ceil(line.duration * 100) / 100, 0.01) if usable else 1.0
        self.time_slider.step = 0.01

    def _draw_placement(self, snapshot: Snapshot) -> None:
        """The robot and the cube: the chosen timeline at the slider's time, else the start
        cube's grasp (and no carried cube)."""
        robot = self.robot()
        cube = None
        line = self.timelines.get(self.source.value)
        if line is not None:
            q, cube = line.at(float(self.time_slider.value))
        elif snapshot.start is not None and snapshot.start.q is not None:
            q = snapshot.start.q
        else:
            q = snapshot.scene.q_rest
        if np.all(np.isfinite(q)):
            robot.display(q)
        self.cube.visible = cube is not None
        if cube is not None:
            self.cube.position = cube[:3]
            self.cube.wxyz = wxyz_of_xyzw(cube[3:])

    def _advance(self, now: float) -> None:
        line = self.timelines.get(self.source.value)
        if line is None:
            self._playing = False
            return
        if self._clock is None:  # starting: from the beginning if at the end
            self._clock = now
            if float(self.time_slider.value) >= line.duration:
                self.time_slider.value = 0.0
            return
        step = (now - self._clock) * SPEEDS.get(self.speed.value, 1.0)
        self._clock = now
        t = min(float(self.time_slider.value) + step, line.duration)
        self.time_slider.value = t
        if t >= line.duration:
            self._playing = False
            self.play_button.label = "Play"

    def _plot(self, snapshot: Snapshot) -> None:
        control = snapshot.control
        if control is None or len(control.steps) < 2:
            for plot in self.plots.values():
                plot.hide()
            return
        steps = control.steps
        rows = timelines.downsample(len(steps), PLOT_POINTS)
        t = np.asarray(steps.t[rows], dtype=float) - float(steps.t[0])
        tracking = np.max(np.abs(steps.q[rows] - steps.q_ref[rows]), axis=1) * 1e3
        scene = snapshot.scene
        members = dict(scene.joint_groups)
        groups = [
            [scene.joint_names.index(name) for name in members.get(group, ())]
            for group in ("left_arm", "right_arm", "torso")
        ]
        torque = [
            np.max(np.abs(steps.tau[rows][:, g]), axis=1) if g else np.zeros(len(rows))
            for g in groups
        ]
        # While the hands hold the cube only: the ~300 mm of the approach hid the few mm
        # that matter (gaps elsewhere: uPlot does not join them).
        held = np.isin(steps.phase[rows], HELD)
        hands = np.where(held[:, None], steps.hand_errors[rows], np.nan)
        self.plots["tracking"].show(t, tracking)
        self.plots["torque"].show(t, *torque)
        self.plots["hands"].show(t, hands[:, 0] * 1e3, hands[:, 2] * 1e3)


def _plays(snapshot: Snapshot) -> bool:
    """Whether the robot plays the simulation on the page as it arrives: the run was
    started by a click or a dropped cube ("Replan on drop") and delivered."""
    control = snapshot.control
    return snapshot.play_delivered and control is not None and control.ok


def _verdict(snapshot: Snapshot) -> str:
    """The panel's text: what runs, the delivery verdict, the trajectory, or a failure."""
    if snapshot.stage == "control":
        return "Simulating..."
    if snapshot.stage == "trajectory":
        return "Building the trajectory..."
    control, trajectory = snapshot.control, snapshot.trajectory
    if control is not None:
        metrics = control.metrics
        if control.ok:
            text = f"**Delivered**: {said_once('delivered', control.message)}"
        else:
            text = failure("Not delivered", control.reason, control.message)
        if metrics.duration_s > 0:
            text += (
                f".  \nfinal error {metrics.final_position_error_m * 1e3:.1f} mm, "
                f"{metrics.final_yaw_error_rad:.3f} rad; lifted {metrics.lifted_m * 1e3:.0f} mm; "
                f"tracking rms {metrics.tracking_rms_rad * 1e3:.1f} mrad; "
                f"{metrics.duration_s:.1f} s simulated in {metrics.wall_s:.1f} s"
            )
        return text
    if trajectory is not None:
        if trajectory.ok:
            return f"**Trajectory**: {trajectory.message} ({trajectory.duration_s:.2f} s)"
        return failure("Trajectory failed", trajectory.reason, trajectory.message)
    if snapshot.failure is not None and snapshot.failure.stage == "control":
        return failure("Not delivered", snapshot.failure.reason, snapshot.failure.message)
    return ""
