"""Where the project's files are, and files written whole or not at all."""

from __future__ import annotations

from pathlib import Path

PROJECT_DIR = Path(__file__).resolve().parent.parent
"""The project root: the folder holding the `workbench` package and `assets/`."""


def write_text_atomically(path: str | Path, text: str) -> Path:
    """Write `text` to `path` through a `.part` sibling renamed into place, so that a crash
    never leaves half a file under the real name."""
    path = Path(path)
    partial = path.with_name(path.name + ".part")
    partial.write_text(text, encoding="utf-8")
    partial.replace(path)
    return path
