"""Figures by command: benchmarks and runs as PNG and SVG, from the files they leave.

`workbench plot FILE... --out DIR` (and `workbench run --figures DIR`) land here. Plotting
never enters the stages: it reads what `workbench bench --json` and the recorder wrote,

- a bench file (JSON): `benchmarks.py` (sweeps, verdicts, times, errors);
- a recording (.rrd), or its JSON sidecar: `runs.py` (joints, path, torques, tracking),

and writes each figure as ``DIR/<name>.png`` and ``.svg``, titled, its axes labelled with
units, and the data's origin (the command that wrote a bench file, or the recording) in a
caption and in the files' metadata. matplotlib (the ``plots`` extra) is imported here
only, never by the core.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from workbench.plots.benchmarks import (
    BenchFile,
    PlotError,
    load_bench,
    read_json,
    spread_figure,
    sweep_figure,
    time_figure,
    verdict_figure,
)
from workbench.plots.runs import RUN_FIGURES, run_figures
from workbench.plots.style import FORMATS
from workbench.readback import RecordingError, read_recording

__all__ = [
    "FORMATS",
    "RUN_FIGURES",
    "PlotError",
    "plot_files",
    "plot_recording",
]


def plot_files(
    paths: Sequence[str | Path],
    out: str | Path,
    *,
    metrics: Sequence[str] = (),
    labels: Sequence[str] = (),
    xlabel: str | None = None,
    formats: Sequence[str] = FORMATS,
) -> list[Path]:
    """Every figure that fits the files given; returns the files written.

    Sweeps of the same setting share one figure (a line per file, labelled by `labels`,
    else by the settings in which the files differ); every bench file also gets its
    verdicts and, when not a sweep, its time and error spreads; every recording its
    per-run figures (prefixed with the recording's name when there are several)."""
    out = Path(out)
    formats = _check_formats(formats)
    benches: list[BenchFile] = []
    recordings: list[Path] = []
    for path in map(Path, paths):
        if path.suffix == ".rrd":
            recordings.append(path)
            continue
        data = read_json(path)
        if "format" in data and "file" in data and "planned_stages" in data:  # a sidecar
            if not data.get("file"):
                raise PlotError(f"{path}: the sidecar names no recording file")
            recordings.append(path.with_name(str(data["file"])))
        elif "stages" in data and isinstance(data["stages"], dict):
            raise PlotError(
                f"{path}: a run report holds no time series; plot the run's recording "
                "instead (workbench plot recordings/NAME.rrd, or workbench run --figures DIR)"
            )
        else:
            benches.append(load_bench(path, data))
    if not benches and not recordings:
        raise PlotError("no files to plot")

    written: list[Path] = []
    sweeps: dict[str, list[BenchFile]] = {}
    for bench in benches:
        if bench.setting is not None:
            sweeps.setdefault(bench.setting, []).append(bench)
    if len(labels) > len(benches):
        raise PlotError(f"{len(labels)} labels for {len(benches)} bench file(s)")
    for group in sweeps.values():
        indexes = [benches.index(b) for b in group]
        group_labels = [labels[i] if i < len(labels) else None for i in indexes]
        written += sweep_figure(
            group, out, metrics=metrics, labels=group_labels, xlabel=xlabel, formats=formats
        )
    for bench in _unique_stems(benches):
        written += verdict_figure(bench, out, formats=formats)
        if bench.setting is None:
            written += time_figure(bench, out, formats=formats)
            written += spread_figure(bench, out, formats=formats)
    for path in recordings:
        prefix = f"{path.stem}-" if len(recordings) > 1 else ""
        written += plot_recording(path, out, prefix=prefix, formats=formats)
    return written


def plot_recording(
    path: str | Path,
    out: str | Path,
    *,
    source: str | None = None,
    prefix: str = "",
    formats: Sequence[str] = FORMATS,
) -> list[Path]:
    """The per-run figures of one recording (`source`: what the captions say made it; the
    recording's name by default); returns the files written."""
    try:
        run = read_recording(path)
    except RecordingError as error:
        raise PlotError(str(error)) from None
    formats = _check_formats(formats)
    return run_figures(run, Path(out), source=source, prefix=prefix, formats=formats)


def _unique_stems(benches: list[BenchFile]) -> list[BenchFile]:
    """The bench files, refusing two of the same name (their figures would overwrite)."""
    seen: dict[str, Path] = {}
    for bench in benches:
        stem = bench.path.stem
        if stem in seen:
            raise PlotError(
                f"{bench.path} and {seen[stem]} have the same name: their figures "
                "(verdicts-<name>...) would overwrite each other; rename one"
            )
        seen[stem] = bench.path
    return benches


def _check_formats(formats: Sequence[str]) -> tuple[str, ...]:
    formats = tuple(f.strip().lower().lstrip(".") for f in formats if f.strip())
    unknown = [f for f in formats if f not in FORMATS]
    if unknown or not formats:
        known = ", ".join(FORMATS)
        raise PlotError(f"figure format(s) {', '.join(unknown) or '(none)'}: expected {known}")
    return formats
