"""The robot and scene model files: where they are, whether they are intact, how to get them.

The models (the Nextage URDF/SRDF and meshes, the cube, the obstacle and the table) are
third-party data from the Edinburgh Advanced Robotics lab (BSD-3, see their LICENSE). They
are not committed to the project; `workbench/models.sha256` lists every file with its
sha256, and this module finds a folder that holds them, checks it, or fetches a verified
copy from the lab's public repository at a pinned commit.

A folder is looked for, in this order:

1. the folder given explicitly (the CLI's ``--assets DIR``);
2. the folder named by the environment variable ``WORKBENCH_ASSETS``;
3. ``assets/models/`` in the checkout;
4. the user cache, ``$XDG_CACHE_HOME/nextage-workbench/models`` (``~/.cache/...``).

A folder counts when every manifest file is in it. A folder that was asked for (1 or 2)
but does not hold the files is an error naming it, never a silent fall-through to the next
candidate. `ensure_assets`, which every command that needs the models calls at its start,
then hashes every file (3 ms for the 30 files): a changed mesh or an edited joint limit is
refused, naming the file, before anything runs on it.

In the lab's repository the files sit under ``models/``, except the licence, which is at
the repository's root; `fetch_assets` asks for each where it is.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import secrets
import shutil
import tempfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path, PurePosixPath

from workbench.files import IN_CHECKOUT, PROJECT_DIR

REPOSITORY_URL = "https://raw.githubusercontent.com/ediadvancedrobotics/lab"
"""The lab's public repository, as raw files: ``<REPOSITORY_URL>/<commit>/<path>``."""
COMMIT = "2f347a8a0d5441749995040cf00de783e6f77a11"
"""The pinned commit of the lab's repository that the manifest's hashes are of."""
MODELS_FOLDER = "models"
"""The repository's folder that holds the model files (our asset root)."""
ROOT_FILES = frozenset({"LICENSE"})
"""Manifest files that sit at the repository's root rather than in `MODELS_FOLDER`."""
ENV_VAR = "WORKBENCH_ASSETS"
"""Environment variable naming the asset folder."""
CHECKOUT_DIR = PROJECT_DIR / "assets" / "models"
"""The asset folder inside a source checkout (git-ignored; an installed package has none:
the user cache stands in)."""
TIMEOUT_S = 30.0
"""Timeout of each network operation (connect, each read) while fetching."""

ProgressCallback = Callable[[int, int, str], None]
"""``on_progress(done, total, relative_path)``: called after each file is fetched and verified."""


class AssetsNotFound(RuntimeError):
    """No usable asset folder: the message says which folder failed and every way to fix it."""


class AssetsCorrupt(AssetsNotFound):
    """The asset folder found holds files that differ from the manifest (or lacks some)."""


class ModelFileError(AssetsNotFound):
    """A model file could not be loaded (a malformed URDF, SRDF or mesh)."""

    def __init__(self, path: str | Path, error: BaseException):
        super().__init__(
            f"{path} could not be loaded ({type(error).__name__}: {error}). Compare the model "
            "files with the manifest with `workbench assets check`; `workbench assets fetch` "
            "downloads a verified copy."
        )


class FetchError(RuntimeError):
    """A fetch failed (network, HTTP error, wrong hash); nothing was left half-written."""


class FetchRefused(FetchError):
    """The destination cannot take a fetch (a file, or a folder holding other files)."""


@dataclass(frozen=True)
class ManifestEntry:
    """One line of `models.sha256`: a file's path relative to the asset root, and its hash."""

    path: str
    sha256: str


@dataclass(frozen=True)
class Assets:
    """An asset folder that holds every manifest file, and where each model is inside it."""

    root: Path

    @property
    def package_dir(self) -> Path:
        """The folder holding `nextagea_description/`: resolves the URDF's `package://` URIs."""
        return self.root

    @property
    def robot_urdf(self) -> Path:
        return self.root / "nextagea_description" / "urdf" / "NextageaOpen.urdf"

    @property
    def robot_srdf(self) -> Path:
        return self.root / "nextagea_description" / "urdf" / "NextageAOpen.srdf"

    @property
    def meshes_dir(self) -> Path:
        return self.root / "nextagea_description" / "urdf" / "meshes"

    @property
    def cube_urdf(self) -> Path:
        return self.root / "cubes" / "cube_small.urdf"

    @property
    def table_urdf(self) -> Path:
        return self.root / "table" / "table_tallerscaled.urdf"


@dataclass(frozen=True)
class AssetCheck:
    """Result of hashing an asset folder against the manifest."""

    root: Path
    missing: tuple[str, ...]
    corrupt: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not self.missing and not self.corrupt


def load_manifest() -> tuple[ManifestEntry, ...]:
    """Read `workbench/models.sha256` (``sha256sum`` format, paths like ``./cubes/x.urdf``)."""
    text = resources.files("workbench").joinpath("models.sha256").read_text(encoding="utf-8")
    entries = []
    for line in text.splitlines():
        if not line.strip():
            continue
        digest, name = line.split(maxsplit=1)
        rel = PurePosixPath(name.lstrip("*"))  # "*" marks binary mode in sha256sum output
        # The manifest decides where fetch writes: refuse anything that could leave the root.
        if len(digest) != 64 or rel.is_absolute() or ".." in rel.parts:
            raise ValueError(f"models.sha256: bad line {line!r}")
        entries.append(ManifestEntry(path=rel.as_posix(), sha256=digest.lower()))
    return tuple(entries)


def default_cache_dir(env: Mapping[str, str] | None = None) -> Path:
    """The user cache folder, where `ensure_assets` and `fetch_assets` put fetched models."""
    env = os.environ if env is None else env
    xdg = env.get("XDG_CACHE_HOME", "")
    # The XDG spec says a relative XDG_CACHE_HOME is invalid and must be ignored.
    base = Path(xdg) if os.path.isabs(xdg) else Path(env.get("HOME") or Path.home()) / ".cache"
    return base / "nextage-workbench" / "models"


def find_assets(explicit: str | Path | None = None, env: Mapping[str, str] | None = None) -> Assets:
    """Return the first asset folder in resolution order (see the module docstring).

    `env` defaults to `os.environ`. Raises `AssetsNotFound` when the explicit folder or the
    `WORKBENCH_ASSETS` folder is given but incomplete, or when no candidate holds the files.
    """
    env = os.environ if env is None else env
    manifest = load_manifest()
    asked = [(explicit, "given with --assets"), (env.get(ENV_VAR) or None, f"named by {ENV_VAR}")]
    for folder, how in asked:
        if folder is not None:
            root = _absolute(folder)
            problem = _problem(root, manifest)
            if problem:
                raise AssetsNotFound(f"The asset folder {root} {how} {problem}. " + _how_to(env))
            return Assets(root)
    looked = [CHECKOUT_DIR] if IN_CHECKOUT else []
    looked.append(default_cache_dir(env))
    for root in looked:
        if not _problem(root, manifest):
            return Assets(_absolute(root))
    raise AssetsNotFound(
        f"No asset folder found (looked in {' and '.join(map(str, looked))}). " + _how_to(env)
    )


def ensure_assets(
    explicit: str | Path | None = None,
    *,
    offline: bool = False,
    on_progress: ProgressCallback | None = None,
    env: Mapping[str, str] | None = None,
    base_url: str | None = None,
) -> Assets:
    """Find the assets and verify every file; when none are found and not `offline`, fetch
    them into the user cache.

    This is what makes a first run on a fresh machine just work, and what every command
    that needs the models calls first. A folder that was asked for (`explicit` or
    `WORKBENCH_ASSETS`) is never replaced by a fetch: its problem is raised. Raises
    `AssetsNotFound` (carrying the fetch error when a fetch was tried and failed), or
    `AssetsCorrupt` naming the files that differ from the manifest.
    """
    env = os.environ if env is None else env
    try:
        found = find_assets(explicit, env)
    except AssetsNotFound as err:
        if offline or explicit is not None or env.get(ENV_VAR):
            raise
        cache = default_cache_dir(env)
        try:
            return fetch_assets(cache, base_url=base_url, on_progress=on_progress)
        except (FetchError, OSError) as fetch_error:
            raise AssetsNotFound(
                f"{err}\nFetching them into {cache} failed: {fetch_error}"
            ) from fetch_error
    check = check_assets(found.root)
    if not check.ok:
        raise AssetsCorrupt(f"{_check_problem(check)}. {_how_to(env)}")
    return found


def check_assets(root: str | Path) -> AssetCheck:
    """Hash every manifest file under `root`: which are missing, which differ from the manifest."""
    root = _absolute(root)
    missing, corrupt = [], []
    for entry in load_manifest():
        path = root / entry.path
        if not path.is_file():
            missing.append(entry.path)
        elif _sha256_file(path) != entry.sha256:
            corrupt.append(entry.path)
    return AssetCheck(root=root, missing=tuple(missing), corrupt=tuple(corrupt))


def fetch_assets(
    dest: str | Path | None = None,
    *,
    base_url: str | None = None,
    on_progress: ProgressCallback | None = None,
) -> Assets:
    """Download every manifest file into `dest` (default: the user cache), verified and atomic.

    `base_url` is the repository at the pinned commit (default
    ``<REPOSITORY_URL>/<COMMIT>``); each file comes from where it is in the repository
    (`repository_path`) and must match its manifest hash.
    Everything lands in a temporary sibling folder first, renamed into place only once every
    file verified, so a half-done fetch never looks complete: on failure `dest` is as it was
    (absent, or untouched) and the temporary folder is gone. A `dest` that already verifies is
    left alone; an incomplete one made only of model files is replaced; a folder holding other
    files is refused, so a mistyped `dest` cannot wipe unrelated data (`FetchRefused`).
    Raises `FetchError`.
    """
    base_url = f"{REPOSITORY_URL}/{COMMIT}" if base_url is None else base_url
    dest = _absolute(default_cache_dir() if dest is None else dest)
    manifest = load_manifest()
    if dest.exists():
        if check_assets(dest).ok:
            return Assets(dest)
        _refuse_foreign(dest, manifest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    partial = Path(tempfile.mkdtemp(prefix=f"{dest.name}.partial-", dir=dest.parent))
    try:
        for done, entry in enumerate(manifest, start=1):
            _download(base_url, entry, partial)
            if on_progress is not None:
                on_progress(done, len(manifest), entry.path)
        _move_into_place(partial, dest)
    finally:
        shutil.rmtree(partial, ignore_errors=True)  # already gone when the move succeeded
    return Assets(dest)


def repository_path(entry: ManifestEntry) -> str:
    """Where a manifest file is in the lab's repository: under `MODELS_FOLDER`, or at the
    root for the `ROOT_FILES` (the licence)."""
    return entry.path if entry.path in ROOT_FILES else f"{MODELS_FOLDER}/{entry.path}"


def _check_problem(check: AssetCheck) -> str:
    """One sentence naming the files of a failed check (the first few of each kind)."""

    def named(paths: tuple[str, ...]) -> str:
        more = f" and {len(paths) - 3} more" if len(paths) > 3 else ""
        return ", ".join(paths[:3]) + more

    parts = []
    if check.corrupt:
        parts.append(f"{named(check.corrupt)} differ{'s' * (len(check.corrupt) == 1)} from it")
    if check.missing:
        parts.append(f"{named(check.missing)} {'is' if len(check.missing) == 1 else 'are'} missing")
    return f"The model files in {check.root} do not match the manifest: " + "; ".join(parts)


def _how_to(env: Mapping[str, str]) -> str:
    """The one paragraph that tells every way to provide the model files."""
    return (
        "The robot and scene model files (the Edinburgh Advanced Robotics lab's models/, BSD-3) "
        "are not part of the project. Provide them in any one of these ways: pass --assets DIR; "
        f"set {ENV_VAR}=DIR; "
        + (f"copy them into {CHECKOUT_DIR}; " if IN_CHECKOUT else "")
        + "or run `workbench assets fetch`, "
        f"which downloads and verifies them into {default_cache_dir(env)}, replacing a copy "
        "there that does not verify (needs access to github.com). DIR is the folder that "
        "holds nextagea_description/, cubes/, table/ and LICENSE."
    )


def _problem(root: Path, manifest: tuple[ManifestEntry, ...]) -> str:
    """Why `root` is not an asset folder, or "" when every manifest file is there."""
    if not root.is_dir():
        return "does not exist" if not root.exists() else "is not a folder"
    missing = [e.path for e in manifest if not (root / e.path).is_file()]
    if missing:
        return f"lacks {len(missing)} of the {len(manifest)} model files (first: {missing[0]})"
    return ""


def _absolute(path: str | Path) -> Path:
    # abspath, not resolve: keep the user's symlinks in messages, but normalise "..".
    return Path(os.path.abspath(Path(path).expanduser()))


def _sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 16), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _refuse_foreign(dest: Path, manifest: tuple[ManifestEntry, ...]) -> None:
    """Raise unless every file under `dest` is a model file (so replacing it loses nothing)."""
    if not dest.is_dir():
        raise FetchRefused(f"{dest} exists and is not a folder; not replacing it")
    known = {e.path for e in manifest}
    for path in dest.rglob("*"):
        if not path.is_dir() and path.relative_to(dest).as_posix() not in known:
            raise FetchRefused(
                f"{dest} is incomplete but holds files that are not model files "
                f"(e.g. {path}); not replacing it: remove it or choose another folder"
            )


def _download(base_url: str, entry: ManifestEntry, into: Path) -> None:
    """Fetch one file into `into`, hashing as it streams; raise `FetchError` naming the file."""
    import http.client  # only a fetch needs them (ssl among them: 15 ms at every start)
    import urllib.request

    url = f"{base_url.rstrip('/')}/{urllib.parse.quote(repository_path(entry))}"
    target = into / entry.path
    target.parent.mkdir(parents=True, exist_ok=True)
    digest = hashlib.sha256()
    request = urllib.request.Request(url, headers={"User-Agent": "nextage-workbench"})
    try:
        with (
            urllib.request.urlopen(request, timeout=TIMEOUT_S) as response,
            target.open("wb") as out,
        ):
            for chunk in iter(lambda: response.read(1 << 16), b""):
                digest.update(chunk)
                out.write(chunk)
    # URLError, HTTPError and timeouts are OSErrors; a truncated body is an HTTPException.
    except (OSError, http.client.HTTPException) as err:
        raise FetchError(f"{entry.path}: could not download {url}: {err}") from err
    if digest.hexdigest() != entry.sha256:
        raise FetchError(
            f"{entry.path}: refused, sha256 mismatch (expected {entry.sha256}, "
            f"got {digest.hexdigest()}) from {url}"
        )


def _move_into_place(partial: Path, dest: Path) -> None:
    """Rename the verified `partial` folder to `dest`, replacing an incomplete `dest`."""
    if not dest.exists():
        try:
            partial.rename(dest)
        except OSError:
            # Lost a race with another fetch into the same folder: fine if that one completed.
            if not check_assets(dest).ok:
                raise
        return
    # A directory cannot be renamed over a non-empty one: move the old aside first.
    old = dest.with_name(f"{dest.name}.old-{secrets.token_hex(4)}")
    dest.rename(old)
    try:
        partial.rename(dest)
    except OSError:
        with contextlib.suppress(OSError):
            old.rename(dest)  # put the user's folder back as it was
        raise
    shutil.rmtree(old, ignore_errors=True)
