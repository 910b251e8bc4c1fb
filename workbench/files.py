"""Files written whole or not at all."""

from __future__ import annotations

from pathlib import Path


def write_text_atomically(path: str | Path, text: str) -> Path:
    """Write `text` to `path` through a `.part` sibling renamed into place, so that a crash
    never leaves half a file under the real name."""
    path = Path(path)
    partial = path.with_name(path.name + ".part")
    partial.write_text(text, encoding="utf-8")
    partial.replace(path)
    return path
