"""Shared fixtures: the model files, the default scenario and its scene (built once)."""

from __future__ import annotations

from pathlib import Path

import pytest

from workbench.assets import ensure_assets
from workbench.scenario import load_scenario
from workbench.scene import Scene

PROJECT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def assets_dir() -> Path:
    """The model files, found the way the workbench finds them ($WORKBENCH_ASSETS, which
    CI points at ../shared/assets; assets/models/; the user cache), or fetched."""
    return ensure_assets().package_dir


@pytest.fixture(scope="session")
def default_scenario():
    return load_scenario(PROJECT / "assets" / "scenarios" / "default.toml")


@pytest.fixture(scope="session")
def scene(default_scenario, assets_dir) -> Scene:
    return Scene(default_scenario, assets_dir)
