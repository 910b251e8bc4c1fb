"""The ordinary install: a wheel built from the checkout, installed into a fresh venv, runs
with its robot profiles, scenarios and case files found as package data.

The fresh venv borrows the dependencies (pinocchio, rerun...) from this environment: its
site-packages folders (with the one pinocchio's cmeel .pth adds) go on sys.path through a
.pth of plain lines, which does not run this environment's .pth hooks (its editable install
of the checkout). The workbench that runs is the wheel's, from a folder outside the
checkout."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest
import tomllib
from setuptools import find_packages

PROJECT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel, built from a copy of what it is made of (setuptools leaves build/ and
    *.egg-info beside the sources it builds: not in the checkout)."""
    source = tmp_path_factory.mktemp("source")
    for name in ("pyproject.toml", "README.md", "workbench", "panels", "assets"):
        if (PROJECT / name).is_dir():
            ignore = shutil.ignore_patterns("__pycache__", "models")  # assets/models: the lab's
            shutil.copytree(PROJECT / name, source / name, ignore=ignore)
        else:
            shutil.copy2(PROJECT / name, source / name)
    out = tmp_path_factory.mktemp("wheel")
    command = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation"]
    command += ["--wheel-dir", str(out), str(source)]
    subprocess.run(command, check=True, capture_output=True, timeout=300)
    (built,) = out.glob("nextage_workbench-*.whl")
    return built


@pytest.fixture(scope="module")
def fresh_venv(wheel, tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("fresh") / "venv"
    venv.create(root, with_pip=False)
    python = root / "bin" / "python"
    site = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    borrowed = [path for path in sys.path if "site-packages" in path]  # with cmeel's prefix
    (Path(site) / "borrowed-dependencies.pth").write_text("\n".join(borrowed) + "\n")
    install = [sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps"]
    subprocess.run([*install, str(wheel)], check=True, capture_output=True, timeout=300)
    return root


def test_the_wheel_holds_every_package_and_the_project_files(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    listed = tomllib.loads((PROJECT / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = find_packages(PROJECT, include=["workbench*", "panels*"])
    assert set(found) <= set(listed["packages"])  # a new package must be listed there
    for folder in ("robots", "scenarios", "cases"):
        files = sorted(p.name for p in (PROJECT / "assets" / folder).glob("*.toml"))
        assert files and all(f"workbench/project_assets/{folder}/{f}" in names for f in files)
    assert not [name for name in names if name.endswith((".png", ".svg", ".rrd"))]


def test_the_installed_wheel_runs_outside_the_checkout(fresh_venv, assets_dir, tmp_path):
    bin_dir = fresh_venv / "bin"
    env = {**os.environ, "PATH": f"{bin_dir}:{os.environ['PATH']}"}
    env.pop("PYTHONPATH", None)

    def workbench(*argv: str) -> subprocess.CompletedProcess:
        done = subprocess.run(
            [bin_dir / "workbench", *argv],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert "Traceback" not in done.stderr, done.stderr
        return done

    where = subprocess.run(
        [bin_dir / "python", "-c", "import workbench; print(workbench.__file__)"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert where.startswith(str(fresh_venv)), where  # the wheel's, not the checkout's

    assert workbench("--version").stdout.strip() == "workbench 0.1.0"
    robots = workbench("robots", "--assets", str(assets_dir))
    assert robots.returncode == 0 and "nextage" in robots.stdout and "available" in robots.stdout
    run = workbench("run", "--stages", "grasp", "--assets", str(assets_dir), "--json", "r.json")
    assert run.returncode == 0, run.stdout + run.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["ok"] and report["stages"]["grasp"]["start"]["verified"]
    assert "project_assets/scenarios/default.toml" in run.stdout  # found as package data
    (recording,) = (tmp_path / "recordings").glob("*.rrd")  # in the current folder
    assert recording.with_suffix(".json").is_file()
