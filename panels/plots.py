"""Plots of a run against its time: uPlot charts in seconds, with units and a cursor.

uPlot reads its x values as Unix time unless told otherwise (":00 :05 :10", "1/1/70"):
here the x scale is plain seconds of the run, each axis names its unit, the top tick keeps
some room, and a vertical line marks the time slider's position. The line is one more
series that is empty (NaN) except at two samples, inserted at the cursor's time, that
span the plot's height. uPlot's autoscale does not skip NaN, so the y range is set from
the run's values.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

PALETTE = ("#1f77b4", "#d62728", "#2ca02c")
CURSOR_COLOR = "#777777"
ASPECT = 1.6
"""Width over height of a chart."""


class TimePlot:
    """One chart: `show(t, *series)` draws a run, `cursor(t)` moves the time line."""

    def __init__(self, gui, title: str, unit: str, labels: Sequence[str]):
        series = [{"label": "time (s)"}]
        series += [
            {"label": label, "stroke": PALETTE[i % len(PALETTE)], "width": 1.5}
            for i, label in enumerate(labels)
        ]
        series.append({"label": "slider", "stroke": CURSOR_COLOR, "width": 1.0, "spanGaps": False})
        empty = tuple(np.zeros(2) for _ in range(len(series)))
        self.handle = gui.add_uplot(
            empty,
            tuple(series),
            title=title,
            scales={"x": {"time": False}},
            axes=({"label": "time (s)"}, {"label": unit, "size": 56}),
            padding=(12, 16, 0, 0),
            aspect=ASPECT,
            visible=False,
        )
        self.unit = unit
        self._t: np.ndarray | None = None
        self._values: tuple[np.ndarray, ...] = ()
        self._cursor: float | None = None
        self._stretched = False

    def show(self, t: np.ndarray, *values: np.ndarray) -> None:
        self._t = np.asarray(t, dtype=float)
        self._values = tuple(np.asarray(v, dtype=float) for v in values)  # NaN: a gap
        self._cursor = None
        low, high = value_range(self._values)
        self.handle.scales = {"x": {"time": False}, "y": {"range": (low, high)}}
        self.cursor(0.0)
        self.handle.visible = True

    def hide(self) -> None:
        self._t, self._values, self._cursor = None, (), None
        self.handle.visible = False

    def lay_out(self) -> None:
        """Have the page lay the chart out again (while it shows a run).

        viser's uPlot wrapper can leave a chart that has just appeared without its axes'
        ticks (in about one headless run in five) until its size changes, and a change
        in its first seconds may not take: a height changed by a ten-millionth, now and
        then, lays them out (a chart's whole redraw, not its data's)."""
        if self._t is None:
            return
        self._stretched = not self._stretched
        self.handle.aspect = ASPECT * (1.0 + 1e-7) if self._stretched else ASPECT

    def cursor(self, at: float) -> None:
        """Draw the time line at `at` seconds (nothing is sent if it is already there)."""
        if self._t is None or at == self._cursor:
            return
        self._cursor = at
        self.handle.data = with_cursor(self._t, self._values, at)


def with_cursor(t: np.ndarray, values: Sequence[np.ndarray], at: float) -> tuple[np.ndarray, ...]:
    """The columns (t, *values, line) with two samples at `at` added: the other series
    take their interpolated value there, the line spans their range (NaN elsewhere)."""
    at = float(np.clip(at, t[0], t[-1]))
    k = int(np.searchsorted(t, at))
    x = np.concatenate([t[:k], [at, at], t[k:]])
    columns = [x]
    for value in values:
        here = float(np.interp(at, t, value))
        columns.append(np.concatenate([value[:k], [here, here], value[k:]]))
    low, high = value_range(values)
    line = np.full(len(x), np.nan)
    line[k : k + 2] = (low, high)
    columns.append(line)
    return tuple(columns)


def value_range(values: Sequence[np.ndarray]) -> tuple[float, float]:
    """The y range shown: from 0 (or below, if a value is) to 5% above the largest."""
    finite = [v[np.isfinite(v)] for v in values]
    low = min([0.0, *(float(v.min()) for v in finite if len(v))])
    high = max([0.0, *(float(v.max()) for v in finite if len(v))])
    return low, high + 0.05 * (high - low) if high > low else low + 1.0
