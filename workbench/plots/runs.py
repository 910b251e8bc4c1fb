"""Figures of one run, from its recording read back (workbench/readback.py).

- `joints_figure` (the report's Figure 10): q, dq and ddq against time for each joint
  group, the phases shaded: the timed trajectory (``trajectory/joints/<group>/...``,
  exact derivatives) when it spans the simulated run, as the task's trajectory does;
  otherwise the reference the controller tracked (``sim/joints/<group>/{q_ref,dq_ref}``,
  ddq differentiated from dq_ref: the recording keeps no reference acceleration).
- `path_figure` (its Figures 7 and 8): the cube along the planned path, the trajectory
  and the simulation, in 3D, from above and from the side, with the obstacles drawn.
- `torque_figure`: commanded torques as a share of each joint's effort limit.
- `tracking_figure`: q_ref - q per joint group, and the hands' distance to their hooks.

Each returns the files written, or nothing when the recording lacks what it draws.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.collections import PolyCollection
from matplotlib.ticker import MaxNLocator
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from workbench.palette import GOAL, START, TABLE
from workbench.plots.style import (
    FORMATS,
    envelope,
    new_figure,
    phase_colors,
    phase_legend,
    save,
    shade_phases,
)
from workbench.readback import RecordedRun
from workbench.record import entities as e

_BOX_FACES = ((0, 1, 2, 3), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7))
"""Corner indexes of each face of `Box.corners()`."""


def describe(run: RecordedRun) -> str:
    """A run's name for titles: scenario and seed."""
    seed = "" if run.seed is None else f", seed {run.seed}"
    return f"{run.scenario}{seed}"


def recording_source(run: RecordedRun) -> str:
    when = f", recorded {run.utc_time}" if run.utc_time else ""
    return f"recording {run.path.name} (scenario {run.scenario}{when})"


def _lines(ax, t, values, names, **style):
    t, values = envelope(np.asarray(t), np.asarray(values))
    for column, name in enumerate(names):
        ax.plot(t, values[:, column], lw=1.0, label=name, **style)


# ---------------------------------------------------------------------------- joints


def _joint_motion(run: RecordedRun):
    """(groups, {group: (t, joint names, (q, dq, ddq))}, what it is) for Figure 10: the
    timed trajectory when it spans the simulated run (exact derivatives), else the
    reference the controller tracked (ddq: dq_ref differentiated), else whatever
    trajectory there is."""

    def groups_with(prefix: str, quantities) -> list[str]:
        return [
            g
            for g in run.groups(prefix)
            if all(e.joints(prefix, g, k) in run.series for k in quantities)
        ]

    trajectory = groups_with(e.TRAJECTORY_JOINTS, e.TRAJECTORY_QUANTITIES)
    reference = groups_with(e.SIM_JOINTS, ("q_ref", "dq_ref"))
    duration = run.duration
    if trajectory:
        t = run.series[e.joints(e.TRAJECTORY_JOINTS, trajectory[0], "q")].t
        spans = duration is None or t[-1] - t[0] >= 0.99 * duration
    if trajectory and (spans or not reference):
        motion = {}
        for g in trajectory:
            series = [
                run.series[e.joints(e.TRAJECTORY_JOINTS, g, k)] for k in e.TRAJECTORY_QUANTITIES
            ]
            motion[g] = (series[0].t, list(series[0].names), tuple(s.values for s in series))
        tracked = " (the reference the controller tracked)" if duration is not None else ""
        return trajectory, motion, f"the timed trajectory{tracked}"
    motion = {}
    for g in reference:
        q = run.series[e.joints(e.SIM_JOINTS, g, "q_ref")]
        dq = run.series[e.joints(e.SIM_JOINTS, g, "dq_ref")]
        names = [n.removesuffix(" ref") for n in q.names]
        motion[g] = (q.t, names, (q.values, dq.values, np.gradient(dq.values, dq.t, axis=0)))
    return reference, motion, "the reference the controller tracked (ddq: d/dt of dq_ref)"


def joints_figure(
    run: RecordedRun, out: Path, name: str, source: str, formats: Sequence[str] = FORMATS
) -> list[Path]:
    """q, dq, ddq against time, a column per joint group, phases shaded (Figure 10)."""
    groups, motion, what = _joint_motion(run)
    if not groups:
        return []
    title = f"Joint positions, velocities and accelerations: {describe(run)}"
    figure = new_figure(4.4 * len(groups) + 0.6, 7.4, source)
    axes = figure.subplots(3, len(groups), sharex=True, squeeze=False)
    colors = phase_colors(run.phases)
    for column, group in enumerate(groups):
        t, names, rows = motion[group]
        for row, values in enumerate(rows):
            ax = axes[row, column]
            shade_phases(ax, run.phases, colors)
            _lines(ax, t, values, names)
            ax.grid(True, alpha=0.3)
        limits = run.limits.get(group)
        if limits is not None and len(limits.velocity):
            bounds = sorted({float(v) for v in limits.velocity})
            lines = [
                axes[1, column].axhline(sign * bound, color="0.4", ls="--", lw=0.8)
                for bound in bounds
                for sign in (1, -1)
            ]
            speeds = ", ".join(f"{b:g}" for b in bounds)
            axes[1, column].legend(
                handles=lines[:1], labels=[f"velocity limit ({speeds} rad/s)"], fontsize=6
            )
        axes[0, column].set_title(group.replace("_", " "))
        axes[0, column].legend(fontsize=6, ncols=2, loc="best")
        axes[2, column].set_xlabel("time (s)")
    axes[0, 0].set_ylabel("q (rad)")
    axes[1, 0].set_ylabel("dq (rad/s)")
    axes[2, 0].set_ylabel("ddq (rad/s²)")
    figure.suptitle(f"{title}\n{what}", fontsize=11)
    phase_legend(figure, colors)
    return save(figure, out, name, title=title, source=source, formats=formats)


# ---------------------------------------------------------------------------- path


def path_figure(
    run: RecordedRun, out: Path, name: str, source: str, formats: Sequence[str] = FORMATS
) -> list[Path]:
    """The cube's path, trajectory and simulated motion in 3D, from above and from the side,
    with the obstacles, the table top, and the start and goal (Figures 7 and 8)."""
    curves = [
        (
            None if run.cube_path is None else run.cube_path[:, 1:],
            "simulated cube",
            {"color": "C2", "lw": 4.0, "alpha": 0.35, "solid_capstyle": "round"},
        ),
        (run.trajectory_path, "trajectory", {"color": "C0", "lw": 1.3}),
        (
            run.plan_path,
            "planned carry (waypoints)",
            {"color": "C3", "ls": "none", "marker": ".", "ms": 3.5},
        ),
    ]
    curves = [(xyz, label, style) for xyz, label, style in curves if xyz is not None and len(xyz)]
    if not curves:
        return []
    obstacles = {k: b for k, b in run.boxes.items() if k.startswith("obstacles/")}
    ends = {k: run.boxes[k] for k in ("cube_start", "cube_goal") if k in run.boxes}
    table = run.boxes.get("table")
    points = np.concatenate(
        [xyz for xyz, _, _ in curves] + [b.corners() for b in (*obstacles.values(), *ends.values())]
    )
    low, high = points.min(axis=0) - 0.04, points.max(axis=0) + 0.04

    title = f"The cube's path and trajectory: {describe(run)}"
    figure = new_figure(14.0, 4.8, source)
    grid = figure.add_gridspec(1, 3, width_ratios=(1.25, 1, 1))
    ax3d = figure.add_subplot(grid[0], projection="3d")
    top = figure.add_subplot(grid[1])
    side = figure.add_subplot(grid[2])

    for key, box in obstacles.items():
        corners = box.corners()
        ax3d.add_collection3d(
            Poly3DCollection(
                [corners[list(f)] for f in _BOX_FACES],
                facecolor="0.6",
                edgecolor="0.3",
                alpha=0.35,
                lw=0.5,
            )
        )
        for ax, axis in ((top, (0, 1)), (side, (0, 2))):
            ax.add_collection(
                PolyCollection(
                    [_outline(corners[:, axis])],
                    facecolor="0.6",
                    edgecolor="0.3",
                    alpha=0.5,
                    lw=0.6,
                )
            )
        top.text(
            *box.center[:2],
            key.removeprefix("obstacles/"),
            fontsize=7,
            ha="center",
            va="center",
            color="0.15",
        )
    if table is not None:
        table_top = table.center[2] + table.half_size[2]
        top.add_collection(
            PolyCollection(
                [_outline(table.corners()[:, :2])],
                facecolor=_hex(TABLE),
                alpha=0.35,
                edgecolor="none",
                zorder=0,
            )
        )
        side.axhline(table_top, color="#a08050", lw=1.2, label="table top")
    for key, box in ends.items():
        color = _hex(START if key == "cube_start" else GOAL)
        label = key.replace("cube_", "")
        corners = box.corners()
        for ax, axis in ((top, (0, 1)), (side, (0, 2))):
            outline = _outline(corners[:, axis])
            ax.fill(
                outline[:, 0],
                outline[:, 1],
                fill=False,
                edgecolor=color,
                lw=1.2,
                label=label if ax is top else None,
            )
        ax3d.scatter(*box.center, color=color, s=18, label=label)

    for xyz, label, style in curves:
        ax3d.plot(xyz[:, 0], xyz[:, 1], xyz[:, 2], label=label, **style)
        top.plot(xyz[:, 0], xyz[:, 1], label=label, **style)
        side.plot(xyz[:, 0], xyz[:, 2], label=label, **style)

    ax3d.set_xlim(low[0], high[0])
    ax3d.set_ylim(low[1], high[1])
    ax3d.set_zlim(low[2], high[2])
    ax3d.set_box_aspect(tuple(high - low))
    ax3d.set_xlabel("x (m)")
    ax3d.set_ylabel("y (m)")
    ax3d.set_zlabel("z (m)")
    for axis in (ax3d.xaxis, ax3d.yaxis, ax3d.zaxis):
        axis.set_major_locator(MaxNLocator(4))
    ax3d.set_title("in 3D", fontsize=9)
    ax3d.legend(fontsize=7, loc="upper left")
    views = ((top, (0, 1), "from above (x, y)"), (side, (0, 2), "from the side (x, z)"))
    for ax, (i, j), view in views:
        ax.set_xlim(low[i], high[i])
        ax.set_ylim(low[j], high[j])
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)" if j == 1 else "z (m)")
        ax.set_title(view, fontsize=9)
        ax.grid(True, alpha=0.3)
    top.legend(fontsize=7, loc="best")
    side.legend(fontsize=7, loc="best")
    figure.suptitle(title)
    return save(figure, out, name, title=title, source=source, formats=formats)


def _outline(points: np.ndarray) -> np.ndarray:
    """The convex hull of 2D points, counter-clockwise (Andrew's monotone chain)."""
    unique = sorted({(round(float(x), 9), round(float(y), 9)) for x, y in points})
    if len(unique) < 3:
        return np.array(unique)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    hull = []
    for sequence in (unique, unique[::-1]):
        chain: list = []
        for point in sequence:
            while len(chain) >= 2 and cross(chain[-2], chain[-1], point) <= 0:
                chain.pop()
            chain.append(point)
        hull += chain[:-1]
    return np.array(hull)


# ---------------------------------------------------------------------------- torques


def _groups_with(run: RecordedRun, quantity: str) -> list[str]:
    """The joint groups whose simulated `quantity` the recording holds."""
    return [
        g for g in run.groups(e.SIM_JOINTS) if e.joints(e.SIM_JOINTS, g, quantity) in run.series
    ]


def _panels(run: RecordedRun, rows: int, row_height: float, source: str):
    """A figure of `rows` panels against sim time, one above the other, phases shaded."""
    figure = new_figure(10.0, row_height * rows + 0.6, source)
    axes = figure.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    colors = phase_colors(run.phases)
    for ax in axes:
        shade_phases(ax, run.phases, colors)
    return figure, axes, colors


def torque_figure(
    run: RecordedRun, out: Path, name: str, source: str, formats: Sequence[str] = FORMATS
) -> list[Path]:
    """Commanded torque of each joint against its effort limit, a panel per group."""
    groups = _groups_with(run, "tau")
    if not groups:
        return []
    title = f"Commanded torques against the effort limits: {describe(run)}"
    figure, axes, colors = _panels(run, len(groups), 2.3, source)
    for ax, group in zip(axes, groups):
        tau = run.series[e.joints(e.SIM_JOINTS, group, "tau")]
        limits = run.limits.get(group)
        if limits is not None and len(limits.effort) == tau.values.shape[1]:
            share = 100.0 * tau.values / limits.effort
            _lines(ax, tau.t, share, tau.names)
            peak = float(np.max(np.abs(share)))
            efforts = ", ".join(f"{e:g}" for e in sorted(set(limits.effort)))
            # The limit lines are drawn when near; far off, the title gives the margin.
            span = max(1.15 * peak, 2.0)
            if peak > 50:
                span = 110.0
                for sign in (1, -1):
                    ax.axhline(100 * sign, color="C3", ls="--", lw=0.9)
            ax.set_ylim(-span, span)
            ax.set_ylabel(f"{group.replace('_', ' ')}\nτ / effort limit (%)")
            ax.set_title(
                f"{group.replace('_', ' ')}: peak {peak:.1f}% of the effort limit ({efforts} N m)",
                fontsize=9,
            )
        else:  # a recording without the model's limits
            _lines(ax, tau.t, tau.values, tau.names)
            ax.set_ylabel(f"{group.replace('_', ' ')}\nτ (N m)")
            ax.set_title(f"{group.replace('_', ' ')} (no limits in the recording)", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6, ncols=4, loc="upper right")
    axes[-1].set_xlabel("time (s)")
    figure.suptitle(title)
    phase_legend(figure, colors)
    return save(figure, out, name, title=title, source=source, formats=formats)


# ---------------------------------------------------------------------------- tracking


def tracking_figure(
    run: RecordedRun, out: Path, name: str, source: str, formats: Sequence[str] = FORMATS
) -> list[Path]:
    """q_ref - q of each joint group, and the hands' position error on the cube."""
    groups = _groups_with(run, "tracking_error")
    if not groups:
        return []
    hands = run.series.get(e.HAND_POSITION_ERROR)
    title = f"Tracking error: {describe(run)}"
    figure, axes, colors = _panels(run, len(groups) + (hands is not None), 2.0, source)
    for ax, group in zip(axes, groups):
        error = run.series[e.joints(e.SIM_JOINTS, group, "tracking_error")]
        _lines(ax, error.t, 1e3 * error.values, error.names)
        ax.set_ylabel(f"{group.replace('_', ' ')}\nq_ref - q (mrad)")
        rms = 1e3 * float(np.sqrt(np.mean(error.values**2)))
        ax.set_title(f"{group.replace('_', ' ')}: RMS {rms:.2f} mrad over the run", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6, ncols=3, loc="upper right")
    if hands is not None:
        ax = axes[-1]
        # Log scale: 0.1 mm while holding, 300 mm when reaching for it.
        values = np.maximum(1e3 * hands.values, 1e-3)
        _lines(ax, hands.t, values, [f"{n} hand" for n in hands.names])
        ax.set_yscale("log")
        ax.set_ylabel("hand to hook\non the cube (mm, log)")
        ax.set_title("hands' distance to their hooks on the simulated cube", fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=6, loc="upper right")
    axes[-1].set_xlabel("time (s)")
    figure.suptitle(title)
    phase_legend(figure, colors)
    return save(figure, out, name, title=title, source=source, formats=formats)


RUN_FIGURES = {
    "joints": joints_figure,
    "path": path_figure,
    "torques": torque_figure,
    "tracking": tracking_figure,
}
"""Each per-run figure by the name its files get."""


def run_figures(
    run: RecordedRun,
    out: Path,
    *,
    source: str | None = None,
    prefix: str = "",
    formats: Sequence[str] = FORMATS,
) -> list[Path]:
    """Every per-run figure the recording has the data for; returns the files written."""
    source = source or recording_source(run)
    written = []
    for name, draw in RUN_FIGURES.items():
        written += draw(run, out, f"{prefix}{name}", source, formats)
    return written


def _hex(rgb: tuple[int, int, int]) -> str:
    """A palette colour (RGB, 0-255) as matplotlib's hex."""
    return "#{:02x}{:02x}{:02x}".format(*rgb)
