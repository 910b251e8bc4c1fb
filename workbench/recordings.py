"""The recordings in a folder: their names, their sidecars, the listing.

A recording is ``<dir>/<scenario>-<UTC time>-<seed>.rrd`` (``_2``, ``_3``... appended when
that name is taken) with its JSON sidecar ``<name>.json`` beside it; a run that did not get
to its end is kept as ``<name>.incomplete.rrd`` (see workbench/record/recorder.py, which writes
them). This module reads and names them without importing rerun (or numpy, or pinocchio),
so that ``workbench recordings`` and the page's folder logic start at once.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from workbench.files import IN_CHECKOUT, PROJECT_DIR
from workbench.results import STAGES

SIDECAR_FORMAT = 2
"""The sidecar's layout (its "format"): 2 since its "metrics" are each stage's `figures()`
(the benchmark's names: ``plan.ik_calls``, not ``plan.carry.stats.ik_calls``)."""
INCOMPLETE = ".incomplete"
"""Marks the name of a recording whose run did not get to its end."""
PLAN_TIMELINE = "plan_iteration"
PATH_TIMELINE = "path_waypoint"
SIM_TIMELINE = "sim_time"
"""The recordings' timelines: the carry search's iterations, the task's waypoints, the
simulated time (the recorder writes them, `readback` reads them)."""
_NAME = re.compile(
    r"^(?P<scenario>.+)-(?P<time>\d{8}T\d{6}Z)-(?P<seed>\d+)(?:_\d+)?(?:\.incomplete)?$"
)
_TIME_FORMAT = "%Y%m%dT%H%M%SZ"


def default_recordings_dir() -> Path:
    """``recordings/`` in the project root of a checkout; for an installed package, in the
    current folder."""
    return (PROJECT_DIR if IN_CHECKOUT else Path.cwd()) / "recordings"


@dataclass(frozen=True)
class StageVerdict:
    """What a stage said about its own result."""

    name: str
    ok: bool
    reason: str
    message: str


@dataclass(frozen=True)
class RecordingInfo:
    """One recording in a folder, from its sidecar (or from its file name when that is bad)."""

    path: Path
    scenario: str | None
    seed: int | None
    utc_time: str | None
    """ISO 8601, e.g. 2026-01-31T12:00:00Z."""
    stages: tuple[StageVerdict, ...] = ()
    duration_s: float | None = None
    """Wall time of the run, first event to close."""
    sim_duration_s: float | None = None
    size_bytes: int = 0
    planned: tuple[str, ...] = STAGES
    """The stages the run was to run."""
    problem: str | None = None
    """Why the sidecar could not be used ("no sidecar", "corrupt sidecar: ..."), else None."""
    failure: str | None = None
    """Why the recording's file is not whole (the sidecar's "failure": the file and the
    cause, such as a full disk), else None."""

    @property
    def ok(self) -> bool:
        """Every planned stage ran and succeeded."""
        done = {s.name: s.ok for s in self.stages}
        return all(done.get(name, False) for name in self.planned)

    @property
    def incomplete(self) -> bool:
        """The run did not get to its end (its file is named ``<name>.incomplete.rrd``)."""
        return self.path.stem.endswith(INCOMPLETE)

    @property
    def verdict(self) -> str:
        """A short verdict: "ok", the first failing stage and its reason, or "incomplete"
        (with the stage that was cut short, when one was)."""
        failed = next((stage for stage in self.stages if not stage.ok), None)
        if self.failure:
            return f"incomplete (recording failed: {self.failure})"
        if self.incomplete:
            return "incomplete" + (f" ({failed.name}: {failed.reason})" if failed else "")
        if failed is not None:
            return f"{failed.name}: {failed.reason}"
        if self.ok:
            return "ok"
        return "unknown" if self.problem else "incomplete"


def recording_name(scenario: str, started: datetime, seed: int) -> str:
    """`<scenario>-<UTC time>-<seed>`, the scenario's name made safe for a file name."""
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", scenario).strip("._") or "scenario"
    return f"{safe}-{started.astimezone(timezone.utc).strftime(_TIME_FORMAT)}-{int(seed)}"


def list_recordings(directory: str | Path | None = None) -> list[RecordingInfo]:
    """The finished recordings in `directory` (default `default_recordings_dir()`), oldest
    first. A recording whose sidecar is missing or unreadable is listed with what its file
    name tells, and `problem` says why; unfinished `.part` files are not listed."""
    directory = Path(directory) if directory is not None else default_recordings_dir()
    if not directory.is_dir():
        return []
    infos = [_recording_info(path) for path in directory.glob("*.rrd") if path.is_file()]
    return sorted(infos, key=lambda info: (info.utc_time or "", info.path.name))


def format_recordings(infos: Sequence[RecordingInfo]) -> str:
    """A plain table of recordings, for `workbench recordings`."""
    if not infos:
        return "no recordings"
    rows = [("file", "scenario", "seed", "utc time", "duration", "verdict")]
    for info in infos:
        rows.append(
            (
                info.path.name,
                info.scenario or "?",
                "?" if info.seed is None else str(info.seed),
                info.utc_time or "?",
                "?" if info.duration_s is None else f"{info.duration_s:.1f} s",
                info.verdict + (f" ({info.problem})" if info.problem else ""),
            )
        )
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return "\n".join(
        "  ".join(cell.ljust(width) for cell, width in zip(row, widths)).rstrip() for row in rows
    )


def _recording_info(path: Path) -> RecordingInfo:
    match = _NAME.match(path.stem)
    known = {"scenario": None, "seed": None, "utc_time": None}
    if match:
        stamp = datetime.strptime(match["time"], _TIME_FORMAT).replace(tzinfo=timezone.utc)
        known = {
            "scenario": match["scenario"],
            "seed": int(match["seed"]),
            "utc_time": stamp.strftime("%Y-%m-%dT%H:%M:%SZ"),
        }
    size = path.stat().st_size
    sidecar = path.with_suffix(".json")
    try:
        data = json.loads(sidecar.read_text(encoding="utf-8"))
        if not isinstance(data, dict):
            raise ValueError("not a JSON object")
        stages = tuple(
            StageVerdict(str(name), bool(v["ok"]), str(v["reason"]), str(v.get("message", "")))
            for name, v in dict(data.get("stages") or {}).items()
        )
        return RecordingInfo(
            path=path,
            scenario=_typed(data.get("scenario"), str, known["scenario"]),
            seed=_typed(data.get("seed"), int, known["seed"]),
            utc_time=_typed(data.get("utc_time"), str, known["utc_time"]),
            stages=stages,
            duration_s=_typed(data.get("duration_s"), float, None),
            sim_duration_s=_typed(data.get("sim_duration_s"), float, None),
            size_bytes=size,
            planned=tuple(str(n) for n in data.get("planned_stages") or STAGES),
            failure=_typed(data.get("failure"), str, None),
        )
    except FileNotFoundError:
        problem = "no sidecar"
    except (OSError, ValueError, TypeError, KeyError, AttributeError) as error:
        problem = f"corrupt sidecar: {type(error).__name__}: {error}"
    return RecordingInfo(path=path, size_bytes=size, problem=problem, **known)


def _typed(value, kind, default):
    if kind is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if kind is int and isinstance(value, bool):
        return default
    return value if isinstance(value, kind) else default


def incomplete_path(path: Path) -> Path:
    """Where the recording `path` is kept when its run did not get to its end."""
    return path.with_name(f"{path.stem}{INCOMPLETE}{path.suffix}")


def reserve_path(path: Path) -> Path:
    """`path`, or `<stem>_2<suffix>`, `_3`... when it (or its incomplete name) is taken;
    its partial file (`<name>.part`) is created here, exclusively, so that two recorders
    started in the same second (threads or processes) never write to the same file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    candidate, number = path, 1
    while True:
        if not candidate.exists() and not incomplete_path(candidate).exists():
            try:
                with open(candidate.with_name(candidate.name + ".part"), "x"):
                    return candidate
            except FileExistsError:
                pass
        number += 1
        candidate = path.with_name(f"{path.stem}_{number}{path.suffix}")


@dataclass(frozen=True)
class RecordingBudget:
    """How many recordings a folder keeps: at most `count` of them and `megabytes` in all
    (None: no bound). The oldest go first (`prune_recordings`)."""

    count: int | None = 20
    megabytes: float | None = 500.0

    def __post_init__(self) -> None:
        if self.count is not None and self.count < 0:
            raise ValueError(f"RecordingBudget.count: must be 0 or more, not {self.count}")
        if self.megabytes is not None and not self.megabytes >= 0:
            raise ValueError(f"RecordingBudget.megabytes: must be 0 or more, not {self.megabytes}")


def prune_recordings(directory: str | Path, budget: RecordingBudget) -> list[RecordingInfo]:
    """Remove the oldest recordings of `directory` (each with its sidecar) until what is
    left fits `budget`; the recordings removed, oldest first."""
    infos = list_recordings(directory)
    total = sum(info.size_bytes + _sidecar_bytes(info.path) for info in infos)
    limit = None if budget.megabytes is None else budget.megabytes * 1e6
    removed = []
    while infos and (
        (budget.count is not None and len(infos) > budget.count)
        or (limit is not None and total > limit)
    ):
        oldest = infos.pop(0)
        total -= oldest.size_bytes + _sidecar_bytes(oldest.path)
        oldest.path.unlink(missing_ok=True)
        oldest.path.with_suffix(".json").unlink(missing_ok=True)
        removed.append(oldest)
    return removed


def _sidecar_bytes(path: Path) -> int:
    try:
        return path.with_suffix(".json").stat().st_size
    except OSError:
        return 0
