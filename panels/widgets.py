"""Small helpers shared by the panels: button states, failure text, event fan-out."""

from __future__ import annotations

from collections.abc import Callable


def set_disabled(handle, disabled: bool) -> None:
    """Disable or enable a GUI element, sending nothing when it is already so (every
    assignment is a message to every open page)."""
    if handle.disabled != disabled:
        handle.disabled = disabled


def failure(title: str, reason: str, message: str) -> str:
    """Markdown for a failed check: the title, the reason word in red, the sentence."""
    return f"**{title}**: <span style='color:#d22'>{reason}</span>: {message}"


def fan_out(*sinks: Callable | None) -> Callable:
    """One event sink calling each of `sinks` (None entries skipped) in turn."""
    active = tuple(sink for sink in sinks if sink is not None)

    def sink(event) -> None:
        for each in active:
            each(event)

    return sink
