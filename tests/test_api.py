"""The public API re-exported in `workbench/__init__.py`, imported on first use."""

from __future__ import annotations

import subprocess
import sys

import pytest

import workbench


def test_every_name_of_the_api_resolves_to_its_module():
    assert workbench.__all__ and len(set(workbench.__all__)) == len(workbench.__all__)
    for name in workbench.__all__:
        value = getattr(workbench, name)
        assert getattr(value, "__module__", "workbench").startswith("workbench"), name
    assert set(workbench.__all__) <= set(dir(workbench))


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'plan_everything'"):
        workbench.plan_everything  # noqa: B018


def test_importing_the_package_loads_no_stage():
    """The stages (pinocchio, coal, pybullet) load when a name of theirs is first used."""
    heavy = "('pinocchio', 'pybullet', 'coal')"
    code = f"import sys, workbench; print(sorted(m for m in {heavy} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
