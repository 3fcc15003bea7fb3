"""Typed robot configs (`configs/robots/*.yaml`): joints, limits, home pose,
mounts and driver joint mapping, validated on load.

Joint order everywhere in the stack is the order of `joints` here; every
library adapter (pytorch-kinematics, PlaCo, SAPIEN, drivers) maps by name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Literal

from core.config_loader import ConfigError, from_dict, load_yaml


@dataclass(frozen=True)
class JointConfig:
    """Operating limits of one joint: radians, rad/s, rad/s^2, rad/s^3, N m."""

    name: str
    lower: float
    upper: float
    velocity: float
    acceleration: float
    jerk: float
    effort: float


@dataclass(frozen=True)
class DescriptionSource:
    """Where the URDF comes from: a registry package's data or this project."""

    package: Literal["example-robot-data", "tro-deploy"]
    path: str


@dataclass(frozen=True)
class MountConfig:
    """Fixed transform from an arm link to the hand's root link (metres, radians, XYZ-fixed rpy)."""

    parent_link: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]


@dataclass(frozen=True)
class DriverMapping:
    """Joint name -> device id, and device-unit offsets, filled in by the driver issue.

    position_device = direction * position_urdf + offset (radians).
    """

    device_ids: dict[str, int] = field(default_factory=dict)
    offsets: dict[str, float] = field(default_factory=dict)
    directions: dict[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class ContactConfig:
    """Contact-candidate surfaces: link -> inward (grasping) direction in the link frame."""

    points_per_link: int
    max_angle_deg: float
    links: dict[str, tuple[float, float, float]]


@dataclass(frozen=True)
class BringupGrasp:
    """A hand-made grasp of the named 6 cm cylinder standing on the table, checked by the twin's success
    harness: what `ScriptedGraspNode` sends while the grasp model is not in the loop (bring-up, tests)."""

    palm_xyz: tuple[float, float, float]
    """Palm link (the hand's tip_link) position in the object frame (m)."""
    palm_rpy: tuple[float, float, float]
    """Palm link orientation in the object frame (roll, pitch, yaw; rad)."""
    joints: dict[str, float]
    """Hand joints by name; the rest at the hand's home."""


@dataclass(frozen=True)
class Approach:
    """A palm pose a table-top grasp starts from (T(R,O) Sec. IV-C conditions its first update on it): the
    palm link relative to the object's centre, along the robot base frame's axes."""

    palm_xyz: tuple[float, float, float]
    """The palm's position relative to the object's centre (m)."""
    palm_rpy: tuple[float, float, float]
    """The palm's orientation in the base frame (roll, pitch, yaw; rad)."""
    min_height: float | None = None
    """m: the approach is taken only for an object whose top stands higher than this above the table (a grasp
    from the side, whose lower fingers would go into the table beside a low object); None: no lower bound."""
    max_height: float | None = None
    """m: the approach is taken only for an object whose top is at most this high above the table (a grasp
    from above, for objects lying too low for the hand to reach under their sides); None: no upper bound."""

    def takes(self, height: float | None) -> bool:
        """Whether an object whose top is `height` above the table is approached so; an object of unknown
        height (the table not yet seen) takes the approaches without a max_height."""
        if height is None:
            return self.max_height is None
        return ((self.min_height is None or height > self.min_height)
                and (self.max_height is None or height <= self.max_height))


@dataclass(frozen=True)
class RobotConfig:
    name: str
    kind: Literal["arm", "hand"]
    description: DescriptionSource
    root_link: str
    """arm: base link (REP-103 `base`); hand: wrist frame the mount attaches to."""
    tip_link: str
    """arm: flange link; hand: palm link (the 6D target of whole-body IK)."""
    joints: list[JointConfig]
    home: dict[str, float]
    driver: DriverMapping = field(default_factory=DriverMapping)
    mounts: dict[str, MountConfig] = field(default_factory=dict)
    fingertip_links: list[str] = field(default_factory=list)
    thumb_tip: str = ""
    """hand: the fingertip link of the finger that opposes the others; a grasp's close waits for it."""
    contact: ContactConfig | None = None
    bringup_grasp: BringupGrasp | None = None
    approaches: list[Approach] = field(default_factory=list)
    """hand: the approaches a grasp model's first update is conditioned on (the batch split between them);
    each hand's own, as its palm frame is its own. Empty: the bringup grasp's palm."""
    source: str = ""

    @property
    def joint_names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def dof(self) -> int:
        return len(self.joints)

    def joint(self, name: str) -> JointConfig:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(f"{self.name} has no joint {name!r} (joints: {self.joint_names})")

    def home_vector(self) -> list[float]:
        return [self.home.get(n, 0.0) for n in self.joint_names]


def configs_dir() -> Path:
    """The packaged `configs/` directory (works for installed and editable installs)."""
    return Path(str(resources.files("configs")))


def known_robots(kind: str) -> list[str]:
    names = []
    for path in sorted((configs_dir() / "robots").glob("*.yaml")):
        data = load_yaml(path)
        if isinstance(data, dict) and data.get("kind") == kind:
            names.append(path.stem)
    return names


def resolve_config_path(name_or_path: str, kind: str) -> Path:
    """A known robot name (e.g. `xarm7`, `leap`) or a path to a YAML file."""
    candidate = Path(name_or_path)
    if candidate.suffix in (".yaml", ".yml"):
        if not candidate.is_file():
            raise ConfigError(candidate, "", "file not found")
        return candidate
    path = configs_dir() / "robots" / f"{name_or_path}.yaml"
    if not path.is_file() or name_or_path not in known_robots(kind):
        raise UnknownRobotError(kind, name_or_path, known_robots(kind))
    return path


class UnknownRobotError(LookupError):
    def __init__(self, kind: str, name: str, known: list[str]):
        self.known = known
        super().__init__(f"unknown {kind} {name!r}; known {kind}s: {', '.join(known) or '(none)'}")


def load_robot_config(name_or_path: str | Path, kind: str) -> RobotConfig:
    path = resolve_config_path(str(name_or_path), kind)
    data = load_yaml(path)
    cfg = from_dict(RobotConfig, data, path)
    if cfg.kind != kind:
        raise ConfigError(path, "kind", f"expected {kind!r}, got {cfg.kind!r}")
    cfg = RobotConfig(**{**cfg.__dict__, "source": str(path)})
    validate_robot_config(cfg)
    return cfg


def _check_joint_values(cfg: RobotConfig, src, section: str, values: dict[str, float]) -> None:
    for name, value in values.items():
        if name not in cfg.joint_names:
            raise ConfigError(src, f"{section}.{name}", f"unknown joint {name!r} (joints: {cfg.joint_names})")
        j = cfg.joint(name)
        if not j.lower <= value <= j.upper:
            raise ConfigError(src, f"{section}.{name}", f"{value} outside limits [{j.lower}, {j.upper}]")


def validate_robot_config(cfg: RobotConfig) -> None:
    """Checks that need no URDF: limits, duplicates, home pose, mapping names."""
    src = cfg.source
    if not cfg.joints:
        raise ConfigError(src, "joints", "at least one joint is required")
    seen: set[str] = set()
    for i, j in enumerate(cfg.joints):
        where = f"joints[{i}]"
        if j.name in seen:
            raise ConfigError(src, f"{where}.name", f"duplicate joint {j.name!r}")
        seen.add(j.name)
        for attr in ("lower", "upper", "velocity", "acceleration", "jerk", "effort"):
            if not math.isfinite(getattr(j, attr)):
                raise ConfigError(src, f"{where}.{attr}", "must be finite")
        if j.lower > j.upper:
            raise ConfigError(src, f"{where}.lower", f"lower limit {j.lower} > upper limit {j.upper} for joint {j.name!r}")
        for attr in ("velocity", "acceleration", "jerk", "effort"):
            if getattr(j, attr) <= 0:
                raise ConfigError(src, f"{where}.{attr}", f"must be > 0 for joint {j.name!r}")
    _check_joint_values(cfg, src, "home", cfg.home)
    for section in ("device_ids", "offsets", "directions"):
        for name in getattr(cfg.driver, section):
            if name not in seen:
                raise ConfigError(src, f"driver.{section}.{name}", f"unknown joint {name!r}")
    by_id: dict[int, str] = {}
    for name, device_id in cfg.driver.device_ids.items():
        if device_id in by_id:  # two joints on one motor: commanding the shadowed one would move nothing
            raise ConfigError(src, f"driver.device_ids.{name}", f"id {device_id} is already joint {by_id[device_id]!r}'s")
        by_id[device_id] = name
    for name, d in cfg.driver.directions.items():
        if d not in (-1, 1):
            raise ConfigError(src, f"driver.directions.{name}", f"must be +1 or -1, got {d}")
    if cfg.kind == "arm" and (cfg.mounts or cfg.fingertip_links or cfg.contact or cfg.bringup_grasp or cfg.approaches):
        raise ConfigError(src, "mounts", "only hands have mounts, fingertip_links, contact, bringup_grasp and approaches")
    if cfg.bringup_grasp is not None:
        _check_joint_values(cfg, src, "bringup_grasp.joints", cfg.bringup_grasp.joints)
    for i, approach in enumerate(cfg.approaches):
        for bound in ("min_height", "max_height"):
            value = getattr(approach, bound)
            if value is not None and not value > 0:
                raise ConfigError(src, f"approaches[{i}].{bound}", f"must be > 0 m (or left out), got {value}")
        if None not in (approach.min_height, approach.max_height) and approach.min_height >= approach.max_height:
            raise ConfigError(src, f"approaches[{i}].max_height", f"{approach.max_height} m is not above min_height "
                                                                  f"{approach.min_height} m: no object would take it")
    if cfg.thumb_tip and cfg.thumb_tip not in cfg.fingertip_links:
        raise ConfigError(src, "thumb_tip", f"{cfg.thumb_tip!r} is not one of the fingertip_links {cfg.fingertip_links}")
    if cfg.kind == "hand" and not cfg.mounts:
        raise ConfigError(src, "mounts", "a hand needs at least one mount (arm name -> transform)")
