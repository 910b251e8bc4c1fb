"""Draw the box's hooks and the robot's hand frames at the grasp of a scenario's start.

    python examples/draw_hooks.py [--scenario default] [--out assets/figures/frames/hooks.png]

Builds the scenario's Scene, solves the grasp of the box at its start placement
(`workbench.grasp.solve_grasp`, the grasp stage's call) and draws, from above and from the
robot's side:

- the box at its start placement;
- its two hooks (`Box.hooks`: at the centres of the faces across the box's y axis, each
  with its y axis out of its face and its z axis up), as solid axes;
- the two hand frames of the profile (`[hands.*] frame`) at the grasp, as dashed axes: the
  profile's `grasp` says where each holds its hook (for the Nextage they coincide);
- each hand's approach (`[hands.*] approach`, turned into the world): the straight line
  on which it closes onto its hook from the first pre-grasp the task tries (3 cm out);
- the arms' joints up to the hands, for orientation.

Axes are red, green, blue for x, y, z. The figure says the command that drew it.
Needs matplotlib (``python -m pip install -e ".[plots]"``) and the model files.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from matplotlib.axes import Axes
from matplotlib.lines import Line2D

from workbench.assets import ensure_assets
from workbench.cases import scenario_path
from workbench.grasp import solve_grasp
from workbench.plots.style import new_figure, save
from workbench.scenario import load_scenario
from workbench.scene import Scene
from workbench.task import TaskOptions

PROJECT = Path(__file__).resolve().parent.parent
AXIS_COLORS = ("#d62728", "#2ca02c", "#1f77b4")
"""x, y, z."""
HOOK_AXIS_M = 0.035
HAND_AXIS_M = 0.055
APPROACH_COLOR = "#ff7f0e"
ARM_COLOR = "0.55"
BOX_COLOR = "#3278e6"
SIDES = ("left", "right")
LEGEND_ROOM = 0.09
"""Height (a fraction of the figure's) below the panels for the legend."""
TITLE_ROOM = 0.08
"""Height (a fraction of the figure's) above the panels for the title."""
LABEL_GAP_M = 0.03
"""How far above the box (on the page) the hooks' labels sit."""


@dataclass(frozen=True)
class View:
    """An orthographic view: which world axes run right and up on the page."""

    title: str
    right: np.ndarray
    up: np.ndarray
    right_label: str
    up_label: str

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        points = np.atleast_2d(points)
        return points @ self.right, points @ self.up


# Looking down (x away from the robot, up the page; y to the left) and looking from the
# robot toward the box (y to the left, z up): the same horizontal axis in both.
VIEWS = (
    View(
        "from above",
        np.array([0.0, -1.0, 0.0]),
        np.array([1.0, 0.0, 0.0]),
        "y (m, left of the robot)",
        "x (m, away from the robot)",
    ),
    View(
        "from behind the robot, looking along +x",
        np.array([0.0, -1.0, 0.0]),
        np.array([0.0, 0.0, 1.0]),
        "y (m, left of the robot)",
        "z (m, up)",
    ),
)


def box_edges(placement: pin.SE3, size) -> list[np.ndarray]:
    """The 12 edges of a box (its centre at `placement`), as pairs of world points."""
    half = np.asarray(size) / 2
    corners = np.array(
        [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float
    )
    world = (placement.rotation @ (corners * half).T).T + placement.translation
    return [
        np.array([world[i], world[j]])
        for i in range(8)
        for j in range(i + 1, 8)
        if np.count_nonzero(corners[i] != corners[j]) == 1
    ]


def arm_points(scene: Scene, q: np.ndarray) -> list[np.ndarray]:
    """Per hand, the world positions of the joints that move it, then the hand frame."""
    model = scene.model
    data = model.createData()
    pin.forwardKinematics(model, data, scene.pin_q(q))
    pin.updateFramePlacements(model, data)
    chains = []
    for hand_id in scene.hand_ids:
        joints = list(model.supports[model.frames[hand_id].parentJoint])[1:]
        points = [data.oMi[j].translation for j in joints] + [data.oMf[hand_id].translation]
        chains.append(np.array(points))
    return chains


def draw_frame(axes: Axes, view: View, frame: pin.SE3, length: float, style: dict) -> None:
    """Three axes of `frame`; an axis seen end on is a marker (dot toward the viewer)."""
    origin = frame.translation
    toward_viewer = np.cross(view.right, view.up)
    for column, color in enumerate(AXIS_COLORS):
        direction = frame.rotation[:, column]
        tip = origin + length * direction
        xs, ys = view.project(np.array([origin, tip]))
        if np.hypot(xs[1] - xs[0], ys[1] - ys[0]) < 0.15 * length:
            marker = "o" if direction @ toward_viewer > 0 else "x"
            axes.plot(xs[:1], ys[:1], marker=marker, color=color, markersize=7, fillstyle="none")
            continue
        axes.annotate(
            "",
            xy=(xs[1], ys[1]),
            xytext=(xs[0], ys[0]),
            arrowprops={"arrowstyle": "-|>", "color": color, "shrinkA": 0, "shrinkB": 0, **style},
        )


def draw_view(axes: Axes, view: View, scene: Scene, cube: pin.SE3, q: np.ndarray) -> None:
    scenario = scene.scenario
    for edge in box_edges(cube, scenario.cube.size):
        axes.plot(*view.project(edge), color=BOX_COLOR, linewidth=1.2, alpha=0.7)
    for chain in arm_points(scene, q):
        axes.plot(*view.project(chain), color=ARM_COLOR, linewidth=2.5, marker="o", markersize=3)
    hooks = [cube * hook for hook in scenario.cube.hooks()]
    hands = scene.hand_placements(q)
    standoff = TaskOptions().standoffs[0]
    edges = box_edges(cube, scenario.cube.size)
    label_y = max(view.project(edge)[1].max() for edge in edges) + LABEL_GAP_M
    for side, hook, hand, approach in zip(SIDES, hooks, hands, scene.approach):
        draw_frame(axes, view, hook, HOOK_AXIS_M, {"linewidth": 3.0})
        draw_frame(axes, view, hand, HAND_AXIS_M, {"linewidth": 1.2, "linestyle": "--"})
        direction = hand.rotation @ approach  # the approach, in the world
        outward = -direction.copy()
        outward[2] = 0.0  # the pre-grasp the task tries first: straight out, level
        outward /= np.linalg.norm(outward)
        start = hand.translation + standoff * outward
        xs, ys = view.project(np.array([start, hand.translation]))
        axes.annotate(  # on top of the axes it may run along (the Nextage's y)
            "",
            xy=(xs[1], ys[1]),
            xytext=(xs[0], ys[0]),
            arrowprops={"arrowstyle": "->", "color": APPROACH_COLOR, "linewidth": 1.6},
            zorder=4,
        )
        axes.plot(xs[:1], ys[:1], marker="D", color=APPROACH_COLOR, markersize=5, zorder=4)
        lx, _ = view.project(hook.translation - 0.02 * hook.rotation[:, 1])
        frame = getattr(scene.robot, side).frame
        axes.text(
            lx[0],
            label_y,
            f"{side} hook\n{frame}",
            ha="center",
            va="center",
            fontsize=8,
            bbox={"boxstyle": "round", "facecolor": "white", "edgecolor": "0.8", "alpha": 0.9},
        )
    centre = cube.translation
    span = 0.5 * max(scenario.cube.size) + 0.12
    cx, cy = view.project(centre)
    axes.set_xlim(cx[0] - span, cx[0] + span)
    axes.set_ylim(cy[0] - span, cy[0] + span)
    axes.set_aspect("equal")
    axes.set_title(view.title, fontsize=10)
    axes.set_xlabel(view.right_label)
    axes.set_ylabel(view.up_label)
    # The page's horizontal axis is -y: tick labels show y itself.
    axes.xaxis.set_major_formatter(lambda value, _: f"{-value:.2f}")
    axes.yaxis.set_major_formatter(lambda value, _: f"{value:.2f}")
    axes.grid(True, color="0.92")


def legend_handles() -> list[Line2D]:
    handles = [
        Line2D([], [], color=color, linewidth=3.0, label=f"hook {name}")
        for name, color in zip("xyz", AXIS_COLORS)
    ]
    handles.append(
        Line2D(
            [],
            [],
            color="0.2",
            linewidth=1.2,
            linestyle="--",
            label="hand frame x, y, z (dashed)",
        )
    )
    handles.append(
        Line2D(
            [],
            [],
            color=APPROACH_COLOR,
            linewidth=1.6,
            marker="D",
            markersize=5,
            label="approach: pre-grasp (3 cm out) to grasp",
        )
    )
    handles.append(
        Line2D(
            [],
            [],
            color=ARM_COLOR,
            linewidth=2.5,
            marker="o",
            markersize=3,
            label="arm joints, to the hand frame",
        )
    )
    handles.append(Line2D([], [], color=BOX_COLOR, linewidth=1.2, label="the box at the start"))
    handles.append(
        Line2D(
            [],
            [],
            color="0.2",
            marker="o",
            linestyle="",
            fillstyle="none",
            label="axis toward the viewer (x: away)",
        )
    )
    return handles


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--scenario", default="default", help="a name in assets/scenarios/ or a .toml path"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=PROJECT / "assets" / "figures" / "frames" / "hooks.png",
        help="the PNG to write (default: assets/figures/frames/hooks.png)",
    )
    parser.add_argument("--seed", type=int, default=None, help="the grasp's restarts' seed")
    parser.add_argument("--assets", metavar="DIR", default=None, help="the model files' folder")
    args = parser.parse_args(argv)

    scenario = load_scenario(scenario_path(args.scenario, Path.cwd()))
    scene = Scene(scenario, ensure_assets(args.assets).package_dir)
    seed = scenario.seed if args.seed is None else args.seed
    grasp = solve_grasp(scene, scenario.cube_start, rng=np.random.default_rng(seed))
    if not grasp.ok:
        print(f"no grasp at the start: {grasp.reason}: {grasp.message}", file=sys.stderr)
        return 1

    command = "python examples/draw_hooks.py" + "".join(
        f" {shlex.quote(a)}" for a in (sys.argv[1:] if argv is None else argv)
    )
    robot = scene.robot.name.replace("_", " ").title()
    title = (
        f"{robot}: the box's hooks and the hand frames at the grasp of the start "
        f"(scenario {scenario.name})"
    )
    figure = new_figure(10.0, 5.4, f"{command} (grasp {grasp.reason}, seed {seed})")
    engine = figure.get_layout_engine()  # room above the panels for the title
    left, bottom, width, height = engine.get()["rect"]
    engine.set(rect=(left, bottom + LEGEND_ROOM, width, height - TITLE_ROOM - LEGEND_ROOM))
    figure.text(0.5, 1 - TITLE_ROOM / 2, title, ha="center", va="center", fontsize=11)
    panels = figure.subplots(1, 2)
    for axes, view in zip(panels, VIEWS):
        draw_view(axes, view, scene, scenario.cube_start.se3(), grasp.q)
    figure.legend(
        handles=legend_handles(),
        loc="upper center",
        bbox_to_anchor=(0.5, bottom + LEGEND_ROOM),
        ncols=4,
        fontsize=8,
        frameon=False,
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    written = save(
        figure, args.out.parent, args.out.stem, title=title, source=command, formats=("png",)
    )
    print(f"wrote {written[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
