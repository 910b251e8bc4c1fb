"""Where the commands write (results to stdout, the rest to stderr), their exit codes, and
the small output helpers they share."""

from __future__ import annotations

import shlex
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console
from rich.markup import escape

from workbench.files import strict_json, write_text_atomically

if TYPE_CHECKING:
    from rich.progress import Progress


EXIT_FAILED = 1
"""A stage or a check failed."""


EXIT_USAGE = 2
"""The input was wrong: a bad scenario or option, missing or damaged model files, an output
path that cannot be written."""


EXIT_INTERRUPTED = 130
"""Stopped by Ctrl-C (128 + SIGINT, as shells report it)."""


STDOUT = "-"
"""``--json -``: the JSON goes to stdout, and what is printed for people to stderr."""


class UsageError(ValueError):
    """Bad input that the command line finds itself (an output path, a folder to list)."""


@dataclass(frozen=True)
class Terminal:
    """Where the commands write: results to `out` (stdout), errors, warnings and progress
    to `err` (stderr), so that ``workbench bench ... > table.txt`` keeps the errors on the
    terminal."""

    out: Console
    err: Console

    def error(self, title: str, message: str) -> None:
        self.err.print(f"[red]{title}[/red]: {escape(message)}")

    def warn(self, title: str, message: str) -> None:
        self.err.print(f"[yellow]{title}[/yellow]: {escape(message)}")


def command_line(args) -> str:
    return shlex.join(["workbench", *args.argv])


def progress_bar(terminal: Terminal) -> Progress:
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
    )

    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=terminal.err,
        transient=True,
        disable=not terminal.err.is_terminal,  # a log file gets no bar (nor blank lines)
    )


def write_json(path: str | Path, data: dict) -> None:
    """Strict JSON (NaN and infinities as null) to `path` whole or not at all, or to stdout
    for ``-``."""
    text = strict_json(data)
    if str(path) == STDOUT:
        sys.stdout.write(text)
        sys.stdout.flush()
    else:
        write_text_atomically(path, text)
