"""Rerun recordings of runs: a `Recorder` is the pipeline's event sink that writes one
`.rrd` file per run and its JSON sidecar (`recorder`); the entity paths it writes
(`entities`), the layout the file opens on (`blueprint`), what it holds from the start
(`static`), its columns (`columns`), the simulated run's steps (`simulation`), the
sidecar's figures (`summary`), its options (`options`) and its viewers and files
(`sinks`) each have a module. `workbench.recordings` names and lists the files without
importing rerun.

The names below are imported when first used (PEP 562): `workbench.record.entities` is
read by the read-back and the plots without importing the recorder's rerun and pinocchio.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "APPLICATION_ID": "workbench.record.options",
    "DEFAULT_VIEWER_PORT": "workbench.record.sinks",
    "Recorder": "workbench.record.recorder",
    "RecorderOptions": "workbench.record.options",
    "build_blueprint": "workbench.record.blueprint",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'workbench.record' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
