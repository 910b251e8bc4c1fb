"""`workbench run`: the pipeline headless, each stage's verdict and figures printed."""

from __future__ import annotations

import signal
import threading
from pathlib import Path

from rich.console import Console
from rich.markup import escape

from workbench.cli.commands import plots_module
from workbench.cli.inputs import (
    model_files_for,
    output_file,
    recordings_dir,
    scenario_from,
    settings_from,
    stages_from,
    writable_folder,
)
from workbench.cli.signals import exit_code_of, first_interrupt_cancels
from workbench.cli.terminal import (
    EXIT_FAILED,
    STDOUT,
    Terminal,
    UsageError,
    command_line,
    write_json,
)


def run_command(args, terminal: Terminal) -> int:
    from workbench.events import StageFinished, StageStarted
    from workbench.pipeline import pipeline_options, run_pipeline
    from workbench.scene import Scene

    scenario = scenario_from(args.scenario)
    stages = stages_from(args.stages)
    options = pipeline_options(settings_from(args.settings, terminal), args.time_limit)
    report_path = output_file(args.json, "--json") if args.json else None
    if args.record:
        writable_folder(recordings_dir(args.recordings_dir), "--recordings-dir")
    plots = _figures_module(args)
    found = model_files_for(args, terminal)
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
        with first_interrupt_cancels(cancel, stopped_by, terminal):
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
        write_json(report_path, _report_json(scene, report, recorder))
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
    writable_folder(Path(args.figures), "--figures")
    return plots_module()


def _draw_run_figures(plots, args, recording, terminal: Terminal) -> None:
    if recording is None:
        terminal.warn("figures", "no recording was written, so no figures")
        return
    try:
        written = plots.plot_recording(recording, args.figures, source=command_line(args))
    except plots.PlotError as error:  # the run and its files stand; say what went wrong
        terminal.warn("figures", str(error))
        return
    for path in written:
        terminal.out.print(f"figure written to {escape(str(path))}")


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
    """A stage's verdict, and its figures as people read them (`Stage.describe`)."""
    from workbench.stages import STAGE

    mark = "[green]ok[/green]" if result.ok else f"[red]{result.reason}[/red]"
    console.print(f"[bold]{name:10s}[/bold] {mark}  {result.message}")
    for line in STAGE[name].describe(result):
        console.print(f"  {line}", markup=False)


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
