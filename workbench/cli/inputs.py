"""The command line's inputs checked before any work: settings, stages, scenarios, model
files, and the files and folders that results go to."""

from __future__ import annotations

import tempfile
from pathlib import Path

from workbench import assets as model_files
from workbench.cli.terminal import STDOUT, Terminal, UsageError, progress_bar
from workbench.options import OptionError


def settings_from(pairs: list[str], terminal: Terminal) -> tuple[tuple[str, str], ...]:
    """``--set STAGE.FIELD=VALUE`` pairs, each checked here, before anything runs (an old
    key is warned about once and replaced by its new name)."""
    settings = []
    for pair in pairs:
        key, equals, value = (part.strip() for part in pair.partition("="))
        if not equals or not key:
            raise UsageError(f"--set {pair}: expected STAGE.FIELD=VALUE")
        key = _current_key(key, f"--set {pair}", terminal)
        _check_setting(key, value, f"--set {pair}")
        settings.append((key, value))
    return tuple(settings)


def sweep_from(text: str | None, terminal: Terminal) -> tuple[str | None, list[str | None]]:
    """``--sweep STAGE.FIELD=V1,V2,...``: the setting and its values, each checked here (an
    old key is warned about once and replaced by its new name)."""
    if text is None:
        return None, [None]
    key, equals, values = (part.strip() for part in text.partition("="))
    swept = [value.strip() for value in values.split(",") if value.strip()]
    if not equals or not key or not swept:
        raise UsageError(f"--sweep {text}: expected STAGE.FIELD=V1,V2,...")
    key = _current_key(key, f"--sweep {text}", terminal)
    for value in swept:
        _check_setting(key, value, f"--sweep {text}: {key}={value}")
    return key, swept


def _current_key(key: str, shown: str, terminal: Terminal) -> str:
    """`key`, or its new name when it is an old one (`pipeline.renamed_setting`), said once
    on stderr: the runs, their report and their figures then name the new key only."""
    from workbench.pipeline import renamed_message, renamed_setting

    renamed = renamed_setting(key)
    if renamed is None:
        return key
    terminal.warn("deprecated", f"{shown}: {renamed_message(key, renamed)}")
    return renamed


def _check_setting(key: str, value: str, shown: str) -> None:
    """Apply one setting to the default options, which check it: the same check as the
    page's and the API's. Raises `UsageError` starting with `shown`."""
    from workbench.pipeline import PipelineOptions, apply_setting

    try:
        apply_setting(PipelineOptions(), key, value)
    except OptionError as error:
        raise UsageError(f"{shown}: {error.problem}") from None


def output_file(path: str, option: str) -> Path:
    """Check, before any work, that a result can be written to `path`: its folder is made
    when missing and must take a file (``-``: stdout, always writable)."""
    target = Path(path)
    if path == STDOUT:
        return target
    if target.is_dir():
        raise UsageError(f"{option} {path}: is a folder; give a file name")
    writable_folder(target.parent, f"{option} {path}")
    return target


def writable_folder(folder: Path, option: str, make: bool = True) -> Path:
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


def stages_from(text: str | None):
    from workbench.results import STAGES, stages_through

    if text is None:
        return STAGES
    try:
        return stages_through([stage.strip() for stage in text.split(",") if stage.strip()])
    except ValueError as error:
        raise UsageError(f"--stages {text}: {error}") from None


def model_files_for(args, terminal: Terminal) -> model_files.Assets:
    """The model files, found (or fetched) and every file verified, before any work."""
    with progress_bar(terminal) as progress:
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


def scenario_from(reference: str):
    from workbench.cases import scenario_path
    from workbench.scenario import load_scenario

    return load_scenario(scenario_path(reference, Path.cwd()))


def recordings_dir(directory: str | None) -> Path:
    from workbench.recordings import default_recordings_dir

    return Path(directory) if directory is not None else default_recordings_dir()
