"""`workbench bench`: a case file run over seeds (and sweeps), in this process, worker
processes or Ray; the table and the JSON."""

from __future__ import annotations

import signal
from pathlib import Path

from rich.markup import escape

from workbench.cli.inputs import (
    model_files_for,
    output_file,
    settings_from,
    stages_from,
    sweep_from,
)
from workbench.cli.terminal import (
    EXIT_FAILED,
    STDOUT,
    Terminal,
    UsageError,
    command_line,
    progress_bar,
    write_json,
)


def bench_command(args, terminal: Terminal) -> int:
    from workbench.bench import BenchInterrupted, BenchOptions, run_sweep
    from workbench.cases import load_cases

    case_file = load_cases(args.cases)
    cases = case_file.cases
    if args.only:
        unknown = sorted(set(args.only) - {case.name for case in cases})
        if unknown:
            raise UsageError(f"--case: no case named {', '.join(unknown)} in {args.cases}")
        cases = tuple(case for case in cases if case.name in args.only)
    stages = stages_from(args.stages)
    settings = settings_from(args.settings, terminal)
    sweep_key, sweep_values = sweep_from(args.sweep, terminal)
    workers = _workers(args, terminal, len(sweep_values) * len(cases) * args.seeds)
    results_path = output_file(args.json, "--json") if args.json else None
    found = model_files_for(args, terminal)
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
    with progress_bar(terminal) as progress:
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
    result["command"] = command_line(args)  # figures quote it
    if results_path is not None:
        write_json(results_path, result)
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
