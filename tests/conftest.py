"""Shared fixtures: the model files, the default scenario and its scene (built once)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from workbench.scenario import load_scenario
from workbench.scene import Scene

PROJECT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def assets_dir() -> Path:
    """The model files: $WORKBENCH_ASSETS (CI sets it), else ../shared/assets."""
    candidate = Path(os.environ.get("WORKBENCH_ASSETS", PROJECT.parent / "shared" / "assets"))
    if not candidate.is_absolute():
        candidate = PROJECT / candidate
    if not (candidate / "nextagea_description").is_dir():
        pytest.fail(f"model files not found at {candidate}: set WORKBENCH_ASSETS")
    return candidate


@pytest.fixture(scope="session")
def default_scenario():
    return load_scenario(PROJECT / "assets" / "scenarios" / "default.toml")


@pytest.fixture(scope="session")
def scene(default_scenario, assets_dir) -> Scene:
    return Scene(default_scenario, assets_dir)
