"""What a recording keeps of a run, and where it goes (a file, a viewer, both)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from workbench.record.sinks import DEFAULT_VIEWER_PORT

APPLICATION_ID = "nextage_workbench"
"""rerun's application id of every recording (the viewer groups recordings by it)."""


@dataclass(frozen=True)
class RecorderOptions:
    """Where a recording goes and how much of a run it keeps."""

    directory: Path | None = None
    """Folder of the .rrd and its sidecar; None: `default_recordings_dir()`."""
    path: Path | None = None
    """Exact .rrd path (the sidecar goes beside it); overrides `directory` and the name
    (``<stem>.incomplete.rrd`` when the run does not get to its end)."""
    save: bool = True
    """Write a file. False with `connect` or `spawn`: stream to the viewer only."""
    connect: str | None = None
    """Stream to a running viewer at this gRPC address, e.g. rerun+http://127.0.0.1:9876/proxy."""
    spawn: bool = False
    """Start a viewer (the `rerun` executable, on a machine with a display) and stream to it."""
    spawn_port: int = DEFAULT_VIEWER_PORT
    application_id: str = APPLICATION_ID
    tree_every: int = 10
    """Log each planner tree whole every this many planner iterations, or every tenth of the
    iterations so far once that is longer (a long search costs ~10 snapshots per tenfold
    growth, not thousands), and at the end."""
    transform_rate: float = 50.0
    """Rate (Hz) of the robot's and the cube's placements in the 3D view (the scalars keep every
    step)."""
    trajectory_rate: float = 100.0
    """Rate (Hz) at which the timed trajectory is sampled."""
    flush_every: float = 1.0
    """Send the buffered simulation steps at most this often (s of wall clock), and at the end:
    a live viewer follows the run, and the calls stay few (a send costs ~0.25 ms of CPU per
    entity whatever its rows, ~45 entities: ~12 ms a flush, measured)."""
    viewer_timeout: float = 0.5
    """How long (s) to wait for a viewer to accept a connection before streaming without it."""
