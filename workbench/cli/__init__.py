"""`workbench`: the command line, and the composition root that wires the stages together.

One module per part: `arguments` (the parser: every command and option; its docstring is
the help's summary), `run`, `bench` and `commands` (the handlers), `inputs` (what is checked
before any work), `terminal` and `signals` (where output goes, exit codes, stopping).
"""

from __future__ import annotations

import signal
import sys

from rich.console import Console

from workbench import assets as model_files
from workbench.cli.arguments import build_parser
from workbench.cli.signals import Stopped, exit_code_of, signals_stop_like_interrupts
from workbench.cli.terminal import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_USAGE,
    STDOUT,
    Terminal,
    UsageError,
)

# What a command needs (the stages: pinocchio, coal, pybullet; rerun; rich's tables and
# progress bars) is imported in its handler, so that `workbench --help` and `workbench
# recordings` start at once; tests/test_cli.py checks that importing this package loads none.

__all__ = [
    "EXIT_FAILED",
    "EXIT_INTERRUPTED",
    "EXIT_USAGE",
    "STDOUT",
    "Stopped",
    "Terminal",
    "UsageError",
    "build_parser",
    "exit_code_of",
    "main",
]


def main(argv: list[str] | None = None) -> int:
    """Run the `workbench` command with `argv` (default: the process's); its exit code."""
    terminal = Terminal(
        out=Console(highlight=False, soft_wrap=True),
        err=Console(stderr=True, highlight=False, soft_wrap=True),
    )
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as stop:  # argparse printed the usage and the problem on stderr
        return stop.code if isinstance(stop.code, int) else EXIT_USAGE
    if not hasattr(args, "handler"):
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    args.argv = list(sys.argv[1:] if argv is None else argv)  # quoted in what it writes
    if getattr(args, "json", None) == STDOUT:  # stdout holds the JSON only
        terminal = Terminal(out=terminal.err, err=terminal.err)
    try:
        with signals_stop_like_interrupts():
            return args.handler(args, terminal)
    except model_files.AssetsCorrupt as error:
        terminal.error("model files do not verify", str(error))
        return EXIT_USAGE
    except model_files.ModelFileError as error:
        terminal.error("model file error", str(error))
        return EXIT_USAGE
    except model_files.AssetsNotFound as error:
        terminal.error("model files not found", str(error))
        return EXIT_USAGE
    except ValueError as error:  # ScenarioError, OptionError and UsageError among them
        terminal.error("scenario error" if _is_scenario_error(error) else "error", str(error))
        return EXIT_USAGE
    except OSError as error:  # e.g. the disk filled up while writing a result
        terminal.error("error", str(error))
        return EXIT_FAILED
    except KeyboardInterrupt as interrupt:  # Ctrl-C, or Stopped (SIGTERM, SIGHUP)
        terminal.err.print(f"interrupted ({signal.Signals(exit_code_of(interrupt) - 128).name})")
        return exit_code_of(interrupt)


def _is_scenario_error(error: Exception) -> bool:
    """Whether `error` is a `ScenarioError`, without importing workbench.scenario (and
    pinocchio) for the question: when that module was never imported, none was raised."""
    scenario = sys.modules.get("workbench.scenario")
    return scenario is not None and isinstance(error, scenario.ScenarioError)
