"""Small helpers shared by the panels: button states, failure text, words said once."""

from __future__ import annotations

import re

from workbench import palette
from workbench.results import said_once

_CM = re.compile(r"(-?\d+(?:\.\d+)?) cm\b")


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


def in_mm(text: str) -> str:
    """`text` with its centimetres in millimetres: the page says small distances in one
    unit (the stages' messages say cm, the figures beside them mm)."""
    return _CM.sub(lambda match: f"{float(match[1]) * 10:.0f} mm", text)


def _swatch(rgb, label: str, opacity: float = 1.0) -> str:
    r, g, b = rgb
    box = (
        f"<span style='display:inline-block;width:0.9em;height:0.9em;margin-right:0.3em;"
        f"vertical-align:middle;background:rgba({r},{g},{b},{opacity})'></span>"
    )
    return f"{box}{label}"


def legend() -> str:
    """Markdown naming every colour the scene is drawn in."""
    entries = [
        _swatch(palette.START, "the cube where it starts"),
        _swatch(palette.GOAL, "where it goes; the goal grasp (ghost)", 0.5),
        _swatch(palette.INVALID, "refused or unreachable"),
        _swatch(palette.OBSTACLE, "obstacle"),
        _swatch(palette.TABLE, "table"),
        _swatch(palette.TREES[0], "search tree from the start"),
        _swatch(palette.TREES[1], "search tree from the goal"),
        _swatch(palette.CARRIED, "carried: the planned trail, the simulated cube"),
        *(
            _swatch(rgb, f"hands' path: {'lift and set down' if name == 'lift' else name}")
            for name, rgb in palette.PHASES.items()
            if name != "set_down"  # drawn as the lift, in its colour
        ),
    ]
    return "**Legend**  \n" + "  \n".join(entries)
