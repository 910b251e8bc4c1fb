"""Figures by command: `workbench plot` on real bench files, `workbench run --figures`.

The bench files and the recording are made here by the real commands (small: a sweep of
two values and two seeds per planner variant, two cases of the lab's file, one run), so
the figures are drawn from what the current code writes. A figure passes when its PNG
opens as an image and its SVG (text kept as text) carries its title, axis labels with
units and the command that produced the data.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from html import unescape
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from workbench.cli import EXIT_USAGE, main
from workbench.plots.benchmarks import OK, load_bench, read_json, verdict
from workbench.readback import read_recording

PROJECT = Path(__file__).resolve().parent.parent
LAB_CASES = str(PROJECT / "assets" / "cases" / "lab.toml")


@pytest.fixture(scope="module")
def assets_args(assets_dir):
    return ["--assets", str(assets_dir), "--offline"]


@pytest.fixture(scope="module")
def bench_files(tmp_path_factory, assets_args) -> dict[str, Path]:
    """Two planner variants swept over the iteration cap, and a delivery bench of a case
    that works and one that cannot be grasped."""
    folder = tmp_path_factory.mktemp("bench")
    files = {}
    for variant in ("true", "false"):
        files[variant] = folder / f"iterations-{variant}.json"
        command = ["bench", "--cases", LAB_CASES, "--case", "lab-default", "--stages", "plan"]
        command += ["--seeds", "2", "--set", f"carry.bidirectional={variant}"]
        command += ["--sweep", "carry.max_iterations=2,300", "--json", str(files[variant])]
        assert main([*command, *assets_args]) == 0
    files["control"] = folder / "delivery.json"
    command = ["bench", "--cases", LAB_CASES, "--case", "lab-default", "--case", "table2-02"]
    command += ["--stages", "control", "--json", str(files["control"])]
    assert main([*command, *assets_args]) == 0
    return files


@pytest.fixture(scope="module")
def run_figures(tmp_path_factory, assets_args):
    """One whole run of the default scenario with --figures; its recording and figures."""
    folder = tmp_path_factory.mktemp("run")
    figures, recordings = folder / "figures", folder / "recordings"
    report = folder / "run.json"
    command = ["run", "--seed", "0", "--figures", str(figures)]
    command += ["--recordings-dir", str(recordings), "--json", str(report)]
    assert main([*command, *assets_args]) == 0
    (recording,) = recordings.glob("*.rrd")
    return figures, recording, json.loads(report.read_text())


def svg_texts(path: Path) -> list[str]:
    """The text elements of an SVG written with svg.fonttype = none."""
    svg = path.read_text(encoding="utf-8")
    return [unescape(t).strip() for t in re.findall(r"<text[^>]*>([^<]*)</text>", svg)]


def check_figure(folder: Path, name: str, *labels: str, source: str = "data: ") -> list[str]:
    """The PNG opens as an image, the SVG carries every label, both files' metadata hold
    `source` (the data's origin, quoted whole; the caption under the plot wraps it), and
    the caption starts with ``data:``; returns the SVG's texts."""
    png, svg = folder / f"{name}.png", folder / f"{name}.svg"
    with Image.open(png) as image:
        image.verify()
    with Image.open(png) as image:
        assert image.format == "PNG" and image.width > 400 and image.height > 200
        assert source in image.info["Description"]
    assert source in unescape(re.search(r"<dc:description>([^<]*)<", svg.read_text()).group(1))
    texts = svg_texts(svg)
    joined = "\n".join(texts)
    for label in labels:
        assert label in texts or label in joined, f"{name}: no {label!r} in {texts}"
    assert any(t.startswith("data: ") for t in texts)
    return texts


# ---------------------------------------------------------------------------- bench files


def test_the_sweep_of_two_planner_variants_is_one_figure(bench_files, tmp_path, capsys):
    out = tmp_path / "figures"
    files = [str(bench_files["true"]), str(bench_files["false"])]
    assert main(["plot", *files, "--out", str(out), "--metric", "plan.iterations"]) == 0
    assert "sweep-carry.max_iterations.png" in capsys.readouterr().out
    check_figure(
        out,
        "sweep-carry.max_iterations",
        "verified runs (%)",
        "plan: iterations",
        "carry.max_iterations (swept), log scale",
        "carry.bidirectional=true",
        "carry.bidirectional=false",
        source=read_json(bench_files["false"])["command"],
    )
    assert (
        "--set carry.bidirectional=false --sweep carry.max_iterations=2,300"
        in (read_json(bench_files["false"])["command"])
    )
    # Each file's verdicts per swept value, too.
    check_figure(out, "verdicts-iterations-true", "runs (cases x seeds)", "carry.max_iterations=2")


def test_verdicts_come_from_the_file_not_from_names_known_in_advance(bench_files):
    sweep = load_bench(bench_files["true"], read_json(bench_files["true"]))
    assert sweep.setting == "carry.max_iterations" and sweep.values == ("2", "300")
    capped, free = sweep.runs
    assert {verdict(e, sweep.stages) for e in capped} == {"plan: max_iterations"}
    assert {verdict(e, sweep.stages) for e in free} == {OK}
    delivery = load_bench(bench_files["control"], read_json(bench_files["control"]))
    verdicts = {e["name"]: verdict(e, delivery.stages) for e in delivery.entries}
    assert verdicts["lab-default"] == OK
    assert verdicts["table2-02"].startswith("grasp: ")  # the lab's file says it cannot
    assert verdict({"plan": {"ok": True, "verified": False, "reason": "ok"}}, ["plan"]) == (
        "plan: not verified"
    )


def test_a_case_file_gets_verdicts_times_and_errors(bench_files, tmp_path):
    out = tmp_path / "figures"
    assert main(["plot", str(bench_files["control"]), "--out", str(out)]) == 0
    delivery = read_json(bench_files["control"])
    reason = delivery["cases"][1]["grasp"]["start"]["reason"]
    check_figure(
        out,
        "verdicts-delivery",
        "Verdicts per case: 1 of 2 runs verified (50%)",
        "runs (cases x seeds)",
        "ok (1)",
        "lab-default",
        "table2-02",
        f"grasp: {reason} (1)",
        source=delivery["command"],
    )
    check_figure(
        out,
        "times-delivery",
        "wall time (s), log scale",
        "grasp.start",
        "plan",
        "trajectory",
        "control",
    )
    check_figure(
        out,
        "errors-delivery",
        "control: final position error (mm)",
        "control: tracking RMS (mrad)",
    )


# ---------------------------------------------------------------------------- one run


def test_run_draws_its_figures_from_its_recording(run_figures):
    figures, recording, _ = run_figures
    phases = [name for name, _, _ in read_recording(recording).phases]
    assert len(phases) >= 2
    command = "workbench run --seed 0 --figures"
    check_figure(
        figures,
        "joints",
        "q (rad)",
        "dq (rad/s)",
        "ddq (rad/s²)",
        "time (s)",
        "left arm",
        "LARM_JOINT0",
        *phases,
        source=command,
    )
    check_figure(figures, "path", "x (m)", "y (m)", "z (m)", "wall", "trajectory", source=command)
    check_figure(figures, "torques", "time (s)", "effort limit", *phases)
    check_figure(figures, "tracking", "q_ref - q (mrad)", "hand to hook", *phases)


def test_a_run_that_stops_before_the_simulation_draws_what_it_has(tmp_path, assets_args):
    figures = tmp_path / "figures"
    command = ["run", "--stages", "trajectory", "--figures", str(figures)]
    command += ["--recordings-dir", str(tmp_path / "recordings")]
    assert main([*command, *assets_args]) == 0
    assert sorted(p.name for p in figures.glob("*.png")) == ["joints.png", "path.png"]
    texts = check_figure(figures, "joints", "ddq (rad/s²)", source="--stages trajectory")
    assert any("the timed trajectory" in t for t in texts)
    assert "phases (shaded)" not in texts  # nothing was simulated: no phases to shade
    path_texts = check_figure(figures, "path", "trajectory", "planned carry (waypoints)")
    assert "simulated cube" not in path_texts


def test_the_sidecar_of_a_recording_plots_the_same_figures(run_figures, tmp_path):
    figures, recording, _ = run_figures
    out = tmp_path / "figures"
    sidecar = recording.with_suffix(".json")
    assert main(["plot", str(sidecar), "--out", str(out), "--format", "png"]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in figures.glob("*.png"))
    with Image.open(out / "path.png") as image:
        assert image.info["Description"].startswith(f"data: recording {recording.name} (")


def test_the_recording_reads_back_what_the_run_reported(run_figures, scene):
    _, recording, report = run_figures
    run = read_recording(recording)
    control = report["stages"]["control"]
    assert run.scenario == "default" and run.seed == 0
    assert len(run.plan_path) == report["stages"]["plan"]["carry_waypoints"]
    assert run.duration == pytest.approx(control["duration_s"], abs=2e-3)
    assert run.phases[0][1] == 0.0 and run.phases[-1][2] == pytest.approx(run.duration)
    goal = np.array(scene.scenario.cube_goal.xyz)
    final = np.linalg.norm(run.cube_path[-1, 1:] - goal)
    assert final == pytest.approx(control["final_position_error_m"], abs=1e-4)
    limits = run.limits["left_arm"]
    ids = [scene.model.getJointId(name) for name in limits.joints]
    v = [scene.model.joints[i].idx_v for i in ids]
    np.testing.assert_allclose(limits.effort, scene.model.effortLimit[v])
    assert set(run.boxes) >= {"table", "obstacles/wall", "cube_start", "cube_goal"}
    np.testing.assert_allclose(run.boxes["cube_goal"].center, goal, atol=1e-6)


# ---------------------------------------------------------------------------- the README


def test_the_documented_figures_are_committed_small_and_quote_commands_they_show():
    """The figures of docs/measurements.md (linked from the README)."""
    readme = (PROJECT / "docs" / "measurements.md").read_text(encoding="utf-8")
    shown = re.findall(r"!\[[^\]]*\]\(\.\./(assets/figures/[^)]+\.png)\)", readme)
    assert len(shown) >= 9  # Figures 5, 6, 9, 10, 7-8 and the distributions
    paths = [PROJECT / name for name in shown]
    assert sum(path.stat().st_size for path in paths) < 1_000_000
    flat = " ".join(readme.split())
    for path in paths:
        with Image.open(path) as image:
            described = image.info["Description"].removeprefix("data: ")
        for source in described.split("; "):
            command = re.sub(r"  \([^)]*\)$", "", source)  # "  (file.json)" names the file
            assert command in flat, f"{path.name}: the README does not show {command!r}"


# ---------------------------------------------------------------------------- bad input


def test_bad_input_is_named(tmp_path, capsys, run_figures, assets_args):
    not_json = tmp_path / "notes.json"
    not_json.write_text("{ nope")
    assert main(["plot", str(not_json), "--out", str(tmp_path)]) == EXIT_USAGE
    assert "notes.json" in capsys.readouterr().err
    report = tmp_path / "report.json"
    report.write_text(json.dumps(run_figures[2]))
    assert main(["plot", str(report), "--out", str(tmp_path)]) == EXIT_USAGE
    assert "recording" in capsys.readouterr().err
    assert main(["plot", str(tmp_path / "missing.rrd"), "--out", str(tmp_path)]) == EXIT_USAGE
    assert "missing.rrd" in capsys.readouterr().err
    arguments = ["run", "--stages", "grasp", "--no-record", "--figures", str(tmp_path)]
    assert main([*arguments, *assets_args]) == EXIT_USAGE
    assert "--no-record" in capsys.readouterr().err


def test_the_core_never_imports_matplotlib():
    code = (
        "import sys, workbench, workbench.cli, workbench.bench, workbench.record, "
        "workbench.readback; print(sorted(m for m in sys.modules if 'matplotlib' in m))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"
