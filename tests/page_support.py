"""What the page's tests share (tests/test_panels.py without a browser, tests/test_browser.py
with one): the bounds on their waits, planner options, and small readings of the server
process. The `app` and `fresh` fixtures that use them are in tests/conftest.py."""

from __future__ import annotations

import os
from pathlib import Path

from workbench.planner import CarryOptions

WAIT = 300.0
"""The bound on every wait, which only a hung test reaches: each wait returns as soon as
its condition holds (a job's end, a redraw), however slow a busy machine makes it."""
LONG_PLAN = {"lift": 0.0, "margin_xy": 0.3, "time_limit": 300.0, "max_iterations": 1_000_000}
"""The planner panel's inputs (the carry's options, the task plan's time limit) with no way
over the wall: the planner searches until cancelled."""
PLAN_TIME = 600.0
"""The tests' time limit for plans that must succeed, which a busy machine never reaches
(it bounds the whole task plan, and the worker yields the CPU to everything else): the
iteration cap bounds a test's plan, so that its verdict does not depend on the speed."""
FAR = (1.3, -0.3)
"""A cube placement on the table, out of the hands' reach."""


def set_plan_options(app, values: dict) -> None:
    """Set the planner panel's inputs (defaults for the fields not in `values`, but a
    time limit that a busy machine never reaches: the iteration cap bounds a test's plan,
    so that its verdict does not depend on the machine's speed), and the seed to 0."""
    defaults = CarryOptions()
    for name in app.planner_panel.option_inputs:
        default = PLAN_TIME if name == "time_limit" else getattr(defaults, name)
        app.planner_panel.set_option(name, values.get(name, default))
    app.state.update(seed=0)


def threads_of(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/task"))


def resident_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS")
