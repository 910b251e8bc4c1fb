"""Finding, checking and fetching the model files (workbench/assets.py), and the first
run on a fresh machine.

The real files come from the verified copy the suite runs on (tests/conftest.py); fetches
go to a local HTTP server laid out as the lab's repository is at the pinned commit (the
licence at its root, everything else under models/), never to the network; the checkout
and cache folders are redirected into tmp_path, never the real ones.
"""

from __future__ import annotations

import functools
import http.server
import re
import shutil
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from workbench import assets as wa
from workbench.cli import main

UNREACHABLE = "http://127.0.0.1:9"  # discard port: nothing listens, a fetch would fail fast
MANIFEST = wa.load_manifest()


@pytest.fixture(scope="session")
def shared(assets_dir) -> Path:
    """The model files the suite runs on (tests/conftest.py), checked: a damaged copy fails
    loudly rather than skipping."""
    check = wa.check_assets(assets_dir)
    if not check.ok:
        pytest.fail(
            f"{assets_dir} is not a verified copy: missing {check.missing}, corrupt {check.corrupt}"
        )
    return assets_dir


@pytest.fixture(autouse=True)
def no_checkout(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Point the checkout candidate into tmp_path: a developer's assets/models must not leak in."""
    checkout = tmp_path / "checkout" / "assets" / "models"
    monkeypatch.setattr(wa, "CHECKOUT_DIR", checkout)
    return checkout


def copy_assets(src: Path, dst: Path) -> Path:
    """Copy just the manifest files (not SOURCE.md and the like) from `src` into `dst`."""
    for entry in MANIFEST:
        (dst / entry.path).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src / entry.path, dst / entry.path)
    return dst


def flip_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[0] ^= 0x01
    path.write_bytes(bytes(data))


def leftovers(dest: Path) -> list[str]:
    """Temporary siblings a fetch into `dest` might leave behind."""
    if not dest.parent.exists():
        return []
    return [p.name for p in dest.parent.iterdir() if p.name.startswith(dest.name + ".")]


class QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: object) -> None:
        pass

    def do_GET(self) -> None:
        self.server.requested.append(self.path)  # type: ignore[attr-defined]
        super().do_GET()


def lay_out_as_the_lab(models: Path, root: Path) -> Path:
    """The lab's repository at the pinned commit, as raw.githubusercontent.com serves it
    under ``<owner>/<repo>``: ``<commit>/LICENSE`` at its root and ``<commit>/models/...``
    for every other manifest file in `models` (files missing there stay missing), nothing
    else."""
    commit = root / wa.COMMIT
    for entry in MANIFEST:
        if (models / entry.path).is_file():
            where = (
                commit / entry.path if entry.path == "LICENSE" else commit / "models" / entry.path
            )
            where.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(models / entry.path, where)
    return root


@pytest.fixture
def lab(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Callable[[Path], list[str]]]:
    """`lab(models)` serves the files of `models` on 127.0.0.1, laid out as the lab's
    repository, and points `wa.REPOSITORY_URL` at it (only the origin changes: the commit
    and the paths are the code's own). Returns the list of paths requested so far."""
    servers: list[http.server.ThreadingHTTPServer] = []

    def start(models: Path) -> list[str]:
        root = lay_out_as_the_lab(models, tmp_path / f"lab-{len(servers)}")
        handler = functools.partial(QuietHandler, directory=str(root))
        server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        server.requested = []  # type: ignore[attr-defined]
        threading.Thread(target=server.serve_forever, args=(0.01,), daemon=True).start()
        servers.append(server)
        monkeypatch.setattr(wa, "REPOSITORY_URL", f"http://127.0.0.1:{server.server_address[1]}")
        return server.requested  # type: ignore[attr-defined]

    yield start
    for server in servers:
        server.shutdown()
        server.server_close()


# -- manifest and paths ---------------------------------------------------------------


def test_manifest_lists_the_models_and_licence() -> None:
    paths = {e.path for e in MANIFEST}
    assert len(paths) == len(MANIFEST) == 30
    assert {"LICENSE", "cubes/cube_small.urdf", "table/table_tallerscaled.urdf"} <= paths


def test_assets_paths_point_at_real_files(shared: Path) -> None:
    a = wa.Assets(shared)
    for path in (a.robot_urdf, a.robot_srdf, a.cube_urdf, a.table_urdf):
        assert path.is_file(), path
    assert (a.package_dir / "nextagea_description").is_dir()
    assert (a.meshes_dir / "BASE_Link_mesh.dae").is_file()


# -- resolution -----------------------------------------------------------------------

LAYERS = ("explicit", "env", "checkout", "cache")


@pytest.mark.parametrize("first", LAYERS)
def test_resolution_order(first: str, shared: Path, tmp_path: Path, no_checkout: Path) -> None:
    # Every layer from `first` down holds the files; the earliest one present must win.
    folders = {
        "explicit": tmp_path / "explicit",
        "env": tmp_path / "env",
        "checkout": no_checkout,
        "cache": tmp_path / "xdg" / "nextage-workbench" / "models",
    }
    for layer in LAYERS[LAYERS.index(first) :]:
        copy_assets(shared, folders[layer])
    env = {"XDG_CACHE_HOME": str(tmp_path / "xdg")}
    if first in ("explicit", "env"):
        env[wa.ENV_VAR] = str(folders["env"])
    explicit = folders["explicit"] if first == "explicit" else None
    assert wa.find_assets(explicit, env=env).root == folders[first]


def test_default_cache_is_under_home(tmp_path: Path) -> None:
    env = {"HOME": str(tmp_path), "XDG_CACHE_HOME": "relative/is/ignored"}
    assert wa.default_cache_dir(env) == tmp_path / ".cache" / "nextage-workbench" / "models"


def test_explicit_missing_is_an_error_not_a_fall_through(
    shared: Path, tmp_path: Path, no_checkout: Path
) -> None:
    copy_assets(shared, no_checkout)
    env = {wa.ENV_VAR: str(copy_assets(shared, tmp_path / "env"))}
    missing = tmp_path / "nowhere"
    with pytest.raises(wa.AssetsNotFound, match="does not exist") as err:
        wa.find_assets(missing, env=env)
    assert str(missing) in str(err.value) and "--assets" in str(err.value)


def test_explicit_incomplete_names_folder_and_file(shared: Path, tmp_path: Path) -> None:
    folder = copy_assets(shared, tmp_path / "partial")
    (folder / "cubes" / "cube_small.urdf").unlink()
    with pytest.raises(wa.AssetsNotFound) as err:
        wa.find_assets(folder, env={})
    assert str(folder) in str(err.value) and "cubes/cube_small.urdf" in str(err.value)


def test_env_folder_missing_is_an_error(shared: Path, tmp_path: Path, no_checkout: Path) -> None:
    copy_assets(shared, no_checkout)
    missing = tmp_path / "env-nowhere"
    with pytest.raises(wa.AssetsNotFound, match=wa.ENV_VAR) as err:
        wa.find_assets(env={wa.ENV_VAR: str(missing)})
    assert str(missing) in str(err.value)


def test_nothing_found_lists_every_way(tmp_path: Path) -> None:
    with pytest.raises(wa.AssetsNotFound) as err:
        wa.find_assets(env={"XDG_CACHE_HOME": str(tmp_path / "xdg")})
    message = str(err.value)
    for way in ("--assets DIR", f"{wa.ENV_VAR}=DIR", "assets/models", "workbench assets fetch"):
        assert way in message
    assert "github.com" in message


# -- check ----------------------------------------------------------------------------


def test_check_reports_missing_and_corrupt(shared: Path, tmp_path: Path) -> None:
    folder = copy_assets(shared, tmp_path / "copy")
    assert wa.check_assets(folder).ok
    (folder / "LICENSE").unlink()
    flip_byte(folder / "table" / "table_top.obj")
    check = wa.check_assets(folder)
    assert not check.ok
    assert check.missing == ("LICENSE",)
    assert check.corrupt == ("table/table_top.obj",)


# -- fetch ----------------------------------------------------------------------------


def test_the_test_server_is_laid_out_as_the_lab_repository(shared: Path, tmp_path: Path) -> None:
    commit = lay_out_as_the_lab(shared, tmp_path / "lab") / wa.COMMIT
    assert sorted(p.name for p in commit.iterdir()) == ["LICENSE", "models"]
    assert not (commit / "models" / "LICENSE").exists()
    served = sorted(
        p.relative_to(commit / "models").as_posix()
        for p in (commit / "models").rglob("*")
        if p.is_file()
    )
    assert served == sorted(e.path for e in MANIFEST if e.path != "LICENSE")
    assert len(served) == 29


def test_fetch_asks_for_each_file_where_the_lab_keeps_it(shared: Path, tmp_path: Path, lab) -> None:
    requested = lab(shared)
    wa.fetch_assets(tmp_path / "models")
    assert f"/{wa.COMMIT}/LICENSE" in requested
    assert f"/{wa.COMMIT}/models/cubes/cube_small.urdf" in requested
    assert len(requested) == len(MANIFEST)  # every file once, and no 404 on the way


def test_fetch_downloads_and_verifies(shared: Path, tmp_path: Path, lab) -> None:
    lab(shared)
    dest = tmp_path / "cache" / "models"
    progress: list[tuple[int, int, str]] = []
    got = wa.fetch_assets(dest, on_progress=lambda *a: progress.append(a))
    assert got.root == dest and wa.check_assets(dest).ok
    assert [p[0] for p in progress] == list(range(1, len(MANIFEST) + 1))
    assert {p[1] for p in progress} == {len(MANIFEST)}
    assert [p[2] for p in progress] == [e.path for e in MANIFEST]
    assert not (dest / "SOURCE.md").exists()  # only what the manifest lists
    assert leftovers(dest) == []


def test_fetch_refuses_a_corrupt_file_and_leaves_nothing(shared: Path, tmp_path: Path, lab) -> None:
    served = copy_assets(shared, tmp_path / "served")
    flip_byte(served / "cubes" / "cube_small.urdf")
    expected = next(e.sha256 for e in MANIFEST if e.path == "cubes/cube_small.urdf")
    dest = tmp_path / "cache" / "models"
    lab(served)
    with pytest.raises(wa.FetchError, match="cubes/cube_small.urdf") as err:
        wa.fetch_assets(dest)
    assert expected in str(err.value) and "got " in str(err.value)
    assert not dest.exists()
    assert leftovers(dest) == []


def test_fetch_missing_file_is_a_clear_error(shared: Path, tmp_path: Path, lab) -> None:
    served = copy_assets(shared, tmp_path / "served")
    (served / "table" / "table.mtl").unlink()
    dest = tmp_path / "cache" / "models"
    lab(served)
    with pytest.raises(wa.FetchError, match="table/table.mtl") as err:
        wa.fetch_assets(dest)
    assert "404" in str(err.value)
    assert not dest.exists()
    assert leftovers(dest) == []


def test_fetch_leaves_a_complete_folder_alone(shared: Path, tmp_path: Path) -> None:
    dest = copy_assets(shared, tmp_path / "models")
    before = (dest / "LICENSE").stat()
    assert wa.fetch_assets(dest, base_url=UNREACHABLE).root == dest  # no download tried
    assert (dest / "LICENSE").stat().st_ino == before.st_ino


def test_fetch_replaces_an_incomplete_folder(shared: Path, tmp_path: Path, lab) -> None:
    dest = copy_assets(shared, tmp_path / "models")
    (dest / "LICENSE").unlink()
    flip_byte(dest / "cubes" / "obstacle.urdf")
    lab(shared)
    wa.fetch_assets(dest)
    assert wa.check_assets(dest).ok
    assert leftovers(dest) == []


def test_failed_fetch_leaves_an_existing_folder_untouched(shared: Path, tmp_path: Path) -> None:
    dest = copy_assets(shared, tmp_path / "models")
    (dest / "LICENSE").unlink()
    with pytest.raises(wa.FetchError):
        wa.fetch_assets(dest, base_url=UNREACHABLE)
    assert wa.check_assets(dest).missing == ("LICENSE",)
    assert leftovers(dest) == []


def test_fetch_will_not_replace_a_folder_with_other_files(tmp_path: Path) -> None:
    dest = tmp_path / "mine"
    dest.mkdir()
    (dest / "notes.txt").write_text("keep me")
    with pytest.raises(wa.FetchError, match="not model files"):
        wa.fetch_assets(dest, base_url=UNREACHABLE)
    assert (dest / "notes.txt").read_text() == "keep me"


# -- ensure ---------------------------------------------------------------------------


def test_ensure_fetches_into_the_cache_on_first_run(shared: Path, tmp_path: Path, lab) -> None:
    lab(shared)
    env = {"XDG_CACHE_HOME": str(tmp_path / "xdg")}
    got = wa.ensure_assets(env=env)
    assert got.root == wa.default_cache_dir(env) and wa.check_assets(got.root).ok
    assert wa.find_assets(env=env) == got  # the next run finds it without fetching


def test_ensure_offline_does_not_fetch(tmp_path: Path) -> None:
    env = {"XDG_CACHE_HOME": str(tmp_path / "xdg")}
    with pytest.raises(wa.AssetsNotFound, match="workbench assets fetch"):
        wa.ensure_assets(offline=True, env=env, base_url=UNREACHABLE)
    assert not (tmp_path / "xdg").exists()


def test_ensure_reports_the_fetch_error(tmp_path: Path) -> None:
    env = {"XDG_CACHE_HOME": str(tmp_path / "xdg")}
    with pytest.raises(wa.AssetsNotFound) as err:
        wa.ensure_assets(env=env, base_url=UNREACHABLE)
    message = str(err.value)
    assert "--assets DIR" in message and "failed" in message and "LICENSE" in message
    assert not wa.default_cache_dir(env).exists()


def test_ensure_never_fetches_over_an_asked_for_folder(tmp_path: Path) -> None:
    env = {"XDG_CACHE_HOME": str(tmp_path / "xdg")}
    missing = tmp_path / "nowhere"
    with pytest.raises(wa.AssetsNotFound, match="does not exist"):
        wa.ensure_assets(missing, env=env, base_url=UNREACHABLE)
    assert not missing.exists() and not (tmp_path / "xdg").exists()


def test_ensure_refuses_a_changed_mesh_naming_it(shared: Path, tmp_path: Path) -> None:
    folder = copy_assets(shared, tmp_path / "copy")
    flip_byte(folder / "nextagea_description" / "urdf" / "meshes" / "LARM_JOINT3_Link_mesh.dae")
    with pytest.raises(wa.AssetsCorrupt) as err:
        wa.ensure_assets(folder, env={})
    message = str(err.value)
    assert "nextagea_description/urdf/meshes/LARM_JOINT3_Link_mesh.dae differs" in message
    assert str(folder) in message and "workbench assets fetch" in message


def test_ensure_refuses_an_edited_joint_limit(shared: Path, tmp_path: Path) -> None:
    folder = copy_assets(shared, tmp_path / "copy")
    urdf = folder / "nextagea_description" / "urdf" / "NextageaOpen.urdf"
    text = urdf.read_text()
    first_limit = re.search(r'<limit[^>]*upper="([-0-9.e]+)"', text)
    edited = text[: first_limit.start(1)] + "3.0" + text[first_limit.end(1) :]
    assert edited != text
    urdf.write_text(edited)  # still a valid URDF, one joint allowed further
    with pytest.raises(wa.AssetsCorrupt, match="NextageaOpen.urdf differs"):
        wa.ensure_assets(env={wa.ENV_VAR: str(folder)})


def test_a_malformed_urdf_names_the_file_and_points_at_the_check(
    shared: Path, tmp_path: Path, default_scenario
) -> None:
    from workbench.scene import Scene

    folder = copy_assets(shared, tmp_path / "copy")
    srdf = folder / "nextagea_description" / "urdf" / "NextageAOpen.srdf"
    srdf.write_text(srdf.read_text()[:200])  # cut short: not XML any more
    with pytest.raises(wa.ModelFileError) as err:
        Scene(default_scenario, folder)
    assert str(srdf) in str(err.value) and "`workbench assets check`" in str(err.value)


# -- the command line on a fresh machine -----------------------------------------------


def test_workbench_assets_fetch_from_the_lab_repository(
    shared: Path, tmp_path: Path, lab, capsys
) -> None:
    requested = lab(shared)
    dest = tmp_path / "models"
    assert main(["assets", "fetch", "--dest", str(dest)]) == 0
    captured = capsys.readouterr()
    assert f"model files verified in {dest}" in captured.out and captured.err == ""
    assert wa.check_assets(dest).ok and len(requested) == len(MANIFEST)
    assert main(["assets", "check", "--assets", str(dest)]) == 0
    assert "all files verify" in capsys.readouterr().out


def test_first_run_in_a_fresh_home_fetches_verifies_and_runs(
    shared: Path, tmp_path: Path, lab, capsys, monkeypatch: pytest.MonkeyPatch
) -> None:
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.delenv(wa.ENV_VAR, raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    requested = lab(shared)
    recordings = tmp_path / "recordings"
    run = ["run", "--stages", "grasp", "--recordings-dir", str(recordings)]
    assert main(run) == 0
    captured = capsys.readouterr()
    cache = home / ".cache" / "nextage-workbench" / "models"
    assert "fetching them into the user cache" in captured.err
    assert f"model files fetched and verified in {cache}" in captured.err
    assert captured.out.count("verified") >= 2 and "run ok" in captured.out
    assert wa.check_assets(cache).ok and len(requested) == len(MANIFEST)
    # The next run finds them there and fetches nothing.
    assert main(run) == 0
    assert "fetch" not in capsys.readouterr().err and len(requested) == len(MANIFEST)


def test_workbench_assets_fetch_without_the_network_exits_with_1(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    monkeypatch.setattr(wa, "REPOSITORY_URL", UNREACHABLE)
    dest = tmp_path / "models"
    assert main(["assets", "fetch", "--dest", str(dest)]) == 1
    captured = capsys.readouterr()
    assert f"fetch failed: LICENSE: could not download {UNREACHABLE}/{wa.COMMIT}/LICENSE" in (
        captured.err
    )
    assert captured.out == "" and not dest.exists() and leftovers(dest) == []
