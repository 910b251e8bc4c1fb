"""What every figure shares: the canvas, the caption naming the data, saving, phases, labels.

Figures are `matplotlib.figure.Figure` objects drawn without pyplot (no global figure
registry, no GUI backend): `savefig` renders PNG with Agg and SVG with matplotlib's SVG
writer. The SVG keeps its text as text, so a figure's title, axis labels and legend can be
searched for (the tests do), and the data's origin is written twice: in a caption under
the plot and in the files' metadata (PNG text chunk, SVG <metadata>).
"""

from __future__ import annotations

import io
import math
import textwrap
from collections.abc import Sequence
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from workbench.files import written_atomically

FORMATS = ("png", "svg")
DPI = 100
CAPTION_CHAR_IN = 0.059
"""Width of one caption character (monospace, 7 pt), in inches."""
MAX_POINTS = 1600
"""Points per drawn line at most: 1 kHz series are reduced to per-bin minima and maxima."""

_TAB10 = tuple(matplotlib.colors.to_hex(c) for c in matplotlib.colormaps["tab10"].colors)
OK_COLOR = _TAB10[2]
"""Green: verified."""
ERROR_COLOR = "#222222"
FAILURE_COLORS = tuple(_TAB10[i] for i in (3, 1, 4, 5, 6, 7, 8, 9, 0))
"""Failure reasons, most frequent first (never green)."""
PHASE_COLORS = _TAB10
PHASE_ALPHA = 0.11


def new_figure(width: float, height: float, source: str) -> Figure:
    """A figure (inches) with room at the bottom for the caption ``data: <source>`` (each
    ``; ``-separated source on its own lines), constrained layout above it."""
    width_chars = max(40, int(width / CAPTION_CHAR_IN) - 2)
    lines = [
        line
        for part in caption(source).split("; ")
        for line in textwrap.wrap(
            part, width_chars, subsequent_indent="    ", break_on_hyphens=False
        )
    ] or [""]
    caption_in = 0.08 + 0.13 * len(lines)
    figure = Figure(figsize=(width, height + caption_in), dpi=DPI)
    bottom = caption_in / (height + caption_in)
    figure.set_layout_engine("constrained", rect=(0, bottom, 1, 1 - bottom))
    figure.text(
        0.006,
        0.04 / (height + caption_in),
        "\n".join(lines),
        ha="left",
        va="bottom",
        fontsize=7,
        family="monospace",
        color="0.35",
    )
    return figure


def save(
    figure: Figure,
    out: Path,
    name: str,
    *,
    title: str,
    source: str,
    formats: Sequence[str] = FORMATS,
) -> list[Path]:
    """Write `out/name.<format>` for each format; returns the paths written."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    metadata = {"Title": title, "Description": caption(source)}
    for extension in formats:
        path = out / f"{name}.{extension}"
        if extension == "png":
            _save_png(figure, path, metadata)
        else:
            settings = {"svg.fonttype": "none", "svg.hashsalt": "workbench"}  # text as text
            # Date None: the same data gives the same file.
            with matplotlib.rc_context(settings), written_atomically(path) as partial:
                figure.savefig(partial, format="svg", metadata={**metadata, "Date": None})
        written.append(path)
    return written


def _save_png(figure: Figure, path: Path, metadata: dict[str, str]) -> None:
    """A 256-colour PNG: a third of the size of matplotlib's RGBA one for line plots (the
    README's figures stay small), the metadata in text chunks. Pillow comes with
    matplotlib."""
    from PIL import Image, PngImagePlugin

    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    buffer.seek(0)
    with Image.open(buffer) as image:
        palette = image.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT)
    info = PngImagePlugin.PngInfo()
    for key, value in {**metadata, "Software": f"matplotlib {matplotlib.__version__}"}.items():
        info.add_itxt(key, value)
    with written_atomically(path) as partial:
        palette.save(partial, format="PNG", pnginfo=info)


def caption(source: str) -> str:
    return f"data: {source}"


# ---------------------------------------------------------------------------- labels


_UNITS = (
    ("_seconds", "s", 1.0),
    ("seconds", "s", 1.0),
    ("_s", "s", 1.0),
    ("_m", "mm", 1e3),
    ("_rad", "mrad", 1e3),
    ("_ratio", "%", 100.0),
    ("_rate", "%", 100.0),
)


def field_label(key: str) -> tuple[str, float]:
    """`stage.field` -> (axis label with its unit, factor from the JSON's SI value), e.g.
    ``plan.first_path_seconds`` -> ("plan: first path (s)", 1), ``control.final_position_
    error_m`` -> ("control: final position error (mm)", 1000)."""
    parts = key.split(".")
    name = parts[-1]
    suffix, unit, factor = next((u for u in _UNITS if name.endswith(u[0])), (name, "", 1.0))
    words = (name[: -len(suffix)].strip("_") or "time") if unit else name
    words = words.replace("_", " ").replace("rms", "RMS")
    prefix = ".".join(parts[:-1])
    label = f"{prefix}: {words}" if prefix else words
    return (f"{label} ({unit})" if unit else label), factor


# ---------------------------------------------------------------------------- phases


def phase_colors(phases: Sequence[tuple[str, float, float]]) -> dict[str, str]:
    """A color per phase name, in the order the phases first appear."""
    colors: dict[str, str] = {}
    for name, _, _ in phases:
        if name not in colors:
            colors[name] = PHASE_COLORS[len(colors) % len(PHASE_COLORS)]
    return colors


def shade_phases(axes, phases, colors: dict[str, str]) -> None:
    for name, start, end in phases:
        axes.axvspan(start, end, color=colors[name], alpha=PHASE_ALPHA, lw=0, zorder=0)


def phase_legend(figure: Figure, colors: dict[str, str]) -> None:
    if not colors:
        return
    handles = [Patch(color=c, alpha=3 * PHASE_ALPHA, label=n) for n, c in colors.items()]
    figure.legend(
        handles=handles,
        loc="outside right upper",
        title="phases (shaded)",
        fontsize=8,
        title_fontsize=8,
        frameon=False,
    )


# ---------------------------------------------------------------------------- data


def envelope(t: np.ndarray, values: np.ndarray, points: int = MAX_POINTS):
    """(t, values) reduced to at most about `points` rows: in each time bin, the rows where
    some column has its minimum or maximum, so that peaks survive (a stride would drop
    them) and every column stays drawn at the same times. values: (k, m)."""
    k, m = values.shape
    if k <= points:
        return t, values
    edges = np.linspace(0, k, max(1, points // (2 * m)) + 1).astype(int)
    rows = [np.array([0, k - 1])]
    for start, end in zip(edges[:-1], edges[1:]):
        block = values[start:end]
        rows += [start + np.argmin(block, axis=0), start + np.argmax(block, axis=0)]
    take = np.unique(np.concatenate(rows))
    return t[take], values[take]


def quartiles(values: Sequence[float]) -> tuple[float, float, float]:
    """(25th percentile, median, 75th percentile), NaN for no values."""
    if len(values) == 0:
        return math.nan, math.nan, math.nan
    q1, median, q3 = np.percentile(np.asarray(values, dtype=float), [25, 50, 75])
    return float(q1), float(median), float(q3)
