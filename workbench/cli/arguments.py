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
import importlib
from collections.abc import Callable

from workbench.cli.bench import bench_command
from workbench.cli.commands import (
    assets_check_command,
    assets_fetch_command,
    cases_random_command,
    plot_command,
    recordings_command,
    robots_command,
    serve_command,
)
from workbench.cli.run import run_command
from workbench.options import NON_NEGATIVE, OptionError, Range


def build_parser() -> argparse.ArgumentParser:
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
            help="override an option, e.g. carry.max_iterations=200 (repeatable)",
        )
        command.add_argument(
            "--time-limit",
            type=_number(float, _checked_by("workbench.pipeline:PipelineOptions.stage_time_limit")),
            metavar="S",
            help="wall-clock bound on each stage; also the task plan's own limit (task.time_limit) "
            "unless --set task.time_limit gives another",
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
    serve.set_defaults(handler=serve_command)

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
    run.set_defaults(handler=run_command)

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
    bench.set_defaults(handler=bench_command)

    _add_plot_command(commands)

    assets = commands.add_parser("assets", help="the robot and scene model files")
    assets_commands = assets.add_subparsers(title="actions", metavar="ACTION")
    fetch = assets_commands.add_parser("fetch", help="download and verify the model files")
    fetch.add_argument("--dest", metavar="DIR", help="target folder (default: the user cache)")
    fetch.set_defaults(handler=assets_fetch_command)
    check = assets_commands.add_parser("check", help="say where the files are and verify them")
    check.add_argument("--assets", metavar="DIR", help="folder to check")
    check.set_defaults(handler=assets_check_command)

    robots = commands.add_parser(
        "robots", help="list the robot profiles and whether their model files are available"
    )
    robots.add_argument("--assets", metavar="DIR", help="folder holding the lab's model files")
    robots.set_defaults(handler=robots_command)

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
    recordings.set_defaults(handler=recordings_command)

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
    random.set_defaults(handler=cases_random_command)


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
    plot.set_defaults(handler=plot_command)
