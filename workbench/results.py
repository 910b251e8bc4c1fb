"""The pipeline's stages, and what every stage's result says about itself.

A stage is a plain function that returns a frozen result dataclass; every such result
answers the same four questions (`StageResult`): did it work (`ok`), if not why (`reason`,
a short machine-readable word, and `message`, a sentence for people), and what it measured
(`figures()`). The benchmark, the command line and the recorder read a result only through
these, so a stage's figures are written once, by the stage.

No numpy, no pinocchio here: the command line and the recordings listing import this.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

STAGES = ("grasp", "plan", "trajectory", "control")
"""Every stage, in the order they run."""


@runtime_checkable
class StageResult(Protocol):
    """What every stage's result has (each stage's result dataclass, e.g. `TaskPlan`)."""

    @property
    def ok(self) -> bool:
        """The stage worked (as it says: the `verify_*` functions check it independently)."""
        ...

    @property
    def reason(self) -> str:
        """ "ok", or a short word for why not (the same vocabulary everywhere)."""
        ...

    @property
    def message(self) -> str:
        """A sentence for people."""
        ...

    def figures(self) -> dict:
        """What the stage measured, as JSON-able data (numbers, bools, strings, None,
        lists and dicts of them): the figures the benchmark's report, ``workbench run`` and
        the recording's sidecar show. `ok`, `reason` and `message` are not among them."""
        ...


def said_once(word: str, message: str) -> str:
    """`message` without a leading "`word`: " (a message that starts with its own reason
    word, "collision: ...", reads "collision: collision: ..." after the reason)."""
    head, colon, rest = message.partition(": ")
    return rest if colon and head.strip().lower() == word.strip().lower() else message


def stages_through(last: str | list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """The stages to run for `last` (a name, or several: the latest counts)."""
    names = [last] if isinstance(last, str) else list(last)
    unknown = [name for name in names if name not in STAGES]
    if unknown or not names:
        raise ValueError(f"unknown stage {unknown or names}: choose from {', '.join(STAGES)}")
    return STAGES[: max(STAGES.index(name) for name in names) + 1]
