"""The status line and the notifications: drawn from the state's `notice`.

Anyone reports a failure through `Notifier.error`, or puts a `Notice` in the state; the
renderer shows the latest notice in the status line, which pages opened later see too,
and pops a notice that asks for it up in every page connected at that moment (viser's
notifications belong to one client each).
"""

from __future__ import annotations

import logging

import viser

from panels.state import Notice, Snapshot, WorkbenchState
from panels.widgets import in_mm

log = logging.getLogger("panels")


class Notifier:
    def __init__(self, server: viser.ViserServer, state: WorkbenchState):
        self._server = server
        self._state = state
        self._shown: Notice | None = None
        self.status = server.gui.add_markdown("Ready.", order=0.0)  # above every panel

    def error(self, title: str, error: BaseException | str, trace: bool = True) -> None:
        """A failure the user must see; the last good result stays on screen. `trace`:
        log the exception's traceback (not for refusals, which are expected)."""
        text = str(error) or type(error).__name__
        if isinstance(error, BaseException) and trace:
            log.error("%s: %s", title, text, exc_info=error)
        else:
            log.warning("%s: %s", title, text)
        self._state.update(notice=Notice(title, text, error=True, notify=True))

    def render(self, snapshot: Snapshot) -> None:
        notice = snapshot.notice
        if notice is None:
            self.status.content = "Ready."
        elif notice.error:
            self.status.content = f"**{notice.title}**: {_escape(in_mm(notice.body))}"
        else:
            body = _escape(in_mm(notice.body))
            self.status.content = f"**{notice.title}**: {body}" if body else f"**{notice.title}**"
        if notice is not self._shown:
            self._shown = notice
            if notice is not None and notice.notify:
                self._broadcast(notice)

    def tick(self, now: float, snapshot: Snapshot) -> None:
        """Nothing live: the status line changes with the state only."""

    def _broadcast(self, notice: Notice):
        color = "red" if notice.error else "blue"
        close = None if notice.error else 6.0
        for client in self._server.get_clients().values():
            try:
                client.add_notification(
                    notice.title, notice.body, color=color, auto_close_seconds=close
                )
            except Exception:  # a page closing at this moment must not hide the error
                log.debug("could not notify client %s", client.client_id, exc_info=True)


def _escape(text: str) -> str:
    """Keep text literal inside markdown (no accidental emphasis or links)."""
    for character in "\\`*_[]<>":
        text = text.replace(character, "\\" + character)
    return text
