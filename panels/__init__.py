"""The browser workbench: one viser panel per module, the heavy stages in a worker process.

`serve(...)` is what `workbench serve` runs; `WorkbenchApp` builds the same server
in-process (tests, scripts). See panels/app.py for the processes, the threads and the
shared state.

The names below are imported on first use, so that the worker process (panels.stage_worker),
which imports this package, never imports viser.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "WorkbenchApp": "panels.app",
    "serve": "panels.app",
    "Job": "panels.jobs",
    "JobOutcome": "panels.jobs",
    "JobRunner": "panels.jobs",
    "ScenarioAccessError": "panels.library",
    "ScenarioExists": "panels.library",
    "ScenarioLibrary": "panels.library",
    "default_scenarios_dir": "panels.library",
    "plain_name": "panels.library",
    "StageWorker": "panels.stage_worker",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'panels' has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)
