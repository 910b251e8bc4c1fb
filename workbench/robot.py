"""Robot profiles: which robot, from which model files, and what the workbench must know of it.

A profile is a small TOML file in `assets/robots/` (see `assets/robots/nextage.toml`)::

    description = "Kawada Nextage Open, the lab's model"

    [model]
    source = "lab"            # the lab's model files, "example-robot-data", or a folder
    urdf = "nextagea_description/urdf/NextageaOpen.urdf"
    srdf = "nextagea_description/urdf/NextageAOpen.srdf"

    [base]
    placement = { xyz = [0.0, 0.0, 0.85], yaw = 0.0 }   # where a scenario puts it by default
    soles = []                # links that stand on the floor: the base's height derived

    [hands.left]              # and [hands.right]
    frame = "LARM_EFF"        # the hand frame of the URDF
    grasp = { xyz = [0.0, 0.0, 0.0], rpy = [0.0, 0.0, 0.0] }
    approach = [0.0, -1.0, 0.0]
    links = ["LARM_JOINT5_Link"]

    [joints]
    rest = { CHEST_JOINT0 = 0.0, LARM_JOINT0 = -0.39, ... }
    locked = {}               # joints taken out of the model, at these values
    still = ["HEAD_JOINT0"]   # joints the free motions keep where they are
    redundant = { CHEST_JOINT0 = 1.0 }

    [limits]
    acceleration = 2.0
    velocity = {}
    effort = {}               # joint torques (N m) in place of the URDF's

    [collision]
    disable = [["LINK_A", "LINK_B"]]   # link pairs never checked, beyond the SRDF's
    from_visual = ["LINK"]    # links whose visual mesh (its convex hull) also collides

    [control]                 # the controller's gains and squeeze, in place of its defaults
    kp = 400.0
    kd = 40.0
    min_stiffness = 0.0       # N m/rad: light joints' kp raised to at least this stiffness
    squeeze_force = 15.0

    [sim]
    exact_contacts = false    # true: the simulator solves its contacts exactly (see below)

What the fields mean:

- `model.source`: ``lab`` paths are relative to the lab's model folder (`workbench.assets`);
  ``example-robot-data`` paths to the robots folder of the example-robot-data package (an
  optional extra: ``pip install -e ".[robots]"``), whose URDFs name their meshes as
  ``package://example-robot-data/...``; any other value is a folder of the user's (relative
  to the profile's file) holding the URDF, the SRDF and the meshes: `package://NAME/...`
  URIs resolve in it or in the nearest folder above it that holds NAME. A profile is a
  name in `assets/robots/`, or the path of a file of the user's (ending in ``.toml``; a
  scenario's is relative to the scenario).
- `base.soles`: links (a humanoid's feet, with its legs locked) whose lowest collision
  point stands on the floor (z = 0): the base's height is derived so that it does, in
  place of the placement's z (the profile's or a scenario's).
- `hands.<side>.grasp`: the placement of the hook (the grasp point on the box's face: its
  +y axis out of the face, its z axis up) in the hand frame, when the hand holds the box;
  `approach`: the direction, in the hand frame, in which the hand moves onto the face;
  `links`: the links that may touch the box while holding it.
- `joints.rest`: the posture the robot starts and ends in, and the grasp IK's postural bias
  (joints not named rest at zero). `locked` joints are removed from the model (pinocchio's
  reduced model; fixed joints in the simulator): grippers' fingers, a head. `still`
  joints stay in the model but move nothing that could collide: the free motions keep
  them where they are. `redundant` joints (with a factor each) are what the grasp turns
  to find other grasps of the same placement: a restart adds ``turn * factor`` to each.
- `limits.acceleration` (rad/s^2, every joint; URDFs give none) and `limits.velocity`
  (rad/s, for joints whose URDF gives none); `limits.effort` (N m or N) replaces the URDF's
  effort limits of the joints it names, where they assume what the simulator lacks (the
  PR2's arms rest on a counterbalance spring: gravity alone needs more than their efforts).
- `collision.disable`: link pairs that are never checked against each other. Without an
  SRDF, adjacent links (a parent and its child, through fixed joints too) are not checked
  either: they touch where they join. A shipped SRDF naming links the model lacks is an
  error (another robot's SRDF would disable nothing). `collision.from_visual`: links that
  the URDF gives a visual mesh but no collision geometry (G1's rubber hands): the convex
  hull of their visual mesh collides, in the scene and in the simulator (built at load
  time, in memory and in the simulator's temporary URDF; the model files stay as shipped).
- `control`: the controller's `kp`, `kd`, `min_stiffness` and `squeeze_force`
  (`control.ControlOptions`) for this robot: a light wrist under the default 400/s^2 gives
  too little stiffness to hold a box, and `min_stiffness` raises such joints' gains alone
  (the profile's values replace the defaults; a run's own options win).
- `sim.exact_contacts`: the simulator solves this robot's contacts as one complementarity
  problem at each step (`sim.SimOptions.exact_contacts`) instead of pybullet's 50 sweeps:
  exact, and faster where two hands squeeze the box. Set it only once the robot's case
  files deliver as before: the PR2's and Baxter's grips then slip (13 of 20 and 5 of 24
  runs failed, docs/measurements.md).

Loading checks the file's fields (`ProfileError`, a `ScenarioError` naming the file and
the field); `Scene` checks them against the model (names that the URDF lacks).
"""

from __future__ import annotations

import importlib.metadata
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from workbench.assets import AssetsNotFound
from workbench.files import PROJECT_ASSETS
from workbench.placement import Placement
from workbench.toml_fields import ScenarioError, TomlFields

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROBOTS_DIR = PROJECT_ASSETS / "robots"
"""Where profile names resolve: ``name`` -> ``ROBOTS_DIR / f"{name}.toml"``."""
DEFAULT_PROFILE = "nextage"
SOURCES = ("lab", "example-robot-data")
"""The named model sources; any other `model.source` is a folder."""
ROBOTS_EXTRA = "example-robot-data"
"""The distribution of the optional extra ``robots``."""
INSTALL_ROBOTS = 'python -m pip install -e ".[robots]"'
"""The command that installs it (from the checkout)."""


class ProfileError(ScenarioError):
    """A robot profile that cannot be used: names the file, the field and the problem."""


class RobotModelMissing(AssetsNotFound):
    """A profile's model files are not installed (the example-robot-data extra)."""


@dataclass(frozen=True)
class Hand:
    """One hand of the profile (see the module docstring)."""

    frame: str
    grasp_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    grasp_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    approach: tuple[float, float, float] = (0.0, 0.0, 1.0)
    """Unit vector, in the hand frame."""
    links: tuple[str, ...] = ()

    def grasp(self) -> pin.SE3:
        """The hook's placement in the hand frame while holding."""
        return pin.SE3(pin.rpy.rpyToMatrix(*self.grasp_rpy), np.array(self.grasp_xyz))


@dataclass(frozen=True)
class ModelFiles:
    """Where a profile's URDF and SRDF are, and the folders `package://` URIs resolve in."""

    urdf: Path
    srdf: Path | None
    package_dirs: tuple[Path, ...]


@dataclass(frozen=True)
class RobotProfile:
    """A robot profile, as loaded from its file (see the module docstring)."""

    name: str
    source: str
    urdf: str
    left: Hand
    right: Hand
    base: Placement
    soles: tuple[str, ...] = ()
    """Links on the floor: the base's height is derived from them (`base.soles`)."""
    srdf: str | None = None
    description: str = ""
    rest: dict[str, float] = field(default_factory=dict)
    locked: dict[str, float] = field(default_factory=dict)
    still: tuple[str, ...] = ()
    redundant: dict[str, float] = field(default_factory=dict)
    acceleration_limit: float = 2.0
    velocity_limits: dict[str, float] = field(default_factory=dict)
    effort_limits: dict[str, float] = field(default_factory=dict)
    disabled_pairs: tuple[tuple[str, str], ...] = ()
    collision_from_visual: tuple[str, ...] = ()
    """Links whose visual mesh's convex hull is also their collision geometry."""
    control: dict[str, float] = field(default_factory=dict)
    """`ControlOptions` fields (kp, kd, squeeze_force) this robot sets."""
    exact_contacts: bool = False
    """Whether the simulator solves this robot's contacts exactly (`sim.exact_contacts`)."""
    folder: Path | None = None
    """The model folder when `source` is one (resolved), else None."""
    file: str = field(default="<profile>", compare=False)

    @property
    def hands(self) -> tuple[Hand, Hand]:
        return self.left, self.right

    def error(self, field_name: str, problem: str) -> ProfileError:
        return ProfileError(self.file, field_name, problem)

    def model_files(self, lab_dir: str | Path) -> ModelFiles:
        """The URDF, SRDF and package folders: in `lab_dir` (the lab's model folder) or in
        the example-robot-data package. Raises `RobotModelMissing` when the package is not
        installed, `FileNotFoundError` naming a missing file."""
        if self.source == "lab":
            root = Path(lab_dir)
            package_dirs = (root,)
        elif self.folder is not None:
            root = self.folder
            package_dirs = (root, *root.parents)
        else:
            share = example_robot_data_share(f"the robot {self.name!r}")
            root = share / "example-robot-data" / "robots"
            package_dirs = (share,)
        urdf = root / self.urdf
        srdf = root / self.srdf if self.srdf else None
        for path in (urdf, srdf):
            if path is not None and not path.is_file():
                if self.source != ROBOTS_EXTRA:
                    raise FileNotFoundError(f"model file missing: {path} (robot {self.file})")
                version = importlib.metadata.version(ROBOTS_EXTRA)
                raise RobotModelMissing(
                    f"{ROBOTS_EXTRA} {version} has no {path} (robot {self.file}): "
                    f"install the version the extra asks for with `{INSTALL_ROBOTS}`"
                )
        return ModelFiles(urdf, srdf, package_dirs)


def example_robot_data_share(robot: str = "this robot") -> Path:
    """The ``share`` folder of the installed example-robot-data (it ships data only, under
    its cmeel prefix), or `RobotModelMissing` saying how to install it."""
    try:
        distribution = importlib.metadata.distribution(ROBOTS_EXTRA)
    except importlib.metadata.PackageNotFoundError:
        raise RobotModelMissing(
            f"the model of {robot} comes from the {ROBOTS_EXTRA} package, which is not "
            f"installed: install the optional extra with `{INSTALL_ROBOTS}`"
        ) from None
    for path in distribution.files or ():
        parts = path.parts
        for index in range(len(parts) - 2):
            if parts[index : index + 3] == ("share", ROBOTS_EXTRA, "robots"):
                return Path(distribution.locate_file("/".join(parts[: index + 1])))
    raise RobotModelMissing(
        f"{ROBOTS_EXTRA} {distribution.version} is installed but holds no robots folder: "
        f"reinstall it with `{INSTALL_ROBOTS}`"
    )


# ---------------------------------------------------------------------------- loading


def is_profile_path(name: str) -> bool:
    """Whether a profile is given by its file's path (it ends in ``.toml``), not by name."""
    return name.endswith(".toml")


def profile_path(name: str) -> Path:
    """The file of profile `name`: the path itself, or a file in `ROBOTS_DIR`."""
    return Path(name).expanduser() if is_profile_path(name) else ROBOTS_DIR / f"{name}.toml"


def profile_names() -> list[str]:
    """The profiles in `ROBOTS_DIR`, sorted."""
    return sorted(path.stem for path in ROBOTS_DIR.glob("*.toml"))


def load_profile(name: str = DEFAULT_PROFILE) -> RobotProfile:
    """Read and validate the profile `name`: a file in `ROBOTS_DIR`, or a path."""
    path = profile_path(name)
    if not path.is_file():
        if is_profile_path(name):
            raise ProfileError(str(path), "file", "no such robot profile file")
        known = ", ".join(profile_names())
        raise ProfileError(str(path), "file", f"no robot profile named {name!r} (known: {known})")
    if is_profile_path(name):
        name = path.stem
    source = str(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as error:
        raise ProfileError(source, "file", f"is not UTF-8 text ({error.reason})") from None
    except tomllib.TOMLDecodeError as error:
        raise ProfileError(source, "file", f"is not valid TOML ({error})") from None
    return profile_from_dict(data, name, source, path.parent)


def profile_from_dict(
    data: dict, name: str, source: str = "<profile>", folder: Path | None = None
) -> RobotProfile:
    """Build and validate a profile from parsed TOML (the format in the module docstring);
    a model folder is relative to `folder` (the profile file's; default: the working one)."""
    read = TomlFields(source, ProfileError)
    read.keys(
        data,
        "",
        required={"model", "hands", "base"},
        optional={"description", "joints", "limits", "collision", "control", "sim"},
    )
    model = read.table(data["model"], "model")
    read.keys(model, "model", required={"source", "urdf"}, optional={"srdf"})
    model_source = read.string(model["source"], "model.source")
    model_folder = None
    if model_source not in SOURCES:
        model_folder = ((folder or Path.cwd()) / Path(model_source).expanduser()).resolve()
        if not model_folder.is_dir():
            read.fail(
                "model.source",
                f"must be one of {', '.join(SOURCES)} or a model folder; {model_folder} "
                "is no folder",
            )
    base = read.table(data["base"], "base")
    read.keys(base, "base", required={"placement"}, optional={"soles"})
    hands_table = read.table(data["hands"], "hands")
    read.keys(hands_table, "hands", required={"left", "right"})
    hands = [_hand(read, hands_table[side], f"hands.{side}") for side in ("left", "right")]
    joints = read.table(data.get("joints", {}), "joints")
    read.keys(joints, "joints", required=set(), optional={"rest", "locked", "still", "redundant"})
    limits = read.table(data.get("limits", {}), "limits")
    read.keys(limits, "limits", required=set(), optional={"acceleration", "velocity", "effort"})
    effort = _numbers(read, limits.get("effort", {}), "limits.effort")
    if any(not v > 0 for v in effort.values()):
        read.fail("limits.effort", "every effort limit must be positive")
    collision = read.table(data.get("collision", {}), "collision")
    read.keys(collision, "collision", required=set(), optional={"disable", "from_visual"})
    disabled = _pairs(read, collision.get("disable", []), "collision.disable")
    from_visual = _names(read, collision.get("from_visual", []), "collision.from_visual")
    control = read.table(data.get("control", {}), "control")
    read.keys(
        control, "control", required=set(), optional={"kp", "kd", "min_stiffness", "squeeze_force"}
    )
    gains = _numbers(read, control, "control")
    if any(not v >= 0 for v in gains.values()):
        read.fail("control", "gains and force must not be negative")
    sim = read.table(data.get("sim", {}), "sim")
    read.keys(sim, "sim", required=set(), optional={"exact_contacts"})
    exact_contacts = read.boolean(sim.get("exact_contacts", False), "sim.exact_contacts")
    acceleration = read.number(limits.get("acceleration", 2.0), "limits.acceleration")
    if acceleration <= 0:
        read.fail("limits.acceleration", f"must be positive, got {acceleration!r}")
    velocity = _numbers(read, limits.get("velocity", {}), "limits.velocity")
    if any(v <= 0 for v in velocity.values()):
        read.fail("limits.velocity", "every velocity limit must be positive")
    redundant = _numbers(read, joints.get("redundant", {}), "joints.redundant")
    locked = _numbers(read, joints.get("locked", {}), "joints.locked")
    still = _names(read, joints.get("still", []), "joints.still")
    rest = _numbers(read, joints.get("rest", {}), "joints.rest")
    for where, names in (
        ("joints.rest", rest),
        ("joints.still", still),
        ("joints.redundant", redundant),
    ):
        taken = sorted(set(names) & set(locked))
        if taken:
            read.fail(where, f"{', '.join(taken)} {'is' if len(taken) == 1 else 'are'} locked")
    return RobotProfile(
        name=name,
        source=model_source,
        urdf=read.string(model["urdf"], "model.urdf"),
        srdf=read.string(model["srdf"], "model.srdf") if "srdf" in model else None,
        left=hands[0],
        right=hands[1],
        base=read.placement(base["placement"], "base.placement"),
        soles=_names(read, base.get("soles", []), "base.soles"),
        description=read.string(data.get("description", name), "description"),
        rest=rest,
        locked=locked,
        still=still,
        redundant=redundant,
        acceleration_limit=acceleration,
        velocity_limits=velocity,
        effort_limits=effort,
        disabled_pairs=disabled,
        collision_from_visual=from_visual,
        control=gains,
        exact_contacts=exact_contacts,
        folder=model_folder,
        file=source,
    )


def _hand(read: TomlFields, value: object, where: str) -> Hand:
    hand = read.table(value, where)
    read.keys(hand, where, required={"frame", "links"}, optional={"grasp", "approach"})
    grasp = read.table(hand.get("grasp", {}), f"{where}.grasp")
    read.keys(grasp, f"{where}.grasp", required=set(), optional={"xyz", "rpy"})
    approach = read.vector3(hand.get("approach", [0.0, 0.0, 1.0]), f"{where}.approach")
    norm = math.sqrt(sum(v * v for v in approach))
    if abs(norm - 1.0) > 1e-9:
        read.fail(f"{where}.approach", f"must be a unit vector, got length {norm:.6g}")
    links = _names(read, hand["links"], f"{where}.links")
    if not links:
        read.fail(f"{where}.links", "must name at least one link (those that touch the box)")
    return Hand(
        frame=read.string(hand["frame"], f"{where}.frame"),
        grasp_xyz=read.vector3(grasp.get("xyz", [0.0, 0.0, 0.0]), f"{where}.grasp.xyz"),
        grasp_rpy=read.vector3(grasp.get("rpy", [0.0, 0.0, 0.0]), f"{where}.grasp.rpy"),
        approach=approach,
        links=links,
    )


def _numbers(read: TomlFields, value: object, where: str) -> dict[str, float]:
    table = read.table(value, where)
    return {name: read.number(v, f"{where}.{name}") for name, v in table.items()}


def _pairs(read: TomlFields, value: object, where: str) -> tuple[tuple[str, str], ...]:
    if not isinstance(value, list):
        read.fail(where, f"must be a list of [link, link] pairs, got {value!r}")
    pairs = []
    for index, pair in enumerate(value):
        names = _names(read, pair, f"{where}[{index}]")
        if len(names) != 2:
            read.fail(f"{where}[{index}]", f"must name two links, got {list(names)!r}")
        pairs.append((names[0], names[1]))
    return tuple(pairs)


def _names(read: TomlFields, value: object, where: str) -> tuple[str, ...]:
    if not isinstance(value, list):
        read.fail(where, f"must be a list of names, got {value!r}")
    names = tuple(read.string(v, f"{where}[{i}]") for i, v in enumerate(value))
    if len(set(names)) != len(names):
        read.fail(where, "names a joint or link twice")
    return names


# ---------------------------------------------------------------------------- listing


@dataclass(frozen=True)
class ProfileStatus:
    """A profile and whether its model files can be found here."""

    name: str
    description: str
    source: str
    available: bool
    detail: str
    """Where the files are, or what is missing and how to get it."""


def profile_status(name: str, lab_dir: str | Path | None) -> ProfileStatus:
    """Whether the model files of profile `name` are available: the lab's (found in
    `lab_dir`; None when no lab folder was found), example-robot-data's or a folder's. A
    profile that does not load is unavailable, its error the detail."""
    try:
        profile = load_profile(name)
    except ScenarioError as error:
        return ProfileStatus(name, "(does not load)", "broken", False, str(error))
    try:
        if profile.source == "lab" and lab_dir is None:
            raise AssetsNotFound("the lab's model files are not found: `workbench assets fetch`")
        files = profile.model_files(lab_dir or ".")
    except (AssetsNotFound, FileNotFoundError) as error:
        return ProfileStatus(name, profile.description, profile.source, False, str(error))
    if profile.source == ROBOTS_EXTRA:
        version = importlib.metadata.version(ROBOTS_EXTRA)
        detail = f"version {version}: {files.urdf}"
    else:
        detail = str(files.urdf)
    return ProfileStatus(name, profile.description, profile.source, True, detail)
