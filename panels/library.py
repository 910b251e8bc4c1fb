"""The scenario files the browser may load and save: only inside the allowed folders.

The browser never sends a path. It picks a name from the list this library makes of the
`*.toml` files in its folders, and it saves under a plain file name (letters, digits,
`-`, `_`, `.`; no separators, no leading dot) into the first folder. Every path is resolved
and checked to lie directly in an allowed folder before it is read or written, so that
neither `..` nor a symbolic link can lead outside.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from workbench.scenario import Scenario, load_scenario, save_scenario

_PLAIN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")


class ScenarioAccessError(ValueError):
    """A name or path that the browser may not load from or save to."""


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
    """Loads and saves scenarios by name within `folders`; saves go to the first one."""

    def __init__(self, folders: Sequence[str | Path]):
        resolved = []
        for folder in folders:
            folder = Path(folder).resolve()
            if folder not in resolved:
                resolved.append(folder)
        if not resolved:
            raise ValueError("a scenario library needs at least one folder")
        self.folders: tuple[Path, ...] = tuple(resolved)

    @property
    def save_folder(self) -> Path:
        return self.folders[0]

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

    def save(self, scenario: Scenario, name: str) -> Path:
        """Write `scenario` as `<save folder>/<name>.toml` (named `name` inside the file)."""
        name = plain_name(name)
        self.save_folder.mkdir(parents=True, exist_ok=True)
        path = self.save_folder / f"{name}.toml"
        if not self._inside(path):
            raise ScenarioAccessError(f"{path} is outside {self._where()}")
        return save_scenario(scenario.replace(name=name), path)

    def _inside(self, path: Path) -> bool:
        """Whether `path`, links resolved, is a file directly inside one of the folders."""
        return path.resolve().parent in self.folders

    def _where(self) -> str:
        return ", ".join(str(folder) for folder in self.folders)
