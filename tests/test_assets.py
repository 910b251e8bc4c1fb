"""Finding, checking and fetching the model files (workbench/assets.py).

The real files come from the verified shared copy (WORKBENCH_ASSETS, else
/work/shared/assets); fetches go to a local HTTP server, never to the network, and the
checkout and cache folders are redirected into tmp_path, never the real ones.
"""

from __future__ import annotations

import functools
import http.server
import shutil
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from workbench import assets as wa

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


@pytest.fixture
def serve() -> Iterator[Callable[[Path], str]]:
    """`serve(folder)` serves `folder` on 127.0.0.1 and returns its base URL."""
    servers: list[http.server.ThreadingHTTPServer] = []

    def start(folder: Path) -> str:
        handler = functools.partial(QuietHandler, directory=str(folder))
        server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        threading.Thread(target=server.serve_forever, args=(0.01,), daemon=True).start()
        servers.append(server)
        return f"http://127.0.0.1:{server.server_address[1]}"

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


def test_fetch_downloads_and_verifies(
    shared: Path, tmp_path: Path, serve: Callable[[Path], str]
) -> None:
    url = serve(shared)
    dest = tmp_path / "cache" / "models"
    progress: list[tuple[int, int, str]] = []
    got = wa.fetch_assets(dest, base_url=url, on_progress=lambda *a: progress.append(a))
    assert got.root == dest and wa.check_assets(dest).ok
    assert [p[0] for p in progress] == list(range(1, len(MANIFEST) + 1))
    assert {p[1] for p in progress} == {len(MANIFEST)}
    assert [p[2] for p in progress] == [e.path for e in MANIFEST]
    assert not (dest / "SOURCE.md").exists()  # only what the manifest lists
    assert leftovers(dest) == []


def test_fetch_refuses_a_corrupt_file_and_leaves_nothing(
    shared: Path, tmp_path: Path, serve: Callable[[Path], str]
) -> None:
    served = copy_assets(shared, tmp_path / "served")
    flip_byte(served / "cubes" / "cube_small.urdf")
    expected = next(e.sha256 for e in MANIFEST if e.path == "cubes/cube_small.urdf")
    dest = tmp_path / "cache" / "models"
    with pytest.raises(wa.FetchError, match="cubes/cube_small.urdf") as err:
        wa.fetch_assets(dest, base_url=serve(served))
    assert expected in str(err.value) and "got " in str(err.value)
    assert not dest.exists()
    assert leftovers(dest) == []


def test_fetch_missing_file_is_a_clear_error(
    shared: Path, tmp_path: Path, serve: Callable[[Path], str]
) -> None:
    served = copy_assets(shared, tmp_path / "served")
    (served / "table" / "table.mtl").unlink()
    dest = tmp_path / "cache" / "models"
    with pytest.raises(wa.FetchError, match="table/table.mtl") as err:
        wa.fetch_assets(dest, base_url=serve(served))
    assert "404" in str(err.value)
    assert not dest.exists()
    assert leftovers(dest) == []


def test_fetch_leaves_a_complete_folder_alone(shared: Path, tmp_path: Path) -> None:
    dest = copy_assets(shared, tmp_path / "models")
    before = (dest / "LICENSE").stat()
    assert wa.fetch_assets(dest, base_url=UNREACHABLE).root == dest  # no download tried
    assert (dest / "LICENSE").stat().st_ino == before.st_ino


def test_fetch_replaces_an_incomplete_folder(
    shared: Path, tmp_path: Path, serve: Callable[[Path], str]
) -> None:
    dest = copy_assets(shared, tmp_path / "models")
    (dest / "LICENSE").unlink()
    flip_byte(dest / "cubes" / "obstacle.urdf")
    wa.fetch_assets(dest, base_url=serve(shared))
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


def test_ensure_fetches_into_the_cache_on_first_run(
    shared: Path, tmp_path: Path, serve: Callable[[Path], str]
) -> None:
    env = {"XDG_CACHE_HOME": str(tmp_path / "xdg")}
    got = wa.ensure_assets(env=env, base_url=serve(shared))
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
