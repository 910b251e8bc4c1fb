"""Where the project's files are; files written whole or not at all; strict JSON.

Every file the project writes (a report, a sidecar, a figure, a scenario, a case file)
goes through `written_atomically`: it is written to a ``<name>.part`` sibling that is
renamed into place once complete, and removed when the write fails (a full disk, a
signal), so that a name either holds a whole file or nothing new. A failed write raises
`WriteError`, whose message names the file and the cause.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Iterator
from importlib import resources
from pathlib import Path

PROJECT_DIR = Path(__file__).resolve().parent.parent
"""The project root in a checkout: the folder holding the `workbench` package and
`assets/` (in an installed package, the site-packages folder)."""


def _project_assets() -> Path:
    """The project's own files (robots/, scenarios/, cases/): the package
    `workbench.project_assets`, which is the checkout's `assets/` in an editable install and
    package data in an installed wheel; `assets/` itself when the checkout is imported
    without being installed."""
    try:
        return Path(str(resources.files("workbench.project_assets")))
    except ModuleNotFoundError:
        return PROJECT_DIR / "assets"


PROJECT_ASSETS = _project_assets()
"""Where the robot profiles, scenarios and case files are (see `_project_assets`)."""
IN_CHECKOUT = PROJECT_ASSETS.resolve() == (PROJECT_DIR / "assets").resolve()
"""Whether this is a source checkout (with its `recordings/` and `assets/models/`)."""
PARTIAL_SUFFIX = ".part"
"""Appended to the name of a file being written (it never stays after the write)."""


class WriteError(OSError):
    """A file could not be written: `path` and the cause (``No space left on device``).
    Nothing is left under the file's name or its partial name."""

    def __init__(self, path: str | Path, error: OSError):
        super().__init__(error.errno, error.strerror or str(error))
        self.path = Path(path)

    def __str__(self) -> str:
        return f"{self.path}: cannot be written ({self.strerror})"


def partial_path(path: str | Path) -> Path:
    """Where `path` is written until it is complete."""
    path = Path(path)
    return path.with_name(path.name + PARTIAL_SUFFIX)


@contextlib.contextmanager
def written_atomically(path: str | Path) -> Iterator[Path]:
    """Yields the partial path to write `path` to: renamed to `path` when the block ends,
    removed when it raises (an `OSError` comes out as a `WriteError` naming `path`)."""
    path = Path(path)
    partial = partial_path(path)
    try:
        yield partial
        partial.replace(path)
    except BaseException as error:
        with contextlib.suppress(OSError):
            partial.unlink(missing_ok=True)
        if isinstance(error, OSError) and not isinstance(error, WriteError):
            raise WriteError(path, error) from error
        raise


def write_text_atomically(path: str | Path, text: str) -> Path:
    """Write `text` (UTF-8) to `path` whole or not at all (see `written_atomically`)."""
    path = Path(path)
    with written_atomically(path) as partial:
        partial.write_text(text, encoding="utf-8")
    return path


def plain_json(value):
    """`value` as strict JSON data: numpy scalars and arrays as Python numbers and lists,
    tuples as lists, NaN and infinities as None (JSON has neither: ``null``, the same rule
    everywhere the project writes JSON). Without importing numpy."""
    if isinstance(value, dict):
        return {str(key): plain_json(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain_json(item) for item in value]
    if type(value).__module__ == "numpy" and hasattr(value, "tolist"):
        return plain_json(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def strict_json(value, indent: int | None = 2) -> str:
    """`value` as JSON text that every parser reads (`plain_json`, then no NaN allowed)."""
    return json.dumps(plain_json(value), indent=indent, allow_nan=False) + "\n"
