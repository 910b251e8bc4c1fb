"""The browser workbench: one viser panel per module.

`serve(...)` is what `workbench serve` runs; `WorkbenchApp` builds the same server
in-process (tests, scripts). See panels/app.py for the threads and the shared state.
"""

from panels.app import WorkbenchApp, serve
from panels.jobs import Job, JobOutcome, JobRunner
from panels.library import ScenarioAccessError, ScenarioLibrary, plain_name

__all__ = [
    "Job",
    "JobOutcome",
    "JobRunner",
    "ScenarioAccessError",
    "ScenarioLibrary",
    "WorkbenchApp",
    "plain_name",
    "serve",
]
