"""The command line: run, bench and their results; every error path's exit code and
message, on stderr, without a traceback; an interrupted run."""

from __future__ import annotations

import contextlib
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from workbench import assets as wa
from workbench.cli import EXIT_FAILED, EXIT_USAGE, main
from workbench.recordings import list_recordings

PROJECT = Path(__file__).resolve().parent.parent
LAB_CASES = str(PROJECT / "assets" / "cases" / "lab.toml")


@pytest.fixture()
def assets_args(assets_dir):
    return ["--assets", str(assets_dir), "--offline"]


def outputs(capsys) -> tuple[str, str]:
    """stdout and stderr so far; neither may hold a traceback."""
    captured = capsys.readouterr()
    assert "Traceback" not in captured.out + captured.err
    return captured.out, captured.err


def test_run_grasp_prints_verified_grasps(tmp_path, capsys, assets_args):
    recordings = tmp_path / "recordings"
    assert (
        main(["run", "--stages", "grasp", "--recordings-dir", str(recordings), *assets_args]) == 0
    )
    out, err = outputs(capsys)
    assert out.count("verified") >= 2
    assert "start" in out and "goal" in out
    assert err == ""
    (recording,) = list_recordings(recordings)
    assert recording.verdict == "ok" and f"recording written to {recording.path}" in out


def test_run_plan_writes_a_report(tmp_path, capsys, assets_args):
    report = tmp_path / "new" / "folder" / "run.json"  # folders are made as needed
    code = main(
        ["run", "--stages", "plan", "--seed", "2", "--json", str(report), "--no-record"]
        + assets_args
    )
    assert code == 0
    data = json.loads(report.read_text())
    assert data["ok"] and data["seed"] == 2
    assert data["stages"]["plan"]["verified"]
    assert data["stages"]["plan"]["waypoints"] > 10
    assert "IK calls" in outputs(capsys)[0]


def test_a_failed_stage_exits_with_1(tmp_path, capsys, assets_args):
    scenario = tmp_path / "far.toml"
    default = (PROJECT / "assets" / "scenarios" / "default.toml").read_text()
    scenario.write_text(default.replace("[0.4, 0.11, 0.93]", "[1.2, 0.3, 0.93]"))
    assert "[1.2, 0.3, 0.93]" in scenario.read_text()
    code = main(["run", str(scenario), "--stages", "grasp", "--no-record", *assets_args])
    assert code == EXIT_FAILED
    out, _ = outputs(capsys)
    assert "failed at grasp: unreachable" in out


def test_bad_scenario_is_named(tmp_path, capsys, assets_args):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\n")
    assert main(["run", str(bad), *assets_args]) == EXIT_USAGE
    out, err = outputs(capsys)
    assert "bad.toml" in err and "is missing" in err and out == ""


def test_missing_model_files_say_how_to_provide_them(tmp_path, capsys):
    assert main(["run", "--stages", "grasp", "--assets", str(tmp_path), "--offline"]) == EXIT_USAGE
    out, err = outputs(capsys)
    assert "WORKBENCH_ASSETS" in err and "workbench assets fetch" in err and out == ""


# ---------------------------------------------------------------------------- bad input


@pytest.fixture()
def a_file(tmp_path) -> Path:
    path = tmp_path / "a_file"
    path.write_text("not a folder")
    return path


@pytest.fixture()
def immutable_folder(tmp_path):
    """A folder nobody may write in, root included (`chattr +i`: root ignores mode bits)."""
    folder = tmp_path / "immutable"
    folder.mkdir()
    if shutil.which("chattr") is None:
        pytest.skip("chattr is not installed")
    made = subprocess.run(["chattr", "+i", str(folder)], capture_output=True)
    if made.returncode != 0:
        if os.geteuid() == 0:
            pytest.skip(f"chattr +i failed here: {made.stderr.decode().strip()}")
        folder.chmod(0o500)  # not root: the mode bits are enough
    yield folder
    subprocess.run(["chattr", "-i", str(folder)], capture_output=True)
    folder.chmod(0o700)


BAD_INPUT = [
    # argv after the command's own model-file options, the fragment the message must hold
    (["bench", "--cases", LAB_CASES, "--seeds", "0"], "argument --seeds: must be at least 1"),
    (["bench", "--cases", LAB_CASES, "--seeds", "-3"], "argument --seeds: must be at least 1"),
    (["bench", "--cases", LAB_CASES, "--reachability", "-1"], "argument --reachability"),
    (["bench", "--cases", LAB_CASES, "--jobs", "0"], "argument --jobs: must be at least 1"),
    (["bench", "--cases", LAB_CASES, "--jobs", "all"], "--jobs: expected an integer or auto"),
    (["bench", "--cases", LAB_CASES, "--ray", "auto", "--jobs", "2"], "--jobs with --ray auto"),
    (["run", "--time-limit", "-1"], "argument --time-limit: must be more than 0, not -1.0"),
    (["run", "--time-limit", "0"], "argument --time-limit: must be more than 0"),
    (["run", "--time-limit", "nan"], "argument --time-limit: must be a finite number, not nan"),
    (["bench", "--cases", LAB_CASES, "--time-limit", "inf"], "argument --time-limit"),
    (["run", "--time-limit", "soon"], "argument --time-limit: expected a number, not 'soon'"),
    (["run", "--seed", "-1"], "argument --seed: must be at least 0, not -1"),
    (["run", "--seed", "1.5"], "argument --seed: expected an integer"),
    (["serve", "--port", "70000"], "argument --port: must be at least 1 and at most 65535"),
    (["serve", "--scenarios-dir", LAB_CASES], f"--scenarios-dir: {LAB_CASES} is not a folder"),
    (["serve", "--scenarios-dir", "/nonexistent/x"], "--scenarios-dir: /nonexistent/x: no such"),
    (
        ["serve", "--recordings-dir", f"{LAB_CASES}/x"],
        f"--recordings-dir: cannot write in {LAB_CASES}",
    ),
    (
        ["run", "--set", "carry.max_iterations=-5"],
        "--set carry.max_iterations=-5: must be at least 1",
    ),
    (["run", "--set", "task.time_limit=nan"], "--set task.time_limit=nan: must be a finite"),
    (
        ["run", "--set", "carry.goal_bias=2"],
        "--set carry.goal_bias=2: must be at least 0 and at most 1",
    ),
    (["run", "--set", "plan.goal_bias=2"], "--set plan.goal_bias=2: must be at least 0 and"),
    (["run", "--set", "control.squeeze_force=hard"], "cannot use 'hard' for a float"),
    (
        ["run", "--set", "control.squeeze_force=1e308"],
        "--set control.squeeze_force=1e308: must be at least 0 and at most 200",
    ),
    (["run", "--set", "control.kp=1e9"], "--set control.kp=1e9: must be at least 0 and at most"),
    (["run", "--set", "carry.no_such_option=1"], "--set carry.no_such_option=1: unknown setting"),
    (
        ["run", "--set", "control.squeze_force=1"],
        "unknown setting; did you mean control.squeeze_force? (control has control.kp, "
        "control.kd, control.min_stiffness, control.squeeze_force,",
    ),
    (["run", "--set", "nosuch.x=1"], "(expected stage.field, a stage one of grasp, carry, task,"),
    (["run", "--set", "carry.max_iterations"], "--set carry.max_iterations: expected STAGE"),
    (
        ["bench", "--cases", LAB_CASES, "--sweep", "carry.max_iterations=10,-5"],
        "--sweep carry.max_iterations=10,-5: carry.max_iterations=-5: must be at least 1",
    ),
    (["run", "--stages", "grasp,nosuch"], "--stages grasp,nosuch: unknown stage"),
    (["bench", "--cases", LAB_CASES, "--case", "nosuch"], "--case: no case named nosuch"),
    (["bench", "--cases", "nosuch.toml"], "nosuch.toml: file: cannot be read"),
    (["run", "nosuch"], "nosuch.toml: file: cannot be read"),
]


@pytest.mark.parametrize(("argv", "message"), BAD_INPUT, ids=lambda v: " ".join(v)[:60])
def test_bad_input_exits_with_2_naming_the_option(argv, message, capsys, assets_args):
    argv = [*argv, *assets_args] if argv[0] != "serve" else [*argv, "--offline"]
    assert main(argv) == EXIT_USAGE
    out, err = outputs(capsys)
    assert message in err
    assert out == ""  # refused before any work


def test_output_paths_are_checked_before_any_work(
    tmp_path, a_file, immutable_folder, capsys, assets_args
):
    cases = ["bench", "--cases", LAB_CASES, "--case", "lab-default"]
    refused = [
        ([*cases, "--json", f"{a_file}/x.json"], f"--json {a_file}/x.json: {a_file} is not a"),
        (["run", "--json", f"{a_file}/x.json"], f"--json {a_file}/x.json: {a_file} is not a"),
        (["run", "--json", str(tmp_path)], f"--json {tmp_path}: is a folder"),
        (["run", "--json", f"{immutable_folder}/x.json"], f"cannot write in {immutable_folder}"),
        (["run", "--recordings-dir", f"{a_file}/rec"], f"cannot write in {a_file}/rec"),
        (["run", "--recordings-dir", str(immutable_folder)], f"cannot write in {immutable_folder}"),
    ]
    for argv, message in refused:
        assert main([*argv, *assets_args]) == EXIT_USAGE, argv
        out, err = outputs(capsys)
        assert message in err, (argv, err)
        assert out == "", argv
    assert list(immutable_folder.iterdir()) == []


def test_recordings_of_a_folder_that_is_not_there(tmp_path, a_file, capsys):
    assert main(["recordings", "--dir", str(tmp_path / "nowhere")]) == EXIT_USAGE
    assert f"--dir {tmp_path / 'nowhere'}: no such folder" in outputs(capsys)[1]
    assert main(["recordings", "--dir", str(a_file)]) == EXIT_USAGE
    assert "is not a folder" in outputs(capsys)[1]
    assert main(["recordings", "--dir", str(tmp_path)]) == 0
    assert outputs(capsys) == ("no recordings\n", "")


def test_cases_random_names_a_negative_seed(tmp_path, capsys):
    out = tmp_path / "cases.toml"
    argv = ["cases", "random", "--count", "2", "--seed", "-1", "--out", str(out)]
    assert main(argv) == EXIT_USAGE
    assert "--seed must be at least 0" in outputs(capsys)[1] and not out.exists()


def test_no_command_prints_the_help_and_exits_with_2(capsys):
    assert main([]) == EXIT_USAGE
    assert "workbench run" in outputs(capsys)[1]


# ---------------------------------------------------------------------------- model files


def damaged_copy(source: Path, into: Path, damage: str) -> Path:
    """The model files copied into `into`, with one damaged: a byte of a mesh flipped, a
    joint limit edited in the URDF (still valid XML)."""
    for entry in wa.load_manifest():
        (into / entry.path).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source / entry.path, into / entry.path)
    if damage == "mesh":
        mesh = into / "nextagea_description" / "urdf" / "meshes" / "RARM_JOINT2_Link_mesh.dae"
        data = bytearray(mesh.read_bytes())
        data[100] ^= 0x01
        mesh.write_bytes(bytes(data))
    else:
        urdf = into / "nextagea_description" / "urdf" / "NextageaOpen.urdf"
        urdf.write_text(urdf.read_text().replace('upper="1.22173"', 'upper="1.5"', 1))
    return into


@pytest.mark.parametrize(
    ("damage", "named"),
    [
        ("mesh", "nextagea_description/urdf/meshes/RARM_JOINT2_Link_mesh.dae"),
        ("limit", "nextagea_description/urdf/NextageaOpen.urdf"),
    ],
)
def test_damaged_model_files_are_refused_at_start(damage, named, tmp_path, capsys, assets_dir):
    copy = damaged_copy(assets_dir, tmp_path / "models", damage)
    model_args = ["--assets", str(copy), "--offline"]
    for argv in (
        ["run", "--stages", "grasp", "--no-record"],
        ["bench", "--cases", LAB_CASES, "--case", "lab-default"],
        ["serve"],
    ):
        assert main([*argv, *model_args]) == EXIT_USAGE, argv
        out, err = outputs(capsys)
        assert f"{named} differs" in err and "workbench assets fetch" in err, argv
        assert out == "", argv
    assert main(["assets", "check", "--assets", str(copy)]) == EXIT_FAILED
    out, err = outputs(capsys)
    assert f"corrupt {named}" in out and "check failed" in err


def test_fetch_into_a_file_is_refused(a_file, capsys):
    assert main(["assets", "fetch", "--dest", str(a_file)]) == EXIT_USAGE
    assert "is not a folder; not replacing it" in outputs(capsys)[1]
    assert a_file.read_text() == "not a folder"


def test_the_installed_command_exits_with_2_and_no_traceback(tmp_path, assets_dir):
    """The console script itself, in its own process: exit codes and streams as a shell sees
    them."""
    copy = damaged_copy(assets_dir, tmp_path / "models", "mesh")
    for argv, message in (
        (["bench", "--cases", LAB_CASES, "--seeds", "0"], "argument --seeds"),
        (["run", "--assets", str(copy), "--no-record"], "RARM_JOINT2_Link_mesh.dae differs"),
    ):
        done = subprocess.run([workbench_command(), *argv], capture_output=True, text=True)
        assert done.returncode == EXIT_USAGE, done.stderr
        assert message in done.stderr and done.stdout == ""
        assert "Traceback" not in done.stderr


def workbench_command() -> str:
    command = Path(sys.executable).with_name("workbench")
    assert command.is_file(), f"{command}: the project is not installed in this environment"
    return str(command)


# ---------------------------------------------------------------------------- interrupted


SEARCH_UNTIL_STOPPED = ["carry.lift=0", "carry.max_iterations=1000000", "task.time_limit=120"]
"""lift 0 cannot clear the wall: the planner searches until its (raised) limits."""


@pytest.mark.parametrize(
    ("stages", "settings", "signal_after", "interrupted", "signum"),
    [
        ("plan", SEARCH_UNTIL_STOPPED, "grasp ", "plan", signal.SIGINT),
        ("plan", SEARCH_UNTIL_STOPPED, "grasp ", "plan", signal.SIGHUP),
        # Long holds: the simulation is still running when the signal comes.
        ("control", ["trajectory.settle=30"], "trajectory ", "control", signal.SIGTERM),
    ],
    ids=["plan-SIGINT", "plan-SIGHUP", "control-SIGTERM"],
)
def test_an_interrupted_run_keeps_its_recording_under_an_incomplete_name(
    stages, settings, signal_after, interrupted, signum, tmp_path, assets_dir
):
    recordings = tmp_path / "recordings"
    argv = [workbench_command(), "run", "--stages", stages, "--assets", str(assets_dir)]
    argv += ["--recordings-dir", str(recordings), "--json", str(tmp_path / "report.json")]
    for setting in settings:
        argv += ["--set", setting]
    run = subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    printed = []
    for line in run.stdout:  # wait for the stage before the one to interrupt to finish
        printed.append(line)
        if line.startswith(signal_after):
            run.send_signal(signum)
            break
    out, err = run.communicate(timeout=120)
    assert run.returncode == 128 + signum, "".join(printed) + out + err
    assert "Traceback" not in err
    (kept,) = recordings.glob("*.rrd")
    assert kept.name.endswith(".incomplete.rrd")
    assert f"interrupted during {interrupted}: the recording so far is kept as {kept}" in err
    assert f"(incomplete); no report written ({signal.Signals(signum).name})" in err
    assert not (tmp_path / "report.json").exists()
    assert kept.with_suffix(".json").is_file()  # and its sidecar
    assert [p.name for p in recordings.iterdir() if p.name.endswith(".part")] == []
    (info,) = list_recordings(recordings)
    assert info.incomplete and info.verdict == f"incomplete ({interrupted}: cancelled)"
    listed = subprocess.run(
        [workbench_command(), "recordings", "--dir", str(recordings)],
        capture_output=True,
        text=True,
    )
    assert listed.returncode == 0 and f"incomplete ({interrupted}: cancelled)" in listed.stdout


# ---------------------------------------------------------------------------- bench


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
    printed, errors = outputs(capsys)
    assert "summary" in printed and errors == ""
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


def test_bench_ray_without_ray_says_how_to_install_it(monkeypatch, capsys, assets_args):
    monkeypatch.setitem(sys.modules, "ray", None)  # what importing a missing package finds
    assert main(["bench", "--cases", LAB_CASES, "--ray", *assets_args]) == EXIT_USAGE
    out, err = outputs(capsys)
    assert "--ray needs Ray, which is not installed" in err and "[cluster]" in err
    assert out == ""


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
            "carry.max_iterations=1,500",
            "--set",
            "carry.bidirectional=false",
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


def test_the_old_plan_keys_still_work_saying_their_new_names_once(tmp_path, capsys, assets_args):
    """`plan.*` (the carry's options, and the task plan's time limit) until the next
    release: each is said once on stderr and the run, its report and its sweep name the
    new key only."""
    cases = tmp_path / "cases.toml"
    cases.write_text(
        'scenario = "default"\n[[case]]\nname = "lab"\n'
        "start = { xyz = [0.33, -0.3, 0.93] }\ngoal = { xyz = [0.4, 0.11, 0.93] }\n"
    )
    out = tmp_path / "sweep.json"
    argv = ["bench", "--cases", str(cases), "--stages", "plan", "--json", str(out)]
    argv += ["--set", "plan.time_limit=60", "--sweep", "plan.max_iterations=1,500"]
    assert main([*argv, *assets_args]) == 0
    _, err = outputs(capsys)
    renamed = "{} is now {}; the plan.* keys are accepted until the next release"
    for old, new in (("time_limit", "task.time_limit"), ("max_iterations", "carry.max_iterations")):
        assert err.count(renamed.format(f"plan.{old}", new)) == 1, err
    data = json.loads(out.read_text())
    assert data["sweep"]["setting"] == "carry.max_iterations"
    capped, free = (run["cases"][0] for run in data["runs"])
    assert capped["settings"] == {"task.time_limit": "60", "carry.max_iterations": "1"}
    assert capped["plan"]["reason"] == "max_iterations" and free["plan"]["verified"]


HEAVY = ("numpy", "pinocchio", "pybullet", "coal", "rerun")
"""What `workbench --help` and `workbench recordings` must not wait for."""


@pytest.mark.parametrize(
    "code",
    [
        "import workbench.cli",
        "from workbench.cli import main; main(['recordings', '--dir', {folder!r}])",
    ],
)
def test_the_help_and_the_listing_load_none_of_the_stages(code, tmp_path):
    """The stages, rerun and numpy are imported by the commands that use them."""
    check = f"import sys; {code.format(folder=str(tmp_path))}; print(sorted(m for m in "
    check += f"{HEAVY!r} if m in sys.modules))"
    done = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "[]"


def test_a_bad_scenario_is_called_a_scenario_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 3\n")
    assert main(["run", str(bad), "--no-record"]) == EXIT_USAGE
    assert outputs(capsys)[1].startswith(f"scenario error: {bad}: ")


def test_json_to_stdout_keeps_stdout_for_the_json(capsys, assets_args):
    assert main(["run", "--stages", "grasp", "--no-record", "--json", "-", *assets_args]) == 0
    out, err = outputs(capsys)
    report = json.loads(out)  # stdout is the report only; what people read went to stderr
    assert report["stages"]["grasp"]["start"]["verified"] and "verified" in err


def _file_size_limit(limit: int):
    """A child's preexec: files larger than `limit` bytes cannot be written (EFBIG), the
    unprivileged stand-in for a full disk."""

    def limit_files():
        import resource

        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return limit_files


def test_a_recording_cut_short_is_marked_and_the_exit_is_not_0(
    tmp_path, capsys, monkeypatch, assets_args
):
    """rerun's file writer stopping (a full disk) shows as its flush failing, what rerun
    0.47 does then. (A real one, a file size limit on a child, is not used here: after its
    file writer fails, rerun sometimes blocks for good in set_sinks, disconnect or the
    stream's drop.)"""
    import rerun as rr

    def writer_stopped(self, *args, **kwargs):
        raise RuntimeError("File-writer thread shut down prematurely")

    monkeypatch.setattr(rr.RecordingStream, "flush", writer_stopped)
    folder = tmp_path / "recordings"
    argv = ["run", "--stages", "grasp", "--recordings-dir", str(folder)]
    assert main([*argv, "--json", str(tmp_path / "run.json"), *assets_args]) == EXIT_FAILED
    out, err = outputs(capsys)
    assert "recording failed" in err and "cut short (File-writer thread shut down" in err
    assert "recording written" not in out and "run ok" not in out
    assert "run failed: the stages worked, their recording did not" in out
    (recording,) = list_recordings(folder)
    assert recording.incomplete and "recording failed" in recording.verdict
    assert not list(folder.glob("*.part"))
    report = json.loads((tmp_path / "run.json").read_text())
    assert report["recording"]["path"] == str(recording.path)
    assert "cut short" in report["recording"]["failure"]


def test_a_report_that_cannot_be_written_leaves_nothing_and_says_why(tmp_path, assets_dir):
    report = tmp_path / "run.json"
    command = [sys.executable, "-m", "workbench.cli", "run", "--stages", "grasp", "--no-record"]
    command += ["--json", str(report), "--assets", str(assets_dir), "--offline"]
    done = subprocess.run(
        command, preexec_fn=_file_size_limit(100), capture_output=True, text=True, timeout=120
    )
    assert done.returncode == EXIT_FAILED
    assert f"{report}: cannot be written (File too large)" in done.stderr
    assert list(tmp_path.iterdir()) == []


def children(pid: int) -> set[int]:
    """The processes `pid` started (every thread's), from /proc."""
    found = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        found |= {int(child) for child in (task / "children").read_text().split()}
    return found


def alive(pid: int, within: float = 10.0) -> bool:
    """Whether process `pid` is still alive after `within` s (`still_alive`)."""
    return pid in still_alive({pid}, within)


def still_alive(pids: set[int], within: float) -> set[int]:
    """Those of `pids` still alive after `within` s, all waited for at once by their pidfds,
    which become readable when they exit (a child of an exited parent, such as
    multiprocessing's resource tracker, exits when it reads its parent's end of a pipe)."""
    descriptors = {}
    for pid in pids:
        with contextlib.suppress(ProcessLookupError):
            descriptors[os.pidfd_open(pid)] = pid
    deadline = time.monotonic() + within
    try:
        waiting = set(descriptors)
        while waiting and (left := deadline - time.monotonic()) > 0:
            readable, _, _ = select.select(list(waiting), [], [], left)
            waiting -= set(readable)
        return {descriptors[descriptor] for descriptor in waiting}
    finally:
        for descriptor in descriptors:
            os.close(descriptor)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_serve_stops_its_worker_and_exits_on_a_signal(signum, tmp_path, assets_dir):
    from tests.test_record import free_port

    argv = [workbench_command(), "serve", "--port", str(free_port()), "--assets", str(assets_dir)]
    argv += ["--recordings-dir", str(tmp_path / "recordings")]
    server = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path
    )
    for line in server.stdout:  # the page can be opened: its worker is started
        if line.startswith("Nextage workbench at"):
            break
    started = children(server.pid)
    assert started, "serve started no worker process"
    server.send_signal(signum)
    out, err = server.communicate(timeout=30)
    assert server.returncode == 128 + signum, out + err
    assert f"stopped ({signal.Signals(signum).name})" in err and "Traceback" not in err
    assert not [pid for pid in started if alive(pid)]


@pytest.mark.parametrize("where", ["main thread", "another thread"])
def test_a_stop_signal_wakes_the_server_wherever_it_lands(where):
    """`serve`'s main thread sleeps in the stop event's wait: a signal that lands in
    another thread did not wake it (a SIGTERM'd serve hung for good), and a handler that
    set the event in the main thread could meet the event's lock held there. The event is
    set by a thread that the signal wakes, wherever it lands, and the signal is noted."""
    from tests.page_support import WAIT
    from workbench.cli.signals import signals_set_event

    setters: list[threading.Thread] = []

    class Noted(threading.Event):
        def set(self):
            setters.append(threading.current_thread())
            super().set()

    stop, stopped_by = Noted(), []
    before = signal.getsignal(signal.SIGTERM)
    other_ends = threading.Event()
    other = threading.Thread(target=other_ends.wait)
    other.start()
    with signals_set_event(stop, stopped_by):
        target = threading.main_thread() if where == "main thread" else other
        signal.pthread_kill(target.ident, signal.SIGTERM)
        assert stop.wait(WAIT), "the signal set nothing"
    other_ends.set()
    other.join()
    assert stopped_by == [signal.SIGTERM]
    assert setters and threading.main_thread() not in setters
    assert signal.getsignal(signal.SIGTERM) is before  # the handler before is back


def test_version(capsys):
    from importlib.metadata import version

    assert main(["--version"]) == 0
    assert capsys.readouterr().out == f"workbench {version('nextage-workbench')}\n"


def test_more_jobs_than_cpus_is_warned_about(monkeypatch, capsys, assets_args):
    monkeypatch.setattr("workbench.workers.usable_cpus", lambda: 1)
    argv = ["bench", "--cases", LAB_CASES, "--case", "lab-default", "--jobs", "3"]
    assert main([*argv, *assets_args]) == 0
    err = outputs(capsys)[1]
    assert "--jobs: 3 runs at a time on the 1 CPUs this process may use" in err
