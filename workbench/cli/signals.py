"""Ctrl-C, SIGTERM and SIGHUP: how each command stops for them (workers reaped, partial
files marked, exit 128 + the signal)."""

from __future__ import annotations

import contextlib
import os
import signal
import threading

from workbench.cli.terminal import Terminal

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""What stops a command the way Ctrl-C does: Ctrl-C, `kill` (and `timeout`, systemd,
docker stop), and the terminal closing. The exit code is 128 + the signal's number."""


class Stopped(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised in the main thread as Ctrl-C's KeyboardInterrupt is, so that
    a command stops for them as it does for Ctrl-C (workers reaped, partial files marked)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def exit_code_of(interrupt: BaseException) -> int:
    """128 + the signal that stopped the command, as shells report it (Ctrl-C: 130)."""
    return 128 + getattr(interrupt, "signum", signal.SIGINT)


def _raise_stopped(signum, frame):
    raise Stopped(signum)


@contextlib.contextmanager
def signals_stop_like_interrupts():
    """While the block runs (in the main thread, where signals are handled), SIGTERM and
    SIGHUP raise `Stopped`."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {  # a signal ignored by who started us (nohup: SIGHUP) stays ignored
        signum: signal.signal(signum, _raise_stopped)
        for signum in STOP_SIGNALS[1:]
        if signal.getsignal(signum) is not signal.SIG_IGN
    }
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


@contextlib.contextmanager
def first_interrupt_cancels(cancel: threading.Event, stopped_by: list[int], terminal: Terminal):
    """While the block runs, the first Ctrl-C (or SIGTERM, SIGHUP) sets `cancel` and is
    noted in `stopped_by`: the running stage stops at its next check, the pipeline returns,
    the recording is closed as incomplete. A second one raises KeyboardInterrupt (`Stopped`)
    as usual. Only in the main thread (signals go there)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_signal(signum, frame):
        if stopped_by:  # the second: stop at once
            raise KeyboardInterrupt if signum == signal.SIGINT else Stopped(signum)
        cancel.set()
        stopped_by.append(signum)
        how = "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name
        terminal.err.print(f"interrupted ({how}): stopping the run (again to stop at once)")

    with stop_signals_handled_by(on_signal):
        yield


@contextlib.contextmanager
def stop_signals_handled_by(handler):
    """While the block runs, `handler` receives STOP_SIGNALS; the previous handlers come
    back after it. An ignored signal (SIGINT of a background job, nohup's SIGHUP) stays so."""
    previous = {
        signum: signal.getsignal(signum)
        for signum in STOP_SIGNALS
        if signal.getsignal(signum) is not signal.SIG_IGN
    }
    for signum in previous:
        signal.signal(signum, handler)
    try:
        yield
    finally:
        for signum, handler_before in previous.items():
            signal.signal(signum, handler_before)


_END = b"\0"
"""What ends the relay of `signals_set_event` (no signal has the number 0)."""


@contextlib.contextmanager
def signals_set_event(stop: threading.Event, stopped_by: list[int]):
    """While the block runs, Ctrl-C, SIGTERM and SIGHUP set `stop` (noted in `stopped_by`):
    the server stops its worker and returns, and nothing is cut off mid-way.

    A thread relays them: Python runs a signal's handler only in the main thread, once that
    thread runs Python again, and `serve`'s main thread sleeps in `stop.wait()`, which a
    signal that lands in another of its threads does not wake (a SIGTERM'd `workbench
    serve` that never exited); a handler that set the event there could also meet the
    event's lock held by that same thread. So the handlers do nothing, and
    `signal.set_wakeup_fd` has each signal's number written to a pipe from wherever it
    lands; the relay thread reads it, notes it and sets `stop`."""
    read_end, write_end = os.pipe()
    os.set_blocking(write_end, False)  # as set_wakeup_fd asks

    def relay() -> None:
        while (byte := os.read(read_end, 1)) != _END:
            if byte[0] in STOP_SIGNALS:
                stopped_by.append(byte[0])
                stop.set()

    relay_thread = threading.Thread(target=relay, name="stop-signals", daemon=True)
    relay_thread.start()
    previous_fd = signal.set_wakeup_fd(write_end)
    try:
        with stop_signals_handled_by(lambda signum, frame: None):
            yield
    finally:
        signal.set_wakeup_fd(previous_fd)
        os.write(write_end, _END)
        relay_thread.join()
        os.close(read_end)
        os.close(write_end)
