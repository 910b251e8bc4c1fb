"""`workbench`: the command line, and the composition root that wires the stages together.

    workbench serve [SCENARIO]          the browser workbench (viser)
    workbench run [SCENARIO]            run the pipeline headless, print what each stage did
    workbench bench --cases FILE        benchmark a case file, write JSON
    workbench plot FILE... --out DIR    figures of bench JSON files and recordings
    workbench assets fetch | check      the robot and scene model files
    workbench robots                    the robot profiles, and whether their model files are here
    workbench recordings                list the .rrd recordings
    workbench cases random ...          generate a random case file

SCENARIO is a name in assets/scenarios/ (default: "default") or a path to a .toml file.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import importlib
import math
import shlex
import signal
import sys
import tempfile
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console
from rich.markup import escape

from workbench import assets as model_files
from workbench.files import strict_json, write_text_atomically
from workbench.options import NON_NEGATIVE, OptionError, Range

if TYPE_CHECKING:
    from rich.progress import Progress

# What a command needs (the stages: pinocchio, coal, pybullet; rerun; rich's tables and
# progress bars) is imported in its handler, so that `workbench --help` and `workbench
# recordings` start at once; tests/test_cli.py checks that importing this module loads none.

EXIT_FAILED = 1
"""A stage or a check failed."""
EXIT_USAGE = 2
"""The input was wrong: a bad scenario or option, missing or damaged model files, an output
path that cannot be written."""
EXIT_INTERRUPTED = 130
"""Stopped by Ctrl-C (128 + SIGINT, as shells report it)."""
STDOUT = "-"
"""``--json -``: the JSON goes to stdout, and what is printed for people to stderr."""


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""What stops a command the way Ctrl-C does: Ctrl-C, `kill` (and `timeout`, systemd,
docker stop), and the terminal closing. The exit code is 128 + the signal's number."""


class Stopped(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised in the main thread as Ctrl-C's KeyboardInterrupt is, so that
    a command stops for them as it does for Ctrl-C (workers reaped, partial files marked)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def exit_code_of(interrupt: BaseException) -> int:
    """128 + the signal that stopped the command, as shells report it (Ctrl-C: 130)."""
    return 128 + getattr(interrupt, "signum", signal.SIGINT)


def _raise_stopped(signum, frame):
    raise Stopped(signum)


@contextlib.contextmanager
def _signals_stop_like_interrupts():
    """While the block runs (in the main thread, where signals are handled), SIGTERM and
    SIGHUP raise `Stopped`."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {  # a signal ignored by who started us (nohup: SIGHUP) stays ignored
        signum: signal.signal(signum, _raise_stopped)
        for signum in STOP_SIGNALS[1:]
        if signal.getsignal(signum) is not signal.SIG_IGN
    }
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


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


def main(argv: list[str] | None = None) -> int:
    terminal = Terminal(
        out=Console(highlight=False, soft_wrap=True),
        err=Console(stderr=True, highlight=False, soft_wrap=True),
    )
    parser = _parser()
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
        with _signals_stop_like_interrupts():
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


# ---------------------------------------------------------------------------- arguments


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="workbench", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    commands = parser.add_subparsers(title="commands", metavar="COMMAND")

    def with_assets(command: argparse.ArgumentParser):
        command.add_argument("--assets", metavar="DIR", help="folder holding the model files")
        command.add_argument(
            "--offline", action="store_true", help="never download the model files"
        )

    def with_settings(command: argparse.ArgumentParser):
        command.add_argument(
            "--set",
            dest="settings",
            action="append",
            default=[],
            metavar="STAGE.FIELD=VALUE",
            help="override an option, e.g. plan.max_iterations=200 (repeatable)",
        )
        command.add_argument(
            "--time-limit",
            type=_number(float, _checked_by("workbench.pipeline:PipelineOptions.stage_time_limit")),
            metavar="S",
            help="wall-clock bound on each stage",
        )

    serve = commands.add_parser("serve", help="start the browser workbench")
    serve.add_argument("scenario", nargs="?", default="default")
    serve.add_argument("--host", default="127.0.0.1", help="address to bind (default: loopback)")
    serve.add_argument(
        "--port", type=_number(int, _in_range(Range(1, 65535))), default=8080, help="TCP port"
    )
    serve.add_argument(
        "--scenarios-dir",
        metavar="DIR",
        help="folder the page may load scenarios from and save them to "
        "(default: ~/.local/share/nextage-workbench/scenarios; assets/scenarios/ is listed, "
        "never written)",
    )
    serve.add_argument(
        "--recordings-dir", metavar="DIR", help="where Run all records (default: recordings/)"
    )
    with_assets(serve)
    serve.set_defaults(handler=_serve)

    run = commands.add_parser("run", help="run the pipeline headless")
    run.add_argument("scenario", nargs="?", default="default")
    run.add_argument(
        "--stages",
        default=None,
        help="comma-separated stages; the last implies those before it (default: all)",
    )
    run.add_argument(
        "--seed",
        type=_number(int, _in_range(NON_NEGATIVE)),
        help="random seed (default: the scenario's)",
    )
    run.add_argument("--json", metavar="OUT", help="write the run's report as JSON")
    run.add_argument(
        "--record",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="write a rerun recording of the run (default: on)",
    )
    run.add_argument(
        "--recordings-dir", metavar="DIR", help="where recordings go (default: recordings/)"
    )
    run.add_argument(
        "--rerun-connect", metavar="ADDR", help="also stream to a running rerun viewer"
    )
    run.add_argument("--rerun-spawn", action="store_true", help="also start a rerun viewer")
    run.add_argument(
        "--figures",
        metavar="DIR",
        help="draw the run's figures from its recording into DIR (needs the plots extra)",
    )
    with_settings(run)
    with_assets(run)
    run.set_defaults(handler=_run)

    bench = commands.add_parser("bench", help="benchmark a case file")
    bench.add_argument("--cases", required=True, metavar="FILE", help="case file (TOML)")
    bench.add_argument(
        "--case",
        dest="only",
        action="append",
        default=[],
        metavar="NAME",
        help="run only this case of the file (repeatable)",
    )
    bench.add_argument("--stages", default="grasp", help="comma-separated stages (default: grasp)")
    bench.add_argument(
        "--seeds",
        type=_number(int, _checked_by("workbench.bench:BenchOptions.seeds")),
        default=1,
        help="run each case with seeds 0..N-1",
    )
    bench.add_argument("--json", metavar="OUT", help="write the results as JSON")
    bench.add_argument(
        "--sweep",
        metavar="STAGE.FIELD=V1,V2,...",
        help="run the whole case file once per value of one option",
    )
    bench.add_argument(
        "--reachability",
        type=_number(int, _checked_by("workbench.bench:BenchOptions.reachability_restarts")),
        default=0,
        metavar="N",
        help="also decide each grasp placement's reachability by N random restarts",
    )
    bench.add_argument(
        "--jobs",
        type=_jobs,
        metavar="N|auto",
        help="runs at a time, in worker processes (auto: the usable CPUs; default 1: in "
        "this process); with --ray, the CPUs of the local Ray instance",
    )
    bench.add_argument(
        "--ray",
        nargs="?",
        const="local",
        metavar="ADDRESS",
        help="run as Ray tasks: on a new local instance, or on the cluster at ADDRESS "
        "(auto, host:port, ray://host:10001); needs the cluster extra",
    )
    with_settings(bench)
    with_assets(bench)
    bench.set_defaults(handler=_bench)

    _add_plot_command(commands)

    assets = commands.add_parser("assets", help="the robot and scene model files")
    assets_commands = assets.add_subparsers(title="actions", metavar="ACTION")
    fetch = assets_commands.add_parser("fetch", help="download and verify the model files")
    fetch.add_argument("--dest", metavar="DIR", help="target folder (default: the user cache)")
    fetch.set_defaults(handler=_assets_fetch)
    check = assets_commands.add_parser("check", help="say where the files are and verify them")
    check.add_argument("--assets", metavar="DIR", help="folder to check")
    check.set_defaults(handler=_assets_check)

    robots = commands.add_parser(
        "robots", help="list the robot profiles and whether their model files are available"
    )
    robots.add_argument("--assets", metavar="DIR", help="folder holding the lab's model files")
    robots.set_defaults(handler=_robots)

    recordings = commands.add_parser("recordings", help="list the recordings")
    recordings.add_argument("--dir", default=None, metavar="DIR", help="recordings folder")
    recordings.add_argument(
        "--prune", action="store_true", help="remove the oldest beyond --keep and --max-mb"
    )
    recordings.add_argument(
        "--keep", type=int, default=20, metavar="N", help="recordings --prune keeps (default 20)"
    )
    recordings.add_argument(
        "--max-mb", type=float, default=500.0, metavar="MB", help="their size (default 500)"
    )
    recordings.set_defaults(handler=_recordings)

    _add_cases_command(commands)
    return parser


def _version() -> str:
    """The installed distribution's version (its metadata: the one pyproject.toml sets)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("nextage-workbench")
    except PackageNotFoundError:  # a checkout imported without being installed
        return "unknown (not installed)"


def _add_cases_command(commands) -> None:
    cases = commands.add_parser("cases", help="generate case files")
    actions = cases.add_subparsers(title="actions", metavar="ACTION")
    random = actions.add_parser(
        "random",
        help="write a case file of random placements",
        description="A case file of random start and goal placements of the cube, resting on "
        "the table clear of the obstacles; its first lines name the command that writes it "
        "again.",
    )
    random.add_argument("--scenario", default="default", help="a scenario name or .toml path")
    random.add_argument("--count", type=int, required=True, help="how many cases")
    random.add_argument("--seed", type=int, required=True, help="the random generator's seed")
    random.add_argument("--out", required=True, metavar="FILE", help="the case file to write")
    random.add_argument("--prefix", default="random", help="case names are PREFIX-000...")
    for name, unit in (("x", "m"), ("y", "m"), ("yaw", "rad")):
        random.add_argument(
            f"--{name}",
            type=float,
            nargs=2,
            metavar=("LOW", "HIGH"),
            help=f"range of {name} ({unit}; default: workbench.cases.PlacementRegion's)",
        )
    random.add_argument(
        "--goal-y",
        type=float,
        nargs=2,
        metavar=("LOW", "HIGH"),
        help="range of the goal's y, when it differs from the start's (--y)",
    )
    random.add_argument(
        "--graspable",
        action="store_true",
        help="keep only placements with a verified grasp (needs the model files)",
    )
    random.set_defaults(handler=_cases_random)


def _number(kind: type, check: Callable[[float], object]) -> Callable[[str], float]:
    """An argparse type: `kind(text)`, then `check(value)`, which raises `OptionError` when
    the value is out of range; argparse names the option in its message and exits with 2."""
    expected = "an integer" if kind is int else "a number"

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {expected}, not {text!r}") from None
        try:
            check(value)
        except OptionError as error:
            raise argparse.ArgumentTypeError(error.problem) from None
        return value

    return parse


def _checked_by(option: str) -> Callable[[float], object]:
    """A check by the options dataclass that holds the value (``module:Class.field``): the
    value is checked by making that class with it, the same check the page and the API
    get. Imported when used, so that `workbench --help` stays light."""
    module, _, name = option.partition(":")
    owner, _, field = name.partition(".")
    return lambda value: getattr(importlib.import_module(module), owner)(**{field: value})


def _jobs(text: str) -> int:
    """``--jobs``: a count of processes, or ``auto`` for the CPUs this process may use."""
    if text == "auto":
        from workbench.workers import usable_cpus

        return usable_cpus()
    try:
        return _number(int, _checked_by("workbench.workers:LocalProcesses.jobs"))(text)
    except argparse.ArgumentTypeError as error:
        if "expected" in str(error):
            raise argparse.ArgumentTypeError(f"expected an integer or auto, not {text!r}") from None
        raise


def _in_range(allowed: Range) -> Callable[[float], object]:
    return lambda value: allowed.check("value", value)


def _settings(pairs: list[str]) -> tuple[tuple[str, str], ...]:
    """``--set STAGE.FIELD=VALUE`` pairs, each checked here, before anything runs."""
    settings = []
    for pair in pairs:
        key, equals, value = (part.strip() for part in pair.partition("="))
        if not equals or not key:
            raise UsageError(f"--set {pair}: expected STAGE.FIELD=VALUE")
        _check_setting(key, value, f"--set {pair}")
        settings.append((key, value))
    return tuple(settings)


def _sweep(text: str | None) -> tuple[str | None, list[str | None]]:
    """``--sweep STAGE.FIELD=V1,V2,...``: the setting and its values, each checked here."""
    if text is None:
        return None, [None]
    key, equals, values = (part.strip() for part in text.partition("="))
    swept = [value.strip() for value in values.split(",") if value.strip()]
    if not equals or not key or not swept:
        raise UsageError(f"--sweep {text}: expected STAGE.FIELD=V1,V2,...")
    for value in swept:
        _check_setting(key, value, f"--sweep {text}: {key}={value}")
    return key, swept


def _check_setting(key: str, value: str, shown: str) -> None:
    """Apply one setting to the default options, which check it: the same check as the
    page's and the API's. Raises `UsageError` starting with `shown`."""
    from workbench.pipeline import PipelineOptions, apply_setting

    try:
        apply_setting(PipelineOptions(), key, value)
    except OptionError as error:
        raise UsageError(f"{shown}: {error.problem}") from None


def _add_plot_command(commands) -> None:
    plot = commands.add_parser(
        "plot",
        help="draw figures (PNG, SVG) of bench JSON files and recordings",
        description="Figures of bench files (workbench bench --json: sweeps, verdicts, "
        "times, errors) and of recordings (.rrd or its .json sidecar: joints, path, torques, "
        "tracking), each with the command that produced its data. Needs matplotlib "
        '(pip install -e ".[plots]").',
    )
    plot.add_argument("files", nargs="+", metavar="FILE", help="bench JSON, .rrd or sidecar")
    plot.add_argument("--out", required=True, metavar="DIR", help="folder for the figures")
    plot.add_argument(
        "--metric",
        action="append",
        default=[],
        metavar="STAGE.FIELD",
        help="what sweep figures show against the swept value, e.g. plan.iterations "
        "(repeatable; default: the last stage's seconds, and its iterations)",
    )
    plot.add_argument(
        "--label",
        action="append",
        default=[],
        metavar="TEXT",
        help="legend label of each bench file, in order "
        "(default: the settings in which the files differ)",
    )
    plot.add_argument("--xlabel", metavar="TEXT", help="x-axis label of sweep figures")
    plot.add_argument(
        "--format", default="png,svg", metavar="EXT,...", help="png, svg or both (default)"
    )
    plot.set_defaults(handler=_plot)


def _plot(args, terminal: Terminal) -> int:
    plots = _plots_module()
    out = _writable_folder(Path(args.out), "--out")
    written = plots.plot_files(
        args.files,
        out,
        metrics=args.metric,
        labels=args.label,
        xlabel=args.xlabel,
        formats=args.format.split(","),
    )
    for path in written:
        terminal.out.print(f"wrote {escape(str(path))}")
    if not written:
        terminal.error(
            "no figures",
            f"nothing in {', '.join(args.files)} to draw (a recording cut short, or of a run "
            "that neither planned nor simulated?); nothing written",
        )
        return EXIT_FAILED
    return 0


def _plots_module():
    """workbench.plots, or a message saying how to install matplotlib."""
    try:
        import workbench.plots as plots
    except ImportError as error:
        raise UsageError(
            f'figures need matplotlib ({error}): python -m pip install -e ".[plots]"'
        ) from None
    return plots


def _command_line(args) -> str:
    return shlex.join(["workbench", *args.argv])


def _output_file(path: str, option: str) -> Path:
    """Check, before any work, that a result can be written to `path`: its folder is made
    when missing and must take a file (``-``: stdout, always writable)."""
    target = Path(path)
    if path == STDOUT:
        return target
    if target.is_dir():
        raise UsageError(f"{option} {path}: is a folder; give a file name")
    _writable_folder(target.parent, f"{option} {path}")
    return target


def _writable_folder(folder: Path, option: str, make: bool = True) -> Path:
    """Make `folder` if missing (unless not `make`: it must exist) and check that a file
    can be created in it (by creating one: permission bits say nothing to root, an
    immutable folder refuses root too)."""
    if folder.exists() and not folder.is_dir():
        raise UsageError(f"{option}: {folder} is not a folder")
    if not make and not folder.exists():
        raise UsageError(f"{option}: {folder}: no such folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".workbench-write-check-"):
            pass
    except OSError as error:
        raise UsageError(
            f"{option}: cannot write in {folder} ({error.strerror or error})"
        ) from None
    return folder


def _stages(text: str | None):
    from workbench.results import STAGES, stages_through

    if text is None:
        return STAGES
    try:
        return stages_through([stage.strip() for stage in text.split(",") if stage.strip()])
    except ValueError as error:
        raise UsageError(f"--stages {text}: {error}") from None


def _assets(args, terminal: Terminal) -> model_files.Assets:
    """The model files, found (or fetched) and every file verified, before any work."""
    with _progress(terminal) as progress:
        task = None

        def on_progress(done: int, total: int, name: str):
            nonlocal task
            if task is None:
                terminal.err.print("model files not found: fetching them into the user cache")
                task = progress.add_task("fetching model files", total=total)
            progress.update(task, completed=done, description=name)

        found = model_files.ensure_assets(
            args.assets, offline=args.offline, on_progress=on_progress
        )
    if task is not None:
        terminal.err.print(f"model files fetched and verified in {found.root}")
    return found


def _progress(terminal: Terminal) -> Progress:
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


def _scenario(reference: str):
    from workbench.cases import scenario_path
    from workbench.scenario import load_scenario

    return load_scenario(scenario_path(reference, Path.cwd()))


# ---------------------------------------------------------------------------- commands


def _run(args, terminal: Terminal) -> int:
    from workbench.events import StageFinished, StageStarted
    from workbench.pipeline import pipeline_options, run_pipeline
    from workbench.scene import Scene

    scenario = _scenario(args.scenario)
    stages = _stages(args.stages)
    options = pipeline_options(_settings(args.settings), args.time_limit)
    report_path = _output_file(args.json, "--json") if args.json else None
    if args.record:
        _writable_folder(_recordings_dir(args.recordings_dir), "--recordings-dir")
    plots = _figures_module(args)
    found = _assets(args, terminal)
    scene = Scene(scenario, found.package_dir)
    out = terminal.out
    out.print(
        f"scenario [bold]{escape(scenario.name)}[/bold] ({escape(str(scenario.source))}), "
        f"stages {', '.join(stages)}"
    )

    recorder = _recorder(args, scene, stages)
    running = [stages[0]]

    def on_event(event):
        if recorder is not None:
            recorder(event)
        if isinstance(event, StageStarted):
            running[0] = event.name
        if isinstance(event, StageFinished):
            _print_stage(out, event.name, event.result)

    cancel = threading.Event()
    stopped_by: list[int] = []
    report = None
    try:
        with _first_interrupt_cancels(cancel, stopped_by, terminal):
            try:
                report = run_pipeline(
                    scene, stages, options, seed=args.seed, on_event=on_event, cancel=cancel
                )
            finally:  # (a signal now only cancels: the recording is closed whole)
                recording = recorder.close() if recorder is not None else None
    except KeyboardInterrupt as interrupt:  # the second signal: stop at once
        cancel.set()
        stopped_by.append(exit_code_of(interrupt) - 128)
    if recorder is not None:
        for problem in (*recorder.warnings, *recorder.errors):
            terminal.warn("recording", problem)
    if report is None or (cancel.is_set() and not report.ok):
        kept = (
            f"the recording so far is kept as {recording} (incomplete)"
            if recording is not None
            else "nothing was recorded"
        )
        signum = stopped_by[0] if stopped_by else signal.SIGINT
        terminal.err.print(
            f"[red]interrupted[/red] during {running[0]}: {escape(kept)}; no report written "
            f"({signal.Signals(signum).name})"
        )
        return 128 + signum
    failure = recorder.failure if recorder is not None else None
    if failure is not None:
        terminal.error("recording failed", failure)
    elif recording is not None:
        shown = escape(str(recording))
        out.print(f"recording written to {shown} (open it with: rerun {shown})")
    if not report.ok:
        verdict = f"[red]failed[/red] at {report.failed_stage}: {report.reason}"
    elif failure is not None:  # the stages worked; what was asked for was not all written
        verdict = "[red]failed[/red]: the stages worked, their recording did not"
    else:
        verdict = "[green]ok[/green]"
    out.print(f"run {verdict} in {report.seconds:.2f} s (seed {report.seed})")
    if report_path is not None:
        _write_json(report_path, _report_json(scene, report, recorder))
        if args.json != STDOUT:
            out.print(f"report written to {escape(str(report_path))}")
    if plots is not None:
        _draw_run_figures(plots, args, recording, terminal)
    return 0 if report.ok and failure is None else EXIT_FAILED


def _figures_module(args):
    """workbench.plots when the run is to draw figures (checked before the run starts)."""
    if not args.figures:
        return None
    if not args.record:
        raise UsageError("--figures draws the run from its recording: drop --no-record")
    _writable_folder(Path(args.figures), "--figures")
    return _plots_module()


def _draw_run_figures(plots, args, recording, terminal: Terminal) -> None:
    if recording is None:
        terminal.warn("figures", "no recording was written, so no figures")
        return
    try:
        written = plots.plot_recording(recording, args.figures, source=_command_line(args))
    except plots.PlotError as error:  # the run and its files stand; say what went wrong
        terminal.warn("figures", str(error))
        return
    for path in written:
        terminal.out.print(f"figure written to {escape(str(path))}")


@contextlib.contextmanager
def _first_interrupt_cancels(cancel: threading.Event, stopped_by: list[int], terminal: Terminal):
    """While the block runs, the first Ctrl-C (or SIGTERM, SIGHUP) sets `cancel` and is
    noted in `stopped_by`: the running stage stops at its next check, the pipeline returns,
    the recording is closed as incomplete. A second one raises KeyboardInterrupt (`Stopped`)
    as usual. Only in the main thread (signals go there)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_signal(signum, frame):
        if stopped_by:  # the second: stop at once
            raise KeyboardInterrupt if signum == signal.SIGINT else Stopped(signum)
        cancel.set()
        stopped_by.append(signum)
        how = "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name
        terminal.err.print(f"interrupted ({how}): stopping the run (again to stop at once)")

    with _stop_signals_handled_by(on_signal):
        yield


@contextlib.contextmanager
def _stop_signals_handled_by(handler):
    """While the block runs, `handler` receives STOP_SIGNALS; the previous handlers come
    back after it. An ignored signal (SIGINT of a background job, nohup's SIGHUP) stays so."""
    previous = {
        signum: signal.getsignal(signum)
        for signum in STOP_SIGNALS
        if signal.getsignal(signum) is not signal.SIG_IGN
    }
    for signum in previous:
        signal.signal(signum, handler)
    try:
        yield
    finally:
        for signum, handler_before in previous.items():
            signal.signal(signum, handler_before)


def _recordings_dir(directory: str | None) -> Path:
    from workbench.recordings import default_recordings_dir

    return Path(directory) if directory is not None else default_recordings_dir()


def _recorder(args, scene, stages):
    """The rerun recorder the run's options ask for, or None."""
    if not (args.record or args.rerun_connect or args.rerun_spawn):
        return None
    from workbench.record import Recorder, RecorderOptions

    options = RecorderOptions(
        directory=args.recordings_dir,
        save=args.record,
        connect=args.rerun_connect,
        spawn=args.rerun_spawn,
    )
    return Recorder(scene, seed=args.seed, stages=stages, options=options)


def _print_stage(console: Console, name: str, result) -> None:
    """A stage's verdict, and its figures (`figures()`) as people read them."""
    mark = "[green]ok[/green]" if result.ok else f"[red]{result.reason}[/red]"
    console.print(f"[bold]{name:10s}[/bold] {mark}  {result.message}")
    figures = result.figures()
    if name == "grasp":
        for end in ("start", "goal"):
            grasp = figures[end]
            errors = grasp["hand_errors"]
            position = max(errors["left_position"], errors["right_position"])
            rotation = max(errors["left_rotation"], errors["right_rotation"])
            console.print(
                f"  {end:5s} {'verified' if grasp['ok'] else grasp['reason']:13s} "
                f"{grasp['iterations']:3d} iterations, {grasp['seconds'] * 1e3:6.2f} ms, "
                f"hands off hooks by {position * 1e3:.3f} mm / {rotation * 1e3:.3f} mrad"
            )
    elif name == "plan":
        for phase, done in figures["phases"].items():
            console.print(
                f"  {phase:9s} {done['waypoints']:4d} waypoints {done['seconds']:7.3f} s  "
                f"{done['message']}"
            )
        if figures["nodes"]:  # the carry's search ran (its trees have their roots at least)
            first = figures["first_path_seconds"]
            console.print(
                f"  carry: {figures['iterations']} iterations, {figures['nodes']} nodes, "
                f"{figures['ik_calls']} IK calls, {figures['collision_checks']} collision "
                f"checks; first path {'-' if first is None else f'{first:.3f} s'}, search "
                f"{figures['search_seconds']:.3f} s, shortcut {figures['shortcut_seconds']:.3f} "
                f"s, densify {figures['densify_seconds']:.3f} s"
            )
        # Only a plan that worked was "planned"; a failed one says how long it searched.
        verb = "task planned in" if result.ok else "task planning stopped after"
        console.print(f"  {verb} {figures['seconds']:.3f} s")
    elif name == "trajectory" and math.isfinite(figures["duration_s"]):
        phases = ", ".join(f"{k} {v:.2f}" for k, v in figures["phase_durations_s"].items())
        console.print(
            f"  {figures['duration_s']:.2f} s long ({phases} s), hands within "
            f"{figures['max_hand_deviation_m'] * 1e3:.2f} mm of the grasp, peak velocity "
            f"{figures['max_velocity_ratio']:.0%} and acceleration "
            f"{figures['max_acceleration_ratio']:.0%} of the limits; built in "
            f"{figures['seconds']:.2f} s"
        )
    elif name == "control" and figures["duration_s"] > 0:  # it simulated steps
        f = figures
        console.print(
            f"  cube {f['final_position_error_m'] * 1e3:.1f} mm / "
            f"{f['final_yaw_error_rad']:.3f} rad from the goal, lifted {f['lifted_m'] * 100:.1f} "
            f"cm, slipped {f['max_slip_m'] * 1e3:.1f} mm, {f['obstacle_contacts']} steps "
            "touching an obstacle"
        )
        console.print(
            f"  tracking RMS {f['tracking_rms_rad'] * 1e3:.2f} mrad, max "
            f"{f['tracking_max_rad'] * 1e3:.2f} mrad; {f['duration_s']:.1f} s simulated in "
            f"{f['simulation_wall_s']:.1f} s ({f['real_time_factor']:.1f}x real time; the "
            f"stage {f['wall_s']:.1f} s)"
        )


def _report_json(scene, report, recorder=None) -> dict:
    """The run's report; `recording` says where the recording is and whether it is whole
    (`failure`: why not, naming the file and the cause)."""
    from workbench.bench import stage_summaries

    data = {
        "scenario": report.scenario_name,
        "seed": report.seed,
        "ok": report.ok,
        "reason": report.reason,
        "seconds": report.seconds,
        "stages": stage_summaries(scene, report),
    }
    if recorder is not None:
        data["recording"] = {
            "path": None if recorder.path is None else str(recorder.path),
            "failure": recorder.failure,
            "errors": list(recorder.errors),
        }
    return data


def _bench(args, terminal: Terminal) -> int:
    from workbench.bench import BenchInterrupted, BenchOptions, run_sweep
    from workbench.cases import load_cases

    case_file = load_cases(args.cases)
    cases = case_file.cases
    if args.only:
        unknown = sorted(set(args.only) - {case.name for case in cases})
        if unknown:
            raise UsageError(f"--case: no case named {', '.join(unknown)} in {args.cases}")
        cases = tuple(case for case in cases if case.name in args.only)
    stages = _stages(args.stages)
    settings = _settings(args.settings)
    sweep_key, sweep_values = _sweep(args.sweep)
    workers = _workers(args, terminal, len(sweep_values) * len(cases) * args.seeds)
    results_path = _output_file(args.json, "--json") if args.json else None
    found = _assets(args, terminal)
    variants = [
        BenchOptions(
            stages=stages,
            seeds=args.seeds,
            time_limit=args.time_limit,
            settings=settings + (((sweep_key, value),) if sweep_key else ()),
            reachability_restarts=args.reachability,
        )
        for value in sweep_values
    ]
    labels = [
        f"{sweep_key}={value}" if sweep_key else Path(args.cases).name for value in sweep_values
    ]
    total = len(variants) * len(cases) * args.seeds
    signum = signal.SIGINT  # what stopped the benchmark, if something did
    with _progress(terminal) as progress:
        task = progress.add_task(Path(args.cases).name, total=total)

        def on_progress(done, total, name):
            progress.update(task, completed=done, description=name)

        def on_started(about: dict):
            if about["slots"] > 1:
                startup = about["startup_seconds"]
                terminal.err.print(
                    f"running {total} runs, {about['slots']} at a time ({_scheduler(about)}"
                    + (f", started in {startup:.1f} s)" if startup else ")")
                )

        try:
            runs = run_sweep(
                cases, found.package_dir, variants, on_progress, workers, args.offline, on_started
            )
        except BenchInterrupted as interrupted:
            runs = interrupted.reports
            signum = interrupted.signum
    partial = any(run["partial"] for run in runs)
    if not partial:
        for run, label in zip(runs, labels):
            _print_bench(terminal, run, label)
        _warn_about_parallel_timings(terminal, runs[0]["workers"])
    result = (
        runs[0]
        if not sweep_key
        else {
            "sweep": {"setting": sweep_key, "values": sweep_values},
            "runs": runs,
        }
    )
    result["command"] = _command_line(args)  # figures quote it
    if results_path is not None:
        _write_json(results_path, result)
        shown = "stdout" if args.json == STDOUT else escape(str(results_path))
        if partial:
            terminal.err.print(f"partial results (the runs that finished) written to {shown}")
        elif args.json != STDOUT:
            terminal.out.print(f"results written to {shown}")
    if partial:
        finished = sum(len(run["cases"]) for run in runs)
        planned = sum(run["runs_planned"] for run in runs)
        terminal.err.print(
            f"[red]interrupted[/red]: {finished} of {planned} runs finished, the others stopped"
            + ("" if results_path is not None else "; nothing written")
        )
        return 128 + signum
    retried = [e for run in runs for e in run["cases"] if "retried" in e and "error" not in e]
    for entry in retried:
        terminal.warn(
            "worker died", f"{entry['name']} seed {entry['seed']} was retried {entry['retried']}"
        )
    errors = sum(run["summary"]["errors"] for run in runs)
    unverified = [claim for run in runs for claim in _unverified(run)]
    for claim in unverified:
        terminal.error("check failed", f"{claim} said ok but did not pass its verify function")
    return EXIT_FAILED if errors or unverified else 0


def _workers(args, terminal: Terminal, runs: int):
    """Where the runs run, from --jobs and --ray (checked before any work: Ray installed);
    a warning when --jobs asks for more processes than there are CPUs to run them."""
    from workbench.bench import InThisProcess

    if args.ray is not None:
        from workbench.workers import RayCluster, RayMissing, check_ray_installed

        if args.ray != "local" and args.jobs is not None:
            raise UsageError(
                f"--jobs with --ray {args.ray}: a cluster runs as many runs at a time as it "
                "has CPUs (--jobs sets those of a local instance, --ray without an address)"
            )
        try:
            check_ray_installed()
        except RayMissing as error:
            raise UsageError(str(error)) from None
        _warn_about_jobs(args.jobs, terminal)
        return RayCluster(None if args.ray == "local" else args.ray, args.jobs)
    _warn_about_jobs(args.jobs, terminal)
    if args.jobs is None or args.jobs == 1:
        return InThisProcess()
    from workbench.workers import LocalProcesses

    return LocalProcesses(min(args.jobs, runs))  # a worker more than the runs would idle


def _warn_about_jobs(jobs: int | None, terminal: Terminal) -> None:
    """Say so when --jobs asks for more processes than there are CPUs to run them."""
    from workbench.workers import usable_cpus

    cpus = usable_cpus()
    if jobs is not None and jobs > cpus:
        terminal.warn(
            "--jobs",
            f"{jobs} runs at a time on the {cpus} CPUs this process may use: they share "
            "them (no faster than --jobs auto), and each worker process holds its own models "
            "(~150 MB); at most one worker per run is started",
        )


def _scheduler(workers: dict) -> str:
    if workers["scheduler"] == "ray":
        return f"Ray, {workers['address']}"
    return "local worker processes" if workers["scheduler"] == "processes" else "this process"


def _warn_about_parallel_timings(terminal: Terminal, workers: dict) -> None:
    """Parallel runs share the machine (and its memory bandwidth, caches, turbo): say
    where they ran and that their timings are not a serial run's."""
    if workers["slots"] <= 1:
        return
    load = workers["load_average_at_start"]
    terminal.warn(
        "timings",
        f"{workers['slots']} runs at a time ({_scheduler(workers)}: {workers['processes']} "
        f"worker processes on {', '.join(workers['hosts'])}; load average {load[0]:.2f} at "
        "the start here): each run's seconds were measured in its worker, but runs that share "
        "a loaded machine are slower, so these timings are not comparable with a serial "
        "run's (--jobs 1)",
    )


def _unverified(result: dict) -> list[str]:
    """Every stage of a bench result that said ok and was not verified, as "case seed N
    stage" (a failed stage is a result of the benchmark; a false ok is a failed check)."""
    claims = []
    for entry in result["cases"]:
        where = f"{entry['name']} seed {entry['seed']}"
        for stage in result["stages"]:
            outcome = entry.get(stage)
            if stage == "grasp" and outcome is not None:
                claims += [
                    f"{where} grasp at the {end}"
                    for end in ("start", "goal")
                    if outcome[end]["ok"] and not outcome[end]["verified"]
                ]
            elif outcome is not None and outcome.get("ok") and not outcome.get("verified"):
                claims.append(f"{where} {stage}")
    return claims


def _print_bench(terminal: Terminal, result: dict, title: str) -> None:
    from rich.table import Table

    console = terminal.out
    stages = result["stages"]
    table = Table(title=title, show_lines=False)
    table.add_column("case")
    table.add_column("seed", justify="right")
    for stage in stages:
        table.add_column(stage)
    for entry in result["cases"]:
        cells = []
        for stage in stages:
            if "error" in entry and stage not in entry:
                cells.append(f"[red]error[/red] {entry['error'][:40]}")
            elif stage == "grasp":
                cells.append(
                    " / ".join(_verdict_cell(entry["grasp"][end]) for end in ("start", "goal"))
                )
            elif stage in entry:
                cells.append(_verdict_cell(entry[stage]))
            else:
                cells.append("-")
        table.add_row(entry["name"], str(entry["seed"]), *cells)
    console.print(table)
    summary = Table(title="summary")
    summary.add_column("stage")
    summary.add_column("verified", justify="right")
    summary.add_column("seconds min / median / p95 / max", justify="right")
    summary.add_column("notes")
    for stage in stages:
        row = result["summary"].get(stage, {})
        notes = []
        if "verified_seconds_median" in row:
            notes.append(f"verified cold median {row['verified_seconds_median'] * 1e3:.3f} ms")
        if "warm_seconds_median" in row:
            notes.append(f"warm median {row['warm_seconds_median'] * 1e3:.3f} ms")
        if "verified_of_reachable" in row and row["verified_of_reachable"] is not None:
            notes.append(
                f"{row['verified_of_reachable']:.1%} of {row['reachable']} reachable verified"
            )
        if row.get("verified_of_planned") is not None:
            notes.append(f"{row['verified_of_planned']:.0%} of {row['planned']} planned delivered")
        if "carry_seconds_median" in row:
            notes.append(f"carry median {row['carry_seconds_median']:.3f} s")
        if "final_position_error_m_median" in row:
            notes.append(f"final error median {row['final_position_error_m_median'] * 1e3:.1f} mm")
        if "real_time_factor_min" in row:
            notes.append(f"real time x{row['real_time_factor_min']:.1f} at worst")
        if "first_path_seconds_median" in row:
            notes.append(f"first path median {row['first_path_seconds_median']:.3f} s")
        if "reasons" in row:
            notes.append(", ".join(f"{k} {v}" for k, v in sorted(row["reasons"].items())))
        seconds = (
            " / ".join(f"{row[f'seconds_{p}']:.4f}" for p in ("min", "median", "p95", "max"))
            if "seconds_median" in row
            else "-"
        )
        rate = "-" if row.get("success_rate") is None else f"{row['success_rate']:.1%}"
        summary.add_row(
            stage,
            f"{row.get('verified', 0)}/{row.get('runs', 0)} ({rate})",
            seconds,
            "; ".join(notes),
        )
    console.print(summary)
    if result["summary"].get("errors"):
        terminal.error(
            "error",
            f"{result['summary']['errors']} case(s) raised an error (the JSON has each error)",
        )


def _verdict_cell(entry: dict) -> str:
    if entry.get("verified"):
        return f"[green]ok[/green] {entry['seconds'] * 1e3:.1f} ms"
    return f"[red]{entry.get('reason', 'failed')}[/red]"


def _serve(args, terminal: Terminal) -> int:
    from workbench.cases import scenario_path
    from workbench.scenario import load_scenario

    scenario_file = scenario_path(args.scenario, Path.cwd())
    load_scenario(scenario_file)  # a bad file fails here, with its message
    if args.scenarios_dir is not None:  # the page loads from it and saves to it
        _writable_folder(Path(args.scenarios_dir), "--scenarios-dir", make=False)
    _writable_folder(_recordings_dir(args.recordings_dir), "--recordings-dir")
    found = _assets(args, terminal)
    import panels  # the UI is only imported for `serve`: the core never needs viser

    stop = threading.Event()
    stopped_by: list[int] = []
    with _signals_set(stop, stopped_by):
        panels.serve(
            scenario_file,
            found.package_dir,
            host=args.host,
            port=args.port,
            scenarios_dir=args.scenarios_dir,
            recordings_dir=args.recordings_dir,
            console=terminal.out,
            stop=stop,
        )
    if stopped_by:
        terminal.err.print(f"stopped ({signal.Signals(stopped_by[0]).name})")
        return 128 + stopped_by[0]
    return 0


@contextlib.contextmanager
def _signals_set(stop: threading.Event, stopped_by: list[int]):
    """While the block runs, Ctrl-C, SIGTERM and SIGHUP set `stop` (noted in `stopped_by`):
    the server stops its worker and returns, and nothing is cut off mid-way."""

    def on_signal(signum, frame):
        stopped_by.append(signum)
        stop.set()

    with _stop_signals_handled_by(on_signal):
        yield


def _assets_fetch(args, terminal: Terminal) -> int:
    with _progress(terminal) as progress:
        task = progress.add_task("fetching", total=None)

        def on_progress(done: int, total: int, name: str):
            progress.update(task, total=total, completed=done, description=name)

        try:
            found = model_files.fetch_assets(args.dest, on_progress=on_progress)
        except model_files.FetchRefused as error:
            terminal.error("fetch refused", str(error))
            return EXIT_USAGE
        except model_files.FetchError as error:
            terminal.error("fetch failed", str(error))
            return EXIT_FAILED
    terminal.out.print(f"model files verified in {escape(str(found.root))}")
    return 0


def _assets_check(args, terminal: Terminal) -> int:
    root = model_files.find_assets(args.assets).root
    check = model_files.check_assets(root)
    out = terminal.out
    out.print(f"model files in {escape(str(root))}")
    for name in check.missing:
        out.print(f"  [red]missing[/red] {escape(name)}")
    for name in check.corrupt:
        out.print(f"  [red]corrupt[/red] {escape(name)}")
    if check.ok:
        out.print("[green]all files verify[/green]")
        return 0
    terminal.error("check failed", f"{root} does not match the manifest")
    return EXIT_FAILED


def _robots(args, terminal: Terminal) -> int:
    from workbench.robot import INSTALL_ROBOTS, profile_names, profile_status

    try:
        lab_dir = model_files.find_assets(args.assets).root
    except model_files.AssetsNotFound:
        lab_dir = None  # each lab profile then says so
    statuses = [profile_status(name, lab_dir) for name in profile_names()]
    if not statuses:
        from workbench.robot import ROBOTS_DIR

        raise UsageError(f"no robot profiles in {ROBOTS_DIR} (is the package installed whole?)")
    width = max(len(status.name) for status in statuses)
    for status in statuses:
        mark = "[green]available[/green]" if status.available else "[red]missing[/red]"
        terminal.out.print(f"[bold]{status.name:{width}s}[/bold]  {escape(status.description)}")
        terminal.out.print(f"{'':{width}s}  {status.source}: {mark}, {escape(status.detail)}")
    if any(not s.available and s.source == "example-robot-data" for s in statuses):
        terminal.out.print(f"install the example-robot-data robots with: {escape(INSTALL_ROBOTS)}")
    return 0


def _recordings(args, terminal: Terminal) -> int:
    from workbench.recordings import format_recordings, list_recordings

    folder = _recordings_dir(args.dir)
    if not folder.is_dir():
        problem = "no such folder" if not folder.exists() else "is not a folder"
        raise UsageError(f"--dir {folder}: {problem}")
    if args.prune:
        from workbench.recordings import RecordingBudget, prune_recordings

        try:
            budget = RecordingBudget(args.keep, args.max_mb)
        except ValueError as error:
            raise UsageError(str(error)) from None
        removed = prune_recordings(folder, budget)
        freed = sum(info.size_bytes for info in removed) / 1e6
        terminal.out.print(f"removed {len(removed)} recordings ({freed:.1f} MB)", markup=False)
    terminal.out.print(format_recordings(list_recordings(folder)), markup=False)
    return 0


def _cases_random(args, terminal: Terminal) -> int:
    from workbench.cases import PlacementRegion, write_random_cases

    given = {name: tuple(getattr(args, name)) for name in ("x", "y", "yaw") if getattr(args, name)}
    region = PlacementRegion(**given)
    goal_region = None if args.goal_y is None else dataclasses.replace(region, y=tuple(args.goal_y))
    cases = write_random_cases(
        args.scenario,
        args.count,
        args.seed,
        args.out,
        args.prefix,
        region,
        goal_region,
        args.graspable,
    )
    terminal.out.print(f"wrote {len(cases)} cases to {escape(args.out)}")
    return 0


def _write_json(path: str | Path, data: dict) -> None:
    """Strict JSON (NaN and infinities as null) to `path` whole or not at all, or to stdout
    for ``-``."""
    text = strict_json(data)
    if str(path) == STDOUT:
        sys.stdout.write(text)
        sys.stdout.flush()
    else:
        write_text_atomically(path, text)


if __name__ == "__main__":
    sys.exit(main())
