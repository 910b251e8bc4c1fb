"""Figures of benchmark files (`workbench bench --json`): sweeps, verdicts, distributions.

A bench file holds one run of a case file (``{"stages", "cases", "summary"}``) or a sweep
(``{"sweep": {"setting", "values"}, "runs": [one run per value]}``); every case entry
holds, per stage, `verified` and `reason` (the grasp stage per end: ``start``, ``goal``).
Nothing here names a stage, a phase or a reason: they are read from the file, so stages
or per-phase entries added later are drawn as they come.

- `sweep_figure` (the report's Figures 5 and 6): the share of verified runs and the
  median and interquartile range of chosen fields against the swept value, one line per
  file (e.g. ``carry.bidirectional=true`` and ``=false``);
- `verdict_figure` (its Figure 9, as a stacked bar rather than a pie): per case (or per
  swept value) how many runs were verified and how many failed, for which reason;
- `time_figure`: the time of each stage (and of any timed part inside one);
- `spread_figure`: the final cube error and the joint tracking error of delivered runs.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.ticker import MaxNLocator

from workbench.plots.style import (
    ERROR_COLOR,
    FAILURE_COLORS,
    FORMATS,
    OK_COLOR,
    field_label,
    new_figure,
    quartiles,
    save,
)

OK = "ok"
ERROR = "error"
SPREAD_FIELDS = (
    "final_position_error_m",
    "final_yaw_error_rad",
    "tracking_rms_rad",
    "tracking_max_rad",
)
"""Fields whose spread over runs `spread_figure` draws, from whichever stage has them."""
MANY_CASES = 40
"""Above this many cases, the verdict figure draws one bar for all of them."""


class PlotError(ValueError):
    """A file the plots cannot use (names the file and what is wrong)."""


@dataclass(frozen=True)
class BenchFile:
    """A bench file read: its runs (one per swept value, or one), and where it came from."""

    path: Path
    command: str | None
    """The command that wrote it (bench files record it; older ones do not)."""
    stages: tuple[str, ...]
    setting: str | None
    """The swept setting, or None."""
    values: tuple[str, ...]
    """The swept values, in order (one empty string when nothing was swept)."""
    runs: tuple[tuple[dict, ...], ...]
    """The case entries of each value's run."""

    @property
    def entries(self) -> Iterator[dict]:
        for run in self.runs:
            yield from run

    @property
    def source(self) -> str:
        """What the caption says the data is."""
        command = self.command or "command not recorded"
        return f"{command}  ({self.path.name})"

    def common_settings(self) -> dict[str, str]:
        """The settings every entry shares, the swept one left out."""
        shared: dict[str, str] | None = None
        for entry in self.entries:
            settings = {k: str(v) for k, v in entry.get("settings", {}).items()}
            settings.pop(self.setting, None)
            shared = (
                settings
                if shared is None
                else {k: v for k, v in shared.items() if settings.get(k) == v}
            )
        return shared or {}


def load_bench(path: Path, data: dict) -> BenchFile:
    """A bench file from its parsed JSON; `PlotError` when it is not one."""
    if "sweep" in data:
        sweep = data["sweep"]
        runs = data.get("runs")
        if not isinstance(sweep, dict) or not isinstance(runs, list) or not runs:
            raise PlotError(f"{path}: a sweep needs 'sweep' and a non-empty 'runs' list")
        values = tuple(str(v) for v in sweep.get("values", ()))
        if len(values) != len(runs):
            raise PlotError(f"{path}: {len(values)} swept values but {len(runs)} runs")
        setting = str(sweep.get("setting"))
    elif "cases" in data:
        runs, values, setting = [data], ("",), None
    else:
        raise PlotError(f"{path}: not a bench file (no 'cases' or 'sweep')")
    for run in runs:
        if not isinstance(run.get("cases"), list):
            raise PlotError(f"{path}: a run without a 'cases' list")
    stages = runs[0].get("stages")
    if not isinstance(stages, list) or not stages:
        raise PlotError(f"{path}: a run without its 'stages' list")
    return BenchFile(
        path=path,
        command=data.get("command"),
        stages=tuple(stages),
        setting=setting,
        values=values,
        runs=tuple(tuple(run["cases"]) for run in runs),
    )


# ---------------------------------------------------------------------------- verdicts


def verdict(entry: dict, stages: Sequence[str]) -> str:
    """`ok` when every stage was verified, else `<stage>: <reason>` of the first stage that
    was not (`error` when the case raised before it got there)."""
    for stage in stages:
        part = entry.get(stage)
        if not isinstance(part, dict):
            return ERROR if "error" in entry else f"{stage}: missing"
        reason = _failure(part)
        if reason is not None:
            return f"{stage}: {reason}"
    return ERROR if "error" in entry else OK


def _failure(part: dict) -> str | None:
    """Why a stage entry is not verified (None when it is); nested entries (the grasp's
    ends) fail with their first failing member."""
    if "verified" in part:
        if part["verified"]:
            return None
        reason = part.get("reason")
        return "not verified" if reason in (None, OK) else str(reason)
    for value in part.values():
        if isinstance(value, dict):
            reason = _failure(value)
            if reason is not None:
                return reason
    return None


def lookup(entry: dict, key: str):
    """The value at `stage.field` (or deeper: `grasp.start.seconds`), or None."""
    value = entry
    for part in key.split("."):
        if not isinstance(value, dict):
            return None
        value = value.get(part)
    return value if isinstance(value, (int, float)) and not isinstance(value, bool) else None


def variant_labels(files: Sequence[BenchFile], labels: Sequence[str | None] = ()) -> list[str]:
    """A legend label per file: the one given (None: none given), else the settings in
    which the files differ (``carry.bidirectional=false``), else the file's name."""
    settings = [f.common_settings() for f in files]
    keys = sorted({k for s in settings for k in s})
    differing = [k for k in keys if len({s.get(k) for s in settings}) > 1]
    result = []
    for index, (file, own) in enumerate(zip(files, settings)):
        if index < len(labels) and labels[index] is not None:
            result.append(labels[index])
        elif differing:
            result.append(", ".join(f"{k}={own.get(k, 'default')}" for k in differing))
        else:
            result.append(file.path.stem)
    return result


# ---------------------------------------------------------------------------- sweep


def default_metrics(files: Sequence[BenchFile]) -> list[str]:
    """The last stage's time, and its iterations when it counts them."""
    stage = files[0].stages[-1]
    metrics = [f"{stage}.seconds"]
    if any(lookup(e, f"{stage}.iterations") is not None for f in files for e in f.entries):
        metrics.append(f"{stage}.iterations")
    return metrics


def sweep_figure(
    files: Sequence[BenchFile],
    out: Path,
    *,
    metrics: Sequence[str] = (),
    labels: Sequence[str | None] = (),
    xlabel: str | None = None,
    formats=FORMATS,
) -> list[Path]:
    """Success and the median/IQR of each metric against the swept value, a line per file."""
    setting = files[0].setting
    metrics = list(metrics) or default_metrics(files)
    for metric in metrics:
        if not any(lookup(e, metric) is not None for f in files for e in f.entries):
            fields = sorted(
                f"{stage}.{k}"
                for stage in files[0].stages
                for k, v in next(files[0].entries, {}).get(stage, {}).items()
                if lookup({k: v}, k) is not None
            )
            raise PlotError(
                f"--metric {metric}: no run holds it (numbers found: {', '.join(fields)})"
            )
    names = variant_labels(files, labels)
    numeric = all(_number(v) is not None for f in files for v in f.values)
    categories = list(dict.fromkeys(v for f in files for v in f.values))

    def position(value: str) -> float:
        return _number(value) if numeric else float(categories.index(value))

    positions = [position(v) for f in files for v in f.values]
    log_x = numeric and min(positions) > 0 and max(positions) / min(positions) >= 20
    runs_per_value = sorted({len(run) for f in files for run in f.runs})
    per_value = "/".join(str(n) for n in runs_per_value)
    title = f"{setting} swept: verified runs and {', '.join(metrics)}"
    source = "; ".join(f.source for f in files)
    figure = new_figure(7.5, 2.4 * (1 + len(metrics)) + 0.4, source)
    axes = figure.subplots(1 + len(metrics), 1, sharex=True, squeeze=False)[:, 0]
    figure.suptitle(f"{setting}: success and cost ({per_value} runs per value and variant)")
    for index, (file, name) in enumerate(zip(files, names)):
        color = f"C{index}"
        x = np.array([position(v) for v in file.values])
        rates = [100.0 * _share_ok(run, file.stages) for run in file.runs]
        axes[0].plot(x, rates, "o-", color=color, label=name)
        for ax, metric in zip(axes[1:], metrics):
            label, factor = field_label(metric)
            stats = np.array([quartiles(_verified_values(run, file, metric)) for run in file.runs])
            stats *= factor
            ax.fill_between(x, stats[:, 0], stats[:, 2], color=color, alpha=0.18, lw=0)
            ax.plot(x, stats[:, 1], "o-", color=color, label=f"{name}: median, IQR")
            ax.set_ylabel(label)
    axes[0].set_ylabel("verified runs (%)")
    axes[0].set_ylim(-5, 105)
    axes[0].set_title("share of runs verified", fontsize=9)
    for ax, metric in zip(axes[1:], metrics):
        ax.set_title(f"{metric}: median and interquartile range of verified runs", fontsize=9)
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    if log_x:
        axes[-1].set_xscale("log")
    if numeric:
        ticks = sorted(set(positions))
        axes[-1].set_xticks(ticks, [f"{t:g}" for t in ticks])
        axes[-1].minorticks_off()
    else:
        axes[-1].set_xticks(range(len(categories)), categories)
    axes[-1].set_xlabel((xlabel or f"{setting} (swept)") + (", log scale" if log_x else ""))
    name = f"sweep-{setting}"
    return save(figure, out, name, title=title, source=source, formats=formats)


def _share_ok(run: Sequence[dict], stages) -> float:
    return sum(verdict(e, stages) == OK for e in run) / len(run) if run else math.nan


def _verified_values(run: Sequence[dict], file: BenchFile, metric: str) -> list[float]:
    values = (lookup(e, metric) for e in run if verdict(e, file.stages) == OK)
    return [v for v in values if v is not None]


def _number(text: str) -> float | None:
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


# ---------------------------------------------------------------------------- verdicts


def verdict_figure(file: BenchFile, out: Path, *, formats=FORMATS) -> list[Path]:
    """Per case (per swept value for a sweep): runs verified and runs failed, by reason."""
    if file.setting is not None:
        groups = [(f"{file.setting}={v}", run) for v, run in zip(file.values, file.runs)]
        what = f"per value of {file.setting}"
    else:
        cases = list(dict.fromkeys(e.get("name", "?") for e in file.runs[0]))
        if len(cases) > MANY_CASES:
            groups = [(f"all {len(cases)} cases", file.runs[0])]
        else:
            groups = [(c, [e for e in file.runs[0] if e.get("name") == c]) for c in cases]
        what = "per case"
    counts = [Counter(verdict(e, file.stages) for e in entries) for _, entries in groups]
    total = Counter()
    for count in counts:
        total.update(count)
    failures = sorted((r for r in total if r != OK), key=lambda r: (-total[r], r))
    order = ([OK] if OK in total else []) + failures
    colors = {OK: OK_COLOR, ERROR: ERROR_COLOR}
    for index, reason in enumerate(r for r in failures if r != ERROR):
        colors[reason] = FAILURE_COLORS[index % len(FAILURE_COLORS)]

    ok_total, runs_total = total[OK], sum(total.values())
    title = (
        f"Verdicts {what}: {ok_total} of {runs_total} runs verified "
        f"({100 * ok_total / max(runs_total, 1):.0f}%)"
    )
    figure = new_figure(9.0, max(2.6, 1.2 + 0.28 * len(groups)), file.source)
    ax = figure.subplots()
    y = np.arange(len(groups))
    left = np.zeros(len(groups))
    for reason in order:
        widths = np.array([count.get(reason, 0) for count in counts], dtype=float)
        ax.barh(y, widths, left=left, color=colors[reason], label=f"{reason} ({total[reason]})")
        left += widths
    for row, count in enumerate(counts):
        runs = sum(count.values())
        ax.text(left[row] + 0.05, row, f"{count.get(OK, 0)}/{runs}", va="center", fontsize=7)
    ax.set_yticks(y, [g for g, _ in groups], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("runs (cases x seeds)")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlim(0, max(left.max(), 1) * 1.12)
    ax.grid(True, axis="x", alpha=0.3)
    figure.legend(loc="outside right upper", fontsize=8, title="verdict (first failing stage)")
    figure.suptitle(title)
    return save(
        figure,
        out,
        f"verdicts-{file.path.stem}",
        title=title,
        source=file.source,
        formats=formats,
    )


# ---------------------------------------------------------------------------- distributions


def timed_parts(entry: dict, stages: Sequence[str]) -> Iterator[tuple[str, float, bool]]:
    """(part, seconds, verified) of every stage and of every timed entry nested in one
    (the grasp's ends, per-phase entries): whatever holds a `seconds` number. A part
    without a verdict of its own (a phase) has its stage's."""
    for stage in stages:
        part = entry.get(stage)
        if isinstance(part, dict):
            yield from _timed(stage, part, True)


def _timed(label: str, part: dict, enclosing_ok: bool) -> Iterator[tuple[str, float, bool]]:
    ok = _failure(part) is None if "verified" in part else enclosing_ok
    seconds = part.get("seconds")
    if isinstance(seconds, (int, float)) and not isinstance(seconds, bool):
        yield label, float(seconds), ok
    for key, value in part.items():
        if isinstance(value, dict):
            yield from _timed(f"{label}.{key}", value, ok)
        elif isinstance(value, list):
            for index, item in enumerate(value):
                if isinstance(item, dict):
                    yield from _timed(f"{label}.{item.get('name', index)}", item, ok)


def time_figure(file: BenchFile, out: Path, *, formats=FORMATS) -> list[Path]:
    """Box plots of the time of each stage (and timed part) over the file's runs."""
    parts: dict[str, tuple[list[float], list[float]]] = {}
    for entry in file.entries:
        for label, seconds, ok in timed_parts(entry, file.stages):
            good, bad = parts.setdefault(label, ([], []))
            (good if ok else bad).append(seconds)
    if not parts:
        return []
    labels = list(parts)
    title = f"Time per stage over {sum(1 for _ in file.entries)} runs"
    figure = new_figure(max(6.0, 0.9 * len(labels) + 2.5), 4.2, file.source)
    ax = figure.subplots()
    good = [parts[label][0] for label in labels]
    positions = np.arange(1, len(labels) + 1)
    drawn = [i for i, values in enumerate(good) if values]
    if drawn:
        ax.boxplot(
            [good[i] for i in drawn],
            positions=positions[drawn],
            widths=0.5,
            showfliers=False,
            medianprops={"color": "black"},
        )
    rng = np.random.default_rng(0)  # jitter only: the same file gives the same figure
    for index, label in enumerate(labels):
        for values, style in ((parts[label][0], "o"), (parts[label][1], "x")):
            if values:
                x = positions[index] + rng.uniform(-0.15, 0.15, len(values))
                color = "C0" if style == "o" else "C3"
                ax.plot(x, values, style, color=color, ms=3, alpha=0.6)
    ax.plot([], [], "o", color="C0", ms=3, label="verified (box: quartiles, whiskers 1.5 IQR)")
    ax.plot([], [], "x", color="C3", ms=3, label="not verified")
    turned = len(labels) > 5  # long lists of parts: labels at an angle
    alignment = "right" if turned else "center"
    ax.set_xticks(positions, labels, rotation=30 if turned else 0, ha=alignment)
    ax.set_yscale("log")
    ax.set_ylabel("wall time (s), log scale")
    ax.set_xlabel("stage (and timed parts within it)")
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    figure.suptitle(title)
    return save(
        figure,
        out,
        f"times-{file.path.stem}",
        title=title,
        source=file.source,
        formats=formats,
    )


def spread_figure(file: BenchFile, out: Path, *, formats=FORMATS) -> list[Path]:
    """Final cube error and tracking error of the verified runs, one panel per field."""
    keys = [
        f"{stage}.{name}"
        for stage in file.stages
        for name in SPREAD_FIELDS
        if any(lookup(e, f"{stage}.{name}") is not None for e in file.entries)
    ]
    if not keys:
        return []
    verified = [e for e in file.entries if verdict(e, file.stages) == OK]
    title = f"Delivery and tracking errors of the {len(verified)} verified runs"
    figure = new_figure(2.3 * len(keys) + 1.0, 3.6, file.source)
    axes = figure.subplots(1, len(keys), squeeze=False)[0]
    rng = np.random.default_rng(0)
    for ax, key in zip(axes, keys):
        label, factor = field_label(key)
        values = [factor * v for e in verified if (v := lookup(e, key)) is not None]
        if values:
            ax.boxplot([values], widths=0.5, showfliers=False, medianprops={"color": "black"})
            ax.plot(1 + rng.uniform(-0.12, 0.12, len(values)), values, "o", ms=3, alpha=0.6)
        ax.set_xticks([1], [f"n = {len(values)}"])
        ax.set_ylabel(label)
        ax.set_title(key.split(".")[-1], fontsize=8)
        ax.grid(True, axis="y", alpha=0.3)
    figure.suptitle(title)
    return save(
        figure,
        out,
        f"errors-{file.path.stem}",
        title=title,
        source=file.source,
        formats=formats,
    )


def read_json(path: Path) -> dict:
    """A JSON file's object, or `PlotError` naming the file."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise PlotError(f"{path}: cannot read it ({error.strerror or error})") from None
    except json.JSONDecodeError as error:
        raise PlotError(f"{path}: not JSON ({error})") from None
    if not isinstance(data, dict):
        raise PlotError(f"{path}: expected a JSON object")
    return data
