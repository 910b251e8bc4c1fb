"""The trajectory and simulation panel: build, simulate, scrub, plot, judge.

"Build trajectory" times the planned path (workbench.trajectory), "Simulate" runs the
torque-controlled transport in pybullet (workbench.control), both as jobs in the worker,
the simulation with a progress bar and the robot drawn live at the redraw rate. A time
slider with play/pause and speed then scrubs the path, the trajectory or the simulation
(the simulated cube, not the planned one). Plots (uPlot) show the tracking error, the
torques and the hand-to-hook error of the simulated run, and the delivery verdict.
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING

import numpy as np

from panels import timeline as timelines
from panels.jobs import Job
from panels.timeline import Timeline
from panels.widgets import failure, fan_out, set_disabled
from workbench.control import simulate_transport
from workbench.events import Event, Progress, SimSteps
from workbench.sim import SimWorld
from workbench.trajectory import build_trajectory

if TYPE_CHECKING:
    from panels.app import WorkbenchApp

SOURCES = ("path", "trajectory", "simulation")
SPEEDS = {"0.25x": 0.25, "0.5x": 0.5, "1x": 1.0, "2x": 2.0, "4x": 4.0}
PLOT_POINTS = 1500
"""Samples per plotted series: enough for the eye, small enough for the page."""
LIVE_REDRAW_HZ = 20.0


class _LiveRun:
    """The simulation's latest state, written by the simulating thread, read by the
    redraw loop."""

    def __init__(self):
        self._lock = threading.Lock()
        self._latest: tuple[np.ndarray, np.ndarray] | None = None
        self._fraction = 0.0
        self._version = 0

    def reset(self):
        with self._lock:
            self._latest, self._fraction = None, 0.0
            self._version += 1

    def add(self, steps: SimSteps):
        with self._lock:
            self._latest = (steps.q[-1].copy(), steps.cube[-1].copy())
            self._version += 1

    def progress(self, fraction: float):
        with self._lock:
            self._fraction = fraction
            self._version += 1

    def changed_since(self, version: int):
        with self._lock:
            if version == self._version:
                return None
            return self._version, self._latest, self._fraction


class MotionPanel:
    def __init__(self, app: WorkbenchApp):
        self.app = app
        server = app.server
        self.timelines: dict[str, Timeline] = {}
        self._long_job: str | None = None
        self._live = _LiveRun()
        self._live_version = -1
        self._simulating = False
        self._last_live = 0.0
        self._playing = threading.Event()
        self._clock: float | None = None
        with server.gui.add_folder("Trajectory and simulation"):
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
                "tracking": self._plot("Tracking error, max |q - q_ref| (rad)", ("error",)),
                "torque": self._plot("Torque, max |tau| (N m)", ("left arm", "right arm", "torso")),
                "hands": self._plot("Hand-to-hook error (mm)", ("left", "right")),
            }
        self.trajectory_button.on_click(lambda _: self.trajectory())
        self.simulate_button.on_click(lambda _: self.simulate())
        self.source.on_update(lambda _: self._source_changed())
        self.time_slider.on_update(lambda event: self.show_time(self.time_slider.value))
        self.play_button.on_click(lambda _: self.toggle_play())
        self.cube = server.scene.add_box(
            "/playback/cube",
            dimensions=app.state.snapshot().scenario.cube.size,
            color=(250, 170, 30),
            visible=False,
        )

    def _plot(self, title: str, labels: tuple[str, ...]):
        palette = ("#1f77b4", "#d62728", "#2ca02c")
        series = [{"label": "t (s)"}] + [
            {"label": label, "stroke": palette[i % len(palette)], "width": 1.5}
            for i, label in enumerate(labels)
        ]
        empty = tuple(np.zeros(2) for _ in range(len(labels) + 1))
        return self.app.server.gui.add_uplot(
            empty, tuple(series), title=title, aspect=1.6, visible=False
        )

    # ------------------------------------------------------------------ state

    def set_busy(self, long_job: str | None) -> None:
        self._long_job = long_job
        self.refresh_buttons()

    def refresh_buttons(self) -> None:
        snapshot = self.app.state.snapshot()
        idle = self._long_job is None
        plan_ok = snapshot.plan is not None and snapshot.plan.ok
        trajectory_ok = snapshot.trajectory is not None and snapshot.trajectory.ok
        set_disabled(self.trajectory_button, not (idle and plan_ok))
        set_disabled(self.simulate_button, not (idle and trajectory_ok))

    def clear(self) -> None:
        """Forget the timelines and plots (the cubes or the scene moved)."""
        self._playing.clear()
        self.timelines = {}
        self._update_sources()
        self.cube.visible = False
        self.cube.dimensions = self.app.state.snapshot().scenario.cube.size
        self.verdict.content = ""
        for plot in self.plots.values():
            plot.visible = False
        self.refresh_buttons()

    def stop(self) -> None:
        self._playing.clear()

    # ------------------------------------------------------------------ stages

    def show_path(self, path) -> None:
        """A new plan: the path becomes scrubbable; a stale trajectory and run are gone."""
        self.timelines = {"path": timelines.from_path(path)} if path is not None else {}
        self._update_sources("path")
        self.verdict.content = ""
        for plot in self.plots.values():
            plot.visible = False
        self.refresh_buttons()

    def trajectory(self) -> Job:
        return self.app.jobs.submit(
            "trajectory",
            self.run_trajectory,
            on_done=self.show_trajectory,
            on_error=lambda error: self.app.notifier.error("Building the trajectory", error),
            cancel_running=True,
        )

    def run_trajectory(self, cancel: threading.Event):
        snapshot = self.app.state.snapshot()
        if snapshot.plan is None or not snapshot.plan.ok:
            raise RuntimeError("plan a path first")
        result = build_trajectory(snapshot.scene, snapshot.plan.path)
        self.app.state.update(trajectory=result, control=None)
        return result

    def show_trajectory(self, result) -> None:
        self.timelines.pop("simulation", None)
        if result.ok:
            start = self.app.state.snapshot().scenario.cube_start
            resting = timelines.pose_of(start.se3())
            self.timelines["trajectory"] = timelines.from_trajectory(result.trajectory, resting)
            self.verdict.content = f"**Trajectory**: {result.message} ({result.duration_s:.2f} s)"
            self._update_sources("trajectory")
        else:
            self.timelines.pop("trajectory", None)
            self.verdict.content = failure("Trajectory failed", result.reason, result.message)
            self._update_sources()
        self.refresh_buttons()

    def simulate(self) -> Job:
        return self.app.jobs.submit(
            "simulate",
            self.run_simulation,
            on_done=self.show_control,
            on_error=lambda error: self.app.notifier.error("Simulation", error),
            cancel_running=True,
        )

    def run_simulation(self, cancel: threading.Event, on_event=None):
        snapshot = self.app.state.snapshot()
        if snapshot.trajectory is None or not snapshot.trajectory.ok:
            raise RuntimeError("build the trajectory first")
        scene = snapshot.scene
        self.begin_simulation()
        sink = fan_out(self.on_event, on_event)
        try:
            result = simulate_transport(
                scene,
                lambda: SimWorld.for_scene(scene),
                snapshot.trajectory.trajectory,
                on_event=sink,
                cancel=cancel,
            )
        finally:
            self._simulating = False
        self.app.state.update(control=result)
        return result

    def begin_simulation(self) -> None:
        self._live.reset()
        self._simulating = True
        self.progress.value = 0.0
        self.progress.visible = True
        self.verdict.content = "Simulating..."

    def on_event(self, event: Event) -> None:
        """The simulation's event sink (its thread): keep the latest state only."""
        if isinstance(event, SimSteps) and len(event):
            self._live.add(event)
        elif isinstance(event, Progress) and event.fraction is not None:
            self._live.progress(event.fraction)

    def show_control(self, result) -> None:
        """Draw a ControlResult: the verdict, the plots, the simulated timeline."""
        self._simulating = False
        self.progress.visible = False
        metrics = result.metrics
        if result.ok:
            text = f"**Delivered**: <span style='color:#292'>ok</span>: {result.message}"
        else:
            text = failure("Not delivered", result.reason, result.message)
        if metrics.duration_s > 0:
            text += (
                f".  \nfinal error {metrics.final_position_error_m * 1e3:.1f} mm, "
                f"{metrics.final_yaw_error_rad:.3f} rad; lifted {metrics.lifted_m * 1e3:.0f} mm; "
                f"tracking rms {metrics.tracking_rms_rad:.4f} rad; "
                f"{metrics.duration_s:.1f} s simulated in {metrics.wall_s:.1f} s"
            )
        self.verdict.content = text
        steps = result.steps
        if len(steps) > 1:
            self.timelines["simulation"] = timelines.from_steps(steps)
            self._plot_steps(steps)
            self._update_sources("simulation")
        self.refresh_buttons()

    def _plot_steps(self, steps) -> None:
        rows = timelines.downsample(len(steps), PLOT_POINTS)
        t = np.asarray(steps.t[rows], dtype=float)
        tracking = np.max(np.abs(steps.q[rows] - steps.q_ref[rows]), axis=1)
        scene = self.app.state.snapshot().scene
        members = dict(scene.joint_groups)
        groups = [
            [scene.joint_names.index(n) for n in members.get(group, ())]
            for group in ("left_arm", "right_arm", "torso")
        ]
        torque = [
            np.max(np.abs(steps.tau[rows][:, g]), axis=1) if g else np.zeros(len(rows))
            for g in groups
        ]
        hands = steps.hand_errors[rows]
        data = {
            "tracking": (t, tracking),
            "torque": (t, *torque),
            "hands": (t, hands[:, 0] * 1e3, hands[:, 2] * 1e3),
        }
        for key, series in data.items():
            plot = self.plots[key]
            plot.data = tuple(np.nan_to_num(np.asarray(s, dtype=float)) for s in series)
            plot.visible = True

    # ------------------------------------------------------------------ scrubbing

    def _update_sources(self, prefer: str | None = None) -> None:
        available = tuple(s for s in SOURCES if s in self.timelines)
        self.source.options = available or ("path",)
        if prefer in available:
            self.source.value = prefer
        elif self.source.value not in available and available:
            self.source.value = available[-1]
        self._source_changed()

    def _source_changed(self) -> None:
        line = self.timelines.get(self.source.value)
        self._playing.clear()
        self.play_button.label = "Play"
        usable = line is not None
        self.time_slider.disabled = not usable
        self.play_button.disabled = not usable
        if not usable:
            return
        self.time_slider.max = max(line.duration, 0.01)
        self.time_slider.step = max(line.duration / 500.0, 0.001)
        self.time_slider.value = 0.0
        self.show_time(0.0)

    def show_time(self, t: float) -> None:
        """Draw the robot and the cube of the chosen source at time t."""
        line = self.timelines.get(self.source.value)
        if line is None:
            return
        q, cube = line.at(t)
        self.app.scene_panel.robot.display(q)
        self.cube.position = cube[:3]
        self.cube.wxyz = cube[[6, 3, 4, 5]]
        self.cube.visible = True

    def toggle_play(self) -> None:
        if self._playing.is_set():
            self._playing.clear()
            self.play_button.label = "Play"
            return
        line = self.timelines.get(self.source.value)
        if line is None:
            return
        if self.time_slider.value >= line.duration:
            self.time_slider.value = 0.0
        self._clock = None
        self._playing.set()
        self.play_button.label = "Pause"

    def tick(self, now: float) -> None:
        """Redraw loop: advance the playback, draw the running simulation."""
        if self._playing.is_set():
            self._advance(now)
        if self._simulating and now - self._last_live >= 1.0 / LIVE_REDRAW_HZ:
            self._last_live = now
            changed = self._live.changed_since(self._live_version)
            if changed is not None:
                self._live_version, latest, fraction = changed
                self.progress.value = float(np.clip(100.0 * fraction, 0.0, 100.0))
                if latest is not None:
                    q, cube = latest
                    self.app.scene_panel.robot.display(q)
                    self.cube.position = cube[:3]
                    self.cube.wxyz = cube[[6, 3, 4, 5]]
                    self.cube.visible = True

    def _advance(self, now: float) -> None:
        line = self.timelines.get(self.source.value)
        if line is None:
            self._playing.clear()
            return
        if self._clock is None:
            self._clock = now
            return
        step = (now - self._clock) * SPEEDS.get(self.speed.value, 1.0)
        self._clock = now
        t = min(self.time_slider.value + step, line.duration)
        self.time_slider.value = t  # its callback draws the frame
        if t >= line.duration:
            self._playing.clear()
            self.play_button.label = "Play"
