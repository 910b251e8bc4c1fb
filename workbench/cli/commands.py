"""The small commands: serve, plot, assets, robots, recordings, cases."""

from __future__ import annotations

import dataclasses
import signal
import threading
from pathlib import Path

from rich.markup import escape

from workbench import assets as model_files
from workbench.cli.inputs import model_files_for, recordings_dir, writable_folder
from workbench.cli.signals import signals_set_event
from workbench.cli.terminal import EXIT_FAILED, EXIT_USAGE, Terminal, UsageError, progress_bar


def plot_command(args, terminal: Terminal) -> int:
    plots = plots_module()
    out = writable_folder(Path(args.out), "--out")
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


def plots_module():
    """workbench.plots, or a message saying how to install matplotlib."""
    try:
        import workbench.plots as plots
    except ImportError as error:
        raise UsageError(
            f'figures need matplotlib ({error}): python -m pip install -e ".[plots]"'
        ) from None
    return plots


def serve_command(args, terminal: Terminal) -> int:
    from workbench.cases import scenario_path
    from workbench.scenario import load_scenario

    scenario_file = scenario_path(args.scenario, Path.cwd())
    load_scenario(scenario_file)  # a bad file fails here, with its message
    if args.scenarios_dir is not None:  # the page loads from it and saves to it
        writable_folder(Path(args.scenarios_dir), "--scenarios-dir", make=False)
    writable_folder(recordings_dir(args.recordings_dir), "--recordings-dir")
    found = model_files_for(args, terminal)
    import panels  # the UI is only imported for `serve`: the core never needs viser

    stop = threading.Event()
    stopped_by: list[int] = []
    with signals_set_event(stop, stopped_by):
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


def assets_fetch_command(args, terminal: Terminal) -> int:
    with progress_bar(terminal) as progress:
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


def assets_check_command(args, terminal: Terminal) -> int:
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


def robots_command(args, terminal: Terminal) -> int:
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


def recordings_command(args, terminal: Terminal) -> int:
    from workbench.recordings import format_recordings, list_recordings

    folder = recordings_dir(args.dir)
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


def cases_random_command(args, terminal: Terminal) -> int:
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
