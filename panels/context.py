"""What the panels share: the server they draw on, the state, and the page's services.

`WorkbenchApp` builds one `PageContext` before any panel and hands it to each; a panel
reaches the state, the jobs and the worker through it, never through the app or another
panel (what one panel needs of another, the app passes to its constructor). `ORDER`
keeps the panels' folders in reading order on the page whatever order they are built in.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import viser

from panels.jobs import JobRunner
from panels.library import ScenarioLibrary
from panels.live import LivePlan, LiveRun
from panels.notify import Notifier
from panels.renderer import Renderer
from panels.runner import PipelineRunner
from panels.state import WorkbenchState
from workbench.recordings import RecordingBudget

ORDER = {"Scene": 1.0, "Planner": 2.0, "Trajectory and simulation": 3.0, "Run": 4.0}
"""Where each panel's folder goes (smallest first; the status line, 0, above them)."""


@dataclass(frozen=True)
class PageContext:
    server: viser.ViserServer
    state: WorkbenchState
    """The one truth of what the page shows (panels.state)."""
    notifier: Notifier
    jobs: JobRunner
    """The preview thread: grasp previews, obstacle moves, Undo, loads."""
    runner: PipelineRunner
    """The worker process's jobs: Plan, Build trajectory, Simulate, Run all."""
    renderer: Renderer
    live_plan: LivePlan
    live_run: LiveRun
    library: ScenarioLibrary
    assets_dir: Path
    recordings_dir: Path
    recording_budget: RecordingBudget
