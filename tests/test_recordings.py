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


def test_prune_removes_the_oldest_beyond_the_count_or_the_size_with_their_sidecars(tmp_path):
    from workbench.recordings import RecordingBudget, list_recordings, prune_recordings

    names = [f"default-2026010{day}T120000Z-0" for day in range(1, 6)]
    for name in names:
        (tmp_path / f"{name}.rrd").write_bytes(b"x" * 1000)
        (tmp_path / f"{name}.json").write_text("{}")
    removed = prune_recordings(tmp_path, RecordingBudget(count=3, megabytes=None))
    assert [info.path.stem for info in removed] == names[:2]
    assert not (tmp_path / f"{names[0]}.json").exists()
    removed = prune_recordings(tmp_path, RecordingBudget(count=None, megabytes=0.0025))
    assert [info.path.stem for info in removed] == names[2:3]
    assert [info.path.stem for info in list_recordings(tmp_path)] == names[3:]
    assert prune_recordings(tmp_path, RecordingBudget()) == []


def test_workbench_recordings_prune_on_the_command_line(tmp_path):
    from workbench.cli import main

    for day in range(1, 4):
        (tmp_path / f"default-2026010{day}T120000Z-0.rrd").write_bytes(b"x")
    assert main(["recordings", "--dir", str(tmp_path), "--prune", "--keep", "1"]) == 0
    assert [p.name for p in tmp_path.glob("*.rrd")] == ["default-20260103T120000Z-0.rrd"]
