"""`workbench`: the command line, and the composition root that wires the stages together.

    workbench serve [SCENARIO]          the browser workbench (viser)
    workbench run [SCENARIO]            run the pipeline headless, print what each stage did
    workbench bench --cases FILE        benchmark a case file, write JSON
    workbench assets fetch | check      the robot and scene model files
    workbench recordings                list the .rrd recordings
    workbench cases random ...          generate a random case file

SCENARIO is a name in assets/scenarios/ (default: "default") or a path to a .toml file.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from workbench import assets as model_files
from workbench.cases import scenario_path
from workbench.files import write_text_atomically
from workbench.scenario import ScenarioError, load_scenario

EXIT_FAILED = 1
"""A stage or a check failed."""
EXIT_USAGE = 2
"""The input was wrong: a bad scenario, missing model files, an unknown option."""


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "handler"):
        parser.print_help()
        return EXIT_USAGE
    console = Console(highlight=False, soft_wrap=True)
    try:
        return args.handler(args, console)
    except ScenarioError as error:
        console.print(f"[red]scenario error[/red]: {error}")
        return EXIT_USAGE
    except model_files.AssetsNotFound as error:
        console.print(f"[red]model files not found[/red]: {error}")
        return EXIT_USAGE
    except ValueError as error:
        console.print(f"[red]error[/red]: {error}")
        return EXIT_USAGE
    except KeyboardInterrupt:
        console.print("interrupted")
        return 130


# ---------------------------------------------------------------------------- arguments


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="workbench", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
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
            "--time-limit", type=float, metavar="S", help="wall-clock bound on each stage"
        )

    serve = commands.add_parser("serve", help="start the browser workbench")
    serve.add_argument("scenario", nargs="?", default="default")
    serve.add_argument("--host", default="127.0.0.1", help="address to bind (default: loopback)")
    serve.add_argument("--port", type=int, default=8080)
    serve.add_argument(
        "--scenarios-dir",
        metavar="DIR",
        help="folder the page may load scenarios from and save them to "
        "(default: assets/scenarios/)",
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
    run.add_argument("--seed", type=int, help="random seed (default: the scenario's)")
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
    bench.add_argument("--seeds", type=int, default=1, help="run each case with seeds 0..N-1")
    bench.add_argument("--json", metavar="OUT", help="write the results as JSON")
    bench.add_argument(
        "--sweep",
        metavar="STAGE.FIELD=V1,V2,...",
        help="run the whole case file once per value of one option",
    )
    bench.add_argument(
        "--reachability",
        type=int,
        default=0,
        metavar="N",
        help="also decide each grasp placement's reachability by N random restarts",
    )
    with_settings(bench)
    with_assets(bench)
    bench.set_defaults(handler=_bench)

    assets = commands.add_parser("assets", help="the robot and scene model files")
    assets_commands = assets.add_subparsers(title="actions", metavar="ACTION")
    fetch = assets_commands.add_parser("fetch", help="download and verify the model files")
    fetch.add_argument("--dest", metavar="DIR", help="target folder (default: the user cache)")
    fetch.set_defaults(handler=_assets_fetch)
    check = assets_commands.add_parser("check", help="say where the files are and verify them")
    check.add_argument("--assets", metavar="DIR", help="folder to check")
    check.set_defaults(handler=_assets_check)

    recordings = commands.add_parser("recordings", help="list the recordings")
    recordings.add_argument("--dir", default=None, metavar="DIR", help="recordings folder")
    recordings.set_defaults(handler=_recordings)

    cases = commands.add_parser(
        "cases", help="generate case files (see python -m workbench.cases --help)"
    )
    cases.add_argument("arguments", nargs=argparse.REMAINDER)
    cases.set_defaults(handler=_cases)
    return parser


def _settings(pairs: list[str]) -> tuple[tuple[str, str], ...]:
    settings = []
    for pair in pairs:
        key, equals, value = pair.partition("=")
        if not equals or not key:
            raise ValueError(f"--set {pair!r}: expected STAGE.FIELD=VALUE")
        settings.append((key.strip(), value.strip()))
    return tuple(settings)


def _stages(text: str | None):
    from workbench.pipeline import STAGES, stages_through

    return STAGES if text is None else stages_through([s.strip() for s in text.split(",") if s])


def _assets(args, console: Console) -> model_files.Assets:
    with _progress(console) as progress:
        task = None

        def on_progress(done: int, total: int, name: str):
            nonlocal task
            if task is None:
                console.print("model files not found: fetching them into the user cache")
                task = progress.add_task("fetching model files", total=total)
            progress.update(task, completed=done, description=name)

        return model_files.ensure_assets(args.assets, offline=args.offline, on_progress=on_progress)


def _progress(console: Console) -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        transient=True,
    )


def _scenario(reference: str):
    return load_scenario(scenario_path(reference, Path.cwd()))


# ---------------------------------------------------------------------------- commands


def _run(args, console: Console) -> int:
    from workbench.bench import pipeline_options
    from workbench.events import StageFinished
    from workbench.pipeline import run_pipeline
    from workbench.scene import Scene

    scenario = _scenario(args.scenario)
    stages = _stages(args.stages)
    options = pipeline_options(_settings(args.settings), args.time_limit)
    found = _assets(args, console)
    scene = Scene(scenario, found.package_dir)
    console.print(
        f"scenario [bold]{scenario.name}[/bold] ({scenario.source}), stages {', '.join(stages)}"
    )

    recorder = _recorder(args, scene, stages)

    def on_event(event):
        if recorder is not None:
            recorder(event)
        if isinstance(event, StageFinished):
            _print_stage(console, event.name, event.result)

    try:
        report = run_pipeline(scene, stages, options, seed=args.seed, on_event=on_event)
    finally:
        recording = recorder.close() if recorder is not None else None
    if recorder is not None:
        for problem in (*recorder.warnings, *recorder.errors):
            console.print(f"[yellow]recording[/yellow]: {problem}")
    if recording is not None:
        console.print(f"recording written to {recording} (open it with: rerun {recording})")
    verdict = (
        "[green]ok[/green]"
        if report.ok
        else f"[red]failed[/red] at {report.failed_stage}: {report.reason}"
    )
    console.print(f"run {verdict} in {report.seconds:.2f} s (seed {report.seed})")
    if args.json:
        _write_json(args.json, _report_json(scene, report))
        console.print(f"report written to {args.json}")
    return 0 if report.ok else EXIT_FAILED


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
    seed = scene.scenario.seed if args.seed is None else args.seed
    return Recorder(scene, seed=seed, stages=stages, options=options)


def _print_stage(console: Console, name: str, result) -> None:
    mark = "[green]ok[/green]" if result.ok else f"[red]{result.reason}[/red]"
    console.print(f"[bold]{name:10s}[/bold] {mark}  {result.message}")
    if name == "grasp":
        for end in ("start", "goal"):
            grasp = getattr(result, end)
            errors = grasp.hand_errors
            console.print(
                f"  {end:5s} {'verified' if grasp.ok else grasp.reason:13s} "
                f"{grasp.iterations:3d} iterations, {grasp.seconds * 1e3:6.2f} ms, "
                f"hands off hooks by {errors.worst_position * 1e3:.3f} mm / "
                f"{errors.worst_rotation * 1e3:.3f} mrad"
            )
    elif name == "plan":
        stats = result.stats
        first = "-" if stats.first_path_seconds is None else f"{stats.first_path_seconds:.3f} s"
        console.print(
            f"  {stats.iterations} iterations, {stats.nodes} nodes, {stats.ik_calls} IK calls, "
            f"{stats.collision_checks} collision checks"
        )
        console.print(
            f"  first path {first}; search {stats.search_seconds:.3f} s, shortcut "
            f"{stats.shortcut_seconds:.3f} s, densify {stats.densify_seconds:.3f} s, verify "
            f"{stats.verify_seconds:.3f} s"
        )
    elif name == "trajectory" and result.trajectory is not None:
        console.print(
            f"  {result.duration_s:.2f} s long (uniform time scaling: "
            f"{result.uniform_duration_s:.2f} s), hands within "
            f"{result.max_hand_deviation_m * 1e3:.2f} mm of the grasp, peak velocity "
            f"{result.max_velocity_ratio:.0%} and acceleration {result.max_acceleration_ratio:.0%} "
            f"of the limits; built in {result.seconds:.2f} s"
        )
    elif name == "control" and len(result.steps):
        m = result.metrics
        console.print(
            f"  cube {m.final_position_error_m * 1e3:.1f} mm / {m.final_yaw_error_rad:.3f} rad "
            f"from the goal, lifted {m.lifted_m * 100:.1f} cm, slipped "
            f"{m.max_slip_m * 1e3:.1f} mm, {m.obstacle_contacts} steps touching an obstacle"
        )
        console.print(
            f"  tracking RMS {m.tracking_rms_rad * 1e3:.2f} mrad, max "
            f"{m.tracking_max_rad * 1e3:.2f} mrad; {m.duration_s:.1f} s simulated in "
            f"{m.simulation_wall_s:.1f} s ({m.real_time_factor:.1f}x real time; the stage "
            f"{m.wall_s:.1f} s)"
        )


def _report_json(scene, report) -> dict:
    from workbench.bench import stage_summaries

    return {
        "scenario": report.scenario_name,
        "seed": report.seed,
        "ok": report.ok,
        "reason": report.reason,
        "seconds": report.seconds,
        "stages": stage_summaries(scene, report),
    }


def _bench(args, console: Console) -> int:
    from workbench.bench import BenchOptions, run_bench
    from workbench.cases import load_cases

    case_file = load_cases(args.cases)
    cases = case_file.cases
    if args.only:
        unknown = sorted(set(args.only) - {case.name for case in cases})
        if unknown:
            raise ValueError(f"no case named {', '.join(unknown)} in {args.cases}")
        cases = tuple(case for case in cases if case.name in args.only)
    stages = _stages(args.stages)
    settings = _settings(args.settings)
    found = _assets(args, console)
    sweep_key, sweep_values = None, [None]
    if args.sweep:
        sweep_key, equals, values = args.sweep.partition("=")
        if not equals or not values:
            raise ValueError(f"--sweep {args.sweep!r}: expected STAGE.FIELD=V1,V2,...")
        sweep_values = [v.strip() for v in values.split(",") if v.strip()]
    runs = []
    for value in sweep_values:
        options = BenchOptions(
            stages=stages,
            seeds=args.seeds,
            time_limit=args.time_limit,
            settings=settings + (((sweep_key, value),) if sweep_key else ()),
            reachability_restarts=args.reachability,
        )
        label = f"{sweep_key}={value}" if sweep_key else Path(args.cases).name
        with _progress(console) as progress:
            task = progress.add_task(label, total=len(cases) * args.seeds)

            def on_progress(done, total, name, task=task, progress=progress, label=label):
                progress.update(task, completed=done, description=f"{label}: {name}")

            runs.append(run_bench(cases, found.package_dir, options, on_progress))
        _print_bench(console, runs[-1], label)
    result = (
        runs[0]
        if not sweep_key
        else {
            "sweep": {"setting": sweep_key, "values": sweep_values},
            "runs": runs,
        }
    )
    if args.json:
        _write_json(args.json, result)
        console.print(f"results written to {args.json}")
    errors = sum(run["summary"]["errors"] for run in runs)
    return EXIT_FAILED if errors else 0


def _print_bench(console: Console, result: dict, title: str) -> None:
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
        console.print(f"[red]{result['summary']['errors']} case(s) raised an error[/red]")


def _verdict_cell(entry: dict) -> str:
    if entry.get("verified"):
        return f"[green]ok[/green] {entry['seconds'] * 1e3:.1f} ms"
    return f"[red]{entry.get('reason', 'failed')}[/red]"


def _serve(args, console: Console) -> int:
    scenario_file = scenario_path(args.scenario, Path.cwd())
    load_scenario(scenario_file)  # a bad file fails here, with its message
    found = _assets(args, console)
    import panels  # the UI is only imported for `serve`: the core never needs viser

    panels.serve(
        scenario_file,
        found.package_dir,
        host=args.host,
        port=args.port,
        scenarios_dir=args.scenarios_dir,
        recordings_dir=args.recordings_dir,
        console=console,
    )
    return 0


def _assets_fetch(args, console: Console) -> int:
    with _progress(console) as progress:
        task = progress.add_task("fetching", total=None)

        def on_progress(done: int, total: int, name: str):
            progress.update(task, total=total, completed=done, description=name)

        try:
            found = model_files.fetch_assets(args.dest, on_progress=on_progress)
        except model_files.FetchError as error:
            console.print(f"[red]fetch failed[/red]: {error}")
            return EXIT_FAILED
    console.print(f"model files verified in {found.root}")
    return 0


def _assets_check(args, console: Console) -> int:
    root = model_files.find_assets(args.assets).root
    check = model_files.check_assets(root)
    console.print(f"model files in {root}")
    for name in check.missing:
        console.print(f"  [red]missing[/red] {name}")
    for name in check.corrupt:
        console.print(f"  [red]corrupt[/red] {name}")
    console.print("[green]all files verify[/green]" if check.ok else "[red]check failed[/red]")
    return 0 if check.ok else EXIT_FAILED


def _recordings(args, console: Console) -> int:
    from workbench.record import format_recordings, list_recordings

    console.print(format_recordings(list_recordings(args.dir)), markup=False)
    return 0


def _cases(args, console: Console) -> int:
    from workbench.cases import main as cases_main

    return cases_main(args.arguments)


def _write_json(path: str, data: dict) -> None:
    write_text_atomically(path, json.dumps(data, indent=2, default=_json_default) + "\n")


def _json_default(value):
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"cannot write {type(value).__name__} as JSON")


if __name__ == "__main__":
    sys.exit(main())
