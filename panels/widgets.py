"""Small helpers shared by the panels: button states, failure text, words said once."""

from __future__ import annotations

from workbench.results import said_once


def set_disabled(handle, disabled: bool) -> None:
    """Disable or enable a GUI element, sending nothing when it is already so (every
    assignment is a message to every open page)."""
    if handle.disabled != disabled:
        handle.disabled = disabled


def failure(title: str, reason: str, message: str) -> str:
    """Markdown for a failed check: the title, the reason word in red, the sentence."""
    return f"**{title}**: <span style='color:#d22'>{reason}</span>: {said_once(reason, message)}"


def refused_note(actions: str, refused: str) -> str:
    """Markdown beside buttons that a refused drop turned off: which, and why."""
    if not refused:
        return ""
    return f"**{actions} off**: <span style='color:#d22'>{refused}</span>. Move it, or Undo."
