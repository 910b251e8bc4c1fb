"""Errors and notices: a notification in every open page, a log line, and a status line.

viser's notifications belong to one client each, so a notice goes to every client that is
connected when it happens; the status line (a markdown element of the shared GUI) keeps the
last one for pages opened later.
"""

from __future__ import annotations

import logging

import viser

log = logging.getLogger("panels")


class Notifier:
    def __init__(self, server: viser.ViserServer):
        self._server = server
        self.status = server.gui.add_markdown("Ready.")

    def error(self, title: str, error: BaseException | str, trace: bool = True) -> None:
        """A failure the user must see; the last good result stays on screen. `trace`:
        log the exception's traceback (not for refusals, which are expected)."""
        text = str(error) or type(error).__name__
        if isinstance(error, BaseException) and trace:
            log.error("%s: %s", title, text, exc_info=error)
        else:
            log.warning("%s: %s", title, text)
        self.status.content = f"**{title}**: {_escape(text)}"
        self._broadcast(title, text, color="red", auto_close_seconds=None)

    def info(self, title: str, body: str = "", notify: bool = False) -> None:
        log.info("%s %s", title, body)
        self.status.content = f"**{title}** {_escape(body)}".strip()
        if notify:
            self._broadcast(title, body, color="blue", auto_close_seconds=6.0)

    def _broadcast(self, title: str, body: str, color: str, auto_close_seconds):
        for client in self._server.get_clients().values():
            try:
                client.add_notification(
                    title, body, color=color, auto_close_seconds=auto_close_seconds
                )
            except Exception:  # a page closing at this moment must not hide the error
                log.debug("could not notify client %s", client.client_id, exc_info=True)


def _escape(text: str) -> str:
    """Keep text literal inside markdown (no accidental emphasis or links)."""
    for character in "\\`*_[]<>":
        text = text.replace(character, "\\" + character)
    return text
