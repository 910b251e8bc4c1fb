"""The command line: run, bench and their errors, in-process."""

from __future__ import annotations

import json

import pytest

from workbench.cli import EXIT_USAGE, main


@pytest.fixture()
def assets_args(assets_dir):
    return ["--assets", str(assets_dir), "--offline"]


def test_run_grasp_prints_verified_grasps(capsys, assets_args):
    assert main(["run", "--stages", "grasp", *assets_args]) == 0
    out = capsys.readouterr().out
    assert out.count("verified") >= 2
    assert "start" in out and "goal" in out


def test_run_plan_writes_a_report(tmp_path, capsys, assets_args):
    report = tmp_path / "run.json"
    assert (
        main(["run", "--stages", "plan", "--seed", "2", "--json", str(report), *assets_args]) == 0
    )
    data = json.loads(report.read_text())
    assert data["ok"] and data["seed"] == 2
    assert data["stages"]["plan"]["verified"]
    assert data["stages"]["plan"]["waypoints"] > 10
    assert "IK calls" in capsys.readouterr().out


def test_bad_scenario_is_named(tmp_path, capsys, assets_args):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\n")
    assert main(["run", str(bad), *assets_args]) == EXIT_USAGE
    out = capsys.readouterr().out
    assert "bad.toml" in out and "is missing" in out


def test_missing_model_files_say_how_to_provide_them(tmp_path, capsys):
    assert main(["run", "--stages", "grasp", "--assets", str(tmp_path), "--offline"]) == EXIT_USAGE
    out = capsys.readouterr().out
    assert "WORKBENCH_ASSETS" in out and "workbench assets fetch" in out


def test_unknown_setting_is_refused(capsys, assets_args):
    assert main(["run", "--set", "plan.no_such_option=1", *assets_args]) == EXIT_USAGE
    assert "no_such_option" in capsys.readouterr().out


def test_bench_writes_json_per_case_and_seed(tmp_path, capsys, assets_args):
    cases = tmp_path / "cases.toml"
    cases.write_text(
        'scenario = "default"\n'
        '[[case]]\nname = "lab-default"\n'
        "start = { xyz = [0.33, -0.3, 0.93], yaw = 0.0 }\n"
        "goal = { xyz = [0.4, 0.11, 0.93], yaw = 0.0 }\n"
        '[[case]]\nname = "far"\n'
        "start = { xyz = [0.33, -0.3, 0.93], yaw = 0.0 }\n"
        "goal = { xyz = [1.2, 0.3, 0.93], yaw = 0.0 }\n"
    )
    out = tmp_path / "out.json"
    code = main(
        [
            "bench",
            "--cases",
            str(cases),
            "--stages",
            "plan",
            "--seeds",
            "2",
            "--json",
            str(out),
            *assets_args,
        ]
    )
    assert code == 0
    data = json.loads(out.read_text())
    assert [(c["name"], c["seed"]) for c in data["cases"]] == [
        ("lab-default", 0),
        ("lab-default", 1),
        ("far", 0),
        ("far", 1),
    ]
    first = data["cases"][0]
    assert first["grasp"]["start"]["verified"] and first["grasp"]["goal"]["verified"]
    assert "warm_seconds" in first["grasp"]["start"]
    assert first["plan"]["verified"] and first["plan"]["waypoints"] > 10
    far = data["cases"][2]
    assert far["grasp"]["goal"]["reason"] == "unreachable"
    assert far["plan"]["reason"] == "not_run"
    assert data["summary"]["plan"]["verified"] == 2
    assert data["summary"]["grasp"]["verified"] == 6


def test_bench_sweep_runs_once_per_value(tmp_path, assets_args):
    cases = tmp_path / "cases.toml"
    cases.write_text(
        'scenario = "default"\n[[case]]\nname = "lab"\n'
        "start = { xyz = [0.33, -0.3, 0.93] }\ngoal = { xyz = [0.4, 0.11, 0.93] }\n"
    )
    out = tmp_path / "sweep.json"
    code = main(
        [
            "bench",
            "--cases",
            str(cases),
            "--stages",
            "plan",
            "--sweep",
            "plan.max_iterations=1,500",
            "--set",
            "plan.bidirectional=false",
            "--json",
            str(out),
            *assets_args,
        ]
    )
    assert code == 0
    data = json.loads(out.read_text())
    assert data["sweep"]["values"] == ["1", "500"]
    capped, free = (run["cases"][0]["plan"] for run in data["runs"])
    assert capped["reason"] == "max_iterations"
    assert free["verified"]
