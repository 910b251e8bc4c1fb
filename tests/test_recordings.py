"""The recordings' names and listing, without rerun (workbench/recordings.py); the listing
of real recordings is tested with the recorder (tests/test_record.py)."""

from __future__ import annotations

import subprocess
import sys
from datetime import datetime, timedelta, timezone

from workbench.recordings import (
    format_recordings,
    incomplete_path,
    list_recordings,
    recording_name,
    reserve_path,
)


def test_the_listing_imports_neither_rerun_nor_the_stages():
    code = (
        "import sys, workbench.recordings; "
        "print(sorted({m.split('.')[0] for m in sys.modules} & "
        "{'rerun', 'pinocchio', 'numpy', 'coal', 'pybullet'}))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_a_name_says_scenario_time_and_seed_in_utc():
    started = datetime(2026, 1, 31, 13, 0, 0, tzinfo=timezone(timedelta(hours=1)))
    assert recording_name("my lab/scene", started, 3) == "my_lab_scene-20260131T120000Z-3"
    assert recording_name("...", started, 0) == "scenario-20260131T120000Z-0"


def test_a_reserved_name_is_never_given_twice(tmp_path):
    target = tmp_path / "run.rrd"
    first = reserve_path(target)
    second = reserve_path(target)
    assert (first, second) == (target, tmp_path / "run_2.rrd")
    assert (tmp_path / "run.rrd.part").is_file() and (tmp_path / "run_2.rrd.part").is_file()
    incomplete_path(tmp_path / "run_3.rrd").write_bytes(b"x")  # an incomplete run took _3
    assert reserve_path(target) == tmp_path / "run_4.rrd"


def test_an_empty_folder_lists_nothing(tmp_path):
    assert list_recordings(tmp_path) == []
    assert format_recordings([]) == "no recordings"
