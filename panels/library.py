"""The scenario files the browser may load and save: only inside the allowed folders.

Saves go to the user's scenarios folder (`default_scenarios_dir`, or the one given), never
into the project's shipped `assets/scenarios/` (listed, read-only); a save never replaces a
file unless asked to (`overwrite`), and the file it writes says that the page wrote it (the
page writes a scenario from its fields: comments of a file it was loaded from are not kept).

The browser never sends a path. It picks a name from the list this library makes of the
`*.toml` files in its folders, and it saves under a plain file name (letters, digits,
`-`, `_`, `.`; no separators, no leading dot) into the first folder. Every path is resolved
and checked to lie directly in an allowed folder before it is read or written, so that
neither `..` nor a symbolic link can lead outside.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from workbench.files import write_text_atomically
from workbench.scenario import Scenario, load_scenario, scenario_to_toml, validate_scenario

_PLAIN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")


class ScenarioAccessError(ValueError):
    """A name or path that the browser may not load from or save to."""


class ScenarioExists(FileExistsError):
    """A save that would replace a file, not asked to (`ScenarioLibrary.save`)."""

    def __init__(self, path: Path):
        super().__init__(f"{path} exists")
        self.path = path


def default_scenarios_dir(env: Mapping[str, str] | None = None) -> Path:
    """The user's scenarios folder: ``$XDG_DATA_HOME/nextage-workbench/scenarios``
    (``~/.local/share/...``), where the page saves unless told another folder."""
    env = os.environ if env is None else env
    xdg = env.get("XDG_DATA_HOME", "")
    # A relative XDG_DATA_HOME is invalid (the XDG spec) and ignored.
    home = Path(env.get("HOME") or Path.home())
    base = Path(xdg) if os.path.isabs(xdg) else home / ".local" / "share"
    return base / "nextage-workbench" / "scenarios"


@dataclass(frozen=True)
class ScenarioEntry:
    name: str
    path: Path


def plain_name(name: str) -> str:
    """`name` without a `.toml` suffix, if it is a plain file name; else ScenarioAccessError."""
    name = name.strip()
    if name.endswith(".toml"):
        name = name[: -len(".toml")]
    if not _PLAIN_NAME.fullmatch(name) or ".." in name:
        raise ScenarioAccessError(
            f"{name!r} is not a plain file name (use letters, digits, '-', '_' and '.', "
            "at most 64, no folders)"
        )
    return name


class ScenarioLibrary:
    """Loads scenarios by name within `folders` and saves them into the first that is not
    `read_only` (the shipped scenarios)."""

    def __init__(self, folders: Sequence[str | Path], read_only: Sequence[str | Path] = ()):
        resolved = []
        for folder in folders:
            folder = Path(folder).resolve()
            if folder not in resolved:
                resolved.append(folder)
        if not resolved:
            raise ValueError("a scenario library needs at least one folder")
        self.folders: tuple[Path, ...] = tuple(resolved)
        locked = {Path(folder).resolve() for folder in read_only}
        writable = [folder for folder in resolved if folder not in locked]
        if not writable:
            raise ValueError(f"no folder to save into: {self._where()} are read-only")
        self.save_folder: Path = writable[0]

    def entries(self) -> list[ScenarioEntry]:
        """Every scenario file in the folders, by name (the first folder wins a tie)."""
        found: dict[str, ScenarioEntry] = {}
        for folder in self.folders:
            if not folder.is_dir():
                continue
            for path in sorted(folder.glob("*.toml")):
                try:
                    name = plain_name(path.stem)
                except ScenarioAccessError:
                    continue
                if name not in found and self._inside(path):
                    found[name] = ScenarioEntry(name, path)
        return sorted(found.values(), key=lambda entry: entry.name)

    def names(self) -> list[str]:
        return [entry.name for entry in self.entries()]

    def path_of(self, name: str) -> Path:
        """The file behind a listed name; ScenarioAccessError for anything else."""
        name = plain_name(name)
        for entry in self.entries():
            if entry.name == name:
                return entry.path
        raise ScenarioAccessError(f"no scenario named {name!r} in {self._where()}")

    def load(self, name: str) -> Scenario:
        return load_scenario(self.path_of(name))

    def save_path(self, name: str) -> Path:
        """Where `save` writes `name` (ScenarioAccessError for a name that is not plain)."""
        return self.save_folder / f"{plain_name(name)}.toml"

    def save(self, scenario: Scenario, name: str, overwrite: bool = False) -> Path:
        """Write `scenario` as `<save folder>/<name>.toml` (named `name` inside the file);
        ScenarioExists when that file exists and `overwrite` is not set."""
        path = self.save_path(name)
        self.save_folder.mkdir(parents=True, exist_ok=True)
        if not self._inside(path):
            raise ScenarioAccessError(f"{path} is outside {self._where()}")
        if path.exists() and not overwrite:
            raise ScenarioExists(path)
        scenario = scenario.replace(name=path.stem)
        validate_scenario(scenario)
        when = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
        header = (
            f"# Written by the Nextage Workbench page ({when}), from the scenario's fields:\n"
            "# comments of the file it was loaded from are not kept.\n\n"
        )
        return write_text_atomically(path, header + scenario_to_toml(scenario))

    def _inside(self, path: Path) -> bool:
        """Whether `path`, links resolved, is a file directly inside one of the folders."""
        return path.resolve().parent in self.folders

    def _where(self) -> str:
        return ", ".join(str(folder) for folder in self.folders)
