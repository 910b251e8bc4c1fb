"""Small helpers shared by the panels: button states, failure text, words said once."""

from __future__ import annotations


def set_disabled(handle, disabled: bool) -> None:
    """Disable or enable a GUI element, sending nothing when it is already so (every
    assignment is a message to every open page)."""
    if handle.disabled != disabled:
        handle.disabled = disabled


def said_once(word: str, message: str) -> str:
    """`message` without a leading "`word`: " (a message that starts with its own reason
    word, "collision: ...", reads "collision: collision: ..." after the reason)."""
    head, colon, rest = message.partition(": ")
    return rest if colon and head.strip().lower() == word.strip().lower() else message


def failure(title: str, reason: str, message: str) -> str:
    """Markdown for a failed check: the title, the reason word in red, the sentence."""
    return f"**{title}**: <span style='color:#d22'>{reason}</span>: {said_once(reason, message)}"
