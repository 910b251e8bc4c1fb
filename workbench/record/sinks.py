"""Where a recording goes besides its file: a rerun viewer (reachable? can one be spawned
here?), and why the file writer stopped when it did."""

from __future__ import annotations

import os
import shutil
import socket
import sys
import urllib.parse
from pathlib import Path

DEFAULT_VIEWER_PORT = 9876


def viewer_reachable(url: str, timeout_s: float) -> bool:
    """Whether something accepts TCP connections at the viewer address `url`.

    rerun's gRPC sink stalls set_sinks and disconnect by 5 s each when nothing listens."""
    parsed = urllib.parse.urlparse(url)
    host = parsed.hostname or "127.0.0.1"
    port = parsed.port or DEFAULT_VIEWER_PORT
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return True
    except OSError:
        return False


def cannot_spawn_viewer() -> str | None:
    """Why no viewer can be spawned here, or None."""
    if shutil.which("rerun") is None:
        return "the rerun executable is not on PATH"
    on_linux = sys.platform.startswith("linux")
    if on_linux and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "no display (neither DISPLAY nor WAYLAND_DISPLAY is set)"
    return None


def write_failure(path: Path, error: Exception) -> str:
    """Why rerun's file writer stopped: it says only that it did, so the cause comes from
    writing a little to the file here (`No space left on device`), which is then cut back;
    rerun's own message when that write works."""
    try:
        size = path.stat().st_size
        descriptor = os.open(path, os.O_WRONLY | os.O_APPEND)
        try:
            probe = memoryview(bytes(1 << 16))
            while probe:
                probe = probe[os.write(descriptor, probe) :]
            os.fsync(descriptor)
        finally:
            try:
                os.ftruncate(descriptor, size)
            finally:
                os.close(descriptor)
    except OSError as cause:
        return f"cut short ({cause.strerror or cause})"
    return f"cut short ({error})"
