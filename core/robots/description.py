"""Robot descriptions: locate each URDF, check it against its config, and
compose arm + hand into one URDF (the single description every tool loads).

Pure XML (no torch, no pinocchio), so that drivers and the twin can import it
cheaply.
"""

from __future__ import annotations

import copy
import importlib.metadata
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

from core.config_loader import ConfigError
from core.robots.config import DescriptionSource, MountConfig, RobotConfig, load_robot_config

MOVABLE = ("revolute", "continuous", "prismatic")
LIMIT_SLACK = 1e-6  # configs round URDF limits to 6 decimals


class DescriptionError(RuntimeError):
    """A URDF is missing or malformed, or cannot be composed."""


def urdf_path(source: DescriptionSource) -> Path:
    if source.package == "tro-deploy":
        path = Path(__file__).parent / "descriptions" / source.path
    else:
        try:
            dist = importlib.metadata.distribution(source.package)
        except importlib.metadata.PackageNotFoundError:
            raise DescriptionError(f"package {source.package!r} is not installed (pip install {source.package})") from None
        path = Path(str(dist.locate_file(f"cmeel.prefix/share/{source.package}/{source.path}")))
    if not path.is_file():
        raise DescriptionError(f"URDF not found: {path} (from {source.package}:{source.path})")
    return path


def _resolve_mesh(filename: str, urdf_dir: Path) -> str:
    """package:// and relative mesh paths -> absolute paths."""
    if filename.startswith("package://"):
        package, _, rest = filename[len("package://"):].partition("/")
        try:
            dist = importlib.metadata.distribution(package)
            return str(Path(str(dist.locate_file(f"cmeel.prefix/share/{package}/{rest}"))))
        except importlib.metadata.PackageNotFoundError:
            raise DescriptionError(f"mesh {filename!r}: package {package!r} is not installed") from None
    if filename.startswith("file://"):
        filename = filename[len("file://"):]
    path = Path(filename)
    return str(path if path.is_absolute() else (urdf_dir / path).resolve())


@dataclass(frozen=True)
class RobotDescription:
    """One arm or hand: its validated config and its parsed URDF."""

    config: RobotConfig
    path: Path

    @cached_property
    def _root(self) -> ET.Element:
        try:
            root = ET.parse(self.path).getroot()
        except ET.ParseError as exc:
            raise DescriptionError(f"{self.path}: malformed URDF: {exc}") from None
        if root.tag != "robot":
            raise DescriptionError(f"{self.path}: root element is <{root.tag}>, expected <robot>")
        for mesh in root.iter("mesh"):
            mesh.set("filename", _resolve_mesh(mesh.get("filename", ""), self.path.parent))
        return root

    def elements(self) -> list[ET.Element]:
        """Deep copies of the <material>, <link> and <joint> elements (vendor extras dropped)."""
        return [copy.deepcopy(e) for e in self._root if e.tag in ("material", "link", "joint")]

    @property
    def link_names(self) -> list[str]:
        return [e.get("name") for e in self._root.findall("link")]

    @property
    def joints(self) -> dict[str, ET.Element]:
        return {e.get("name"): e for e in self._root.findall("joint")}

    def validate(self) -> None:
        """The config must name exactly the URDF's movable joints, within its limits."""
        cfg, src = self.config, self.config.source
        joints = self.joints
        movable = [n for n, e in joints.items() if e.get("type") in MOVABLE]
        for i, j in enumerate(cfg.joints):
            elem = joints.get(j.name)
            if elem is None or elem.get("type") not in MOVABLE:
                raise ConfigError(src, f"joints[{i}].name", f"unknown joint {j.name!r}; {self.path.name} has {movable}")
            lim = elem.find("limit")
            if lim is None:
                continue
            lower, upper = float(lim.get("lower", -math.inf)), float(lim.get("upper", math.inf))
            if j.lower < lower - LIMIT_SLACK or j.upper > upper + LIMIT_SLACK:
                raise ConfigError(
                    src, f"joints[{i}]", f"limits [{j.lower}, {j.upper}] of {j.name!r} exceed the URDF's [{lower}, {upper}]"
                )
            if j.velocity > float(lim.get("velocity", math.inf)) + LIMIT_SLACK:
                raise ConfigError(src, f"joints[{i}].velocity", f"exceeds the URDF's {lim.get('velocity')} for {j.name!r}")
        missing = [n for n in movable if n not in cfg.joint_names]
        if missing:
            raise ConfigError(src, "joints", f"URDF joints {missing} are missing from the config")
        links = set(self.link_names)
        named = [("root_link", cfg.root_link), ("tip_link", cfg.tip_link)]
        named += [(f"fingertip_links[{i}]", n) for i, n in enumerate(cfg.fingertip_links)]
        named += [(f"contact.links.{n}", n) for n in (cfg.contact.links if cfg.contact else {})]
        for where, name in named:
            if name not in links:
                raise ConfigError(src, where, f"unknown link {name!r} in {self.path.name}")


def load_description(name_or_path: str | Path, kind: str) -> RobotDescription:
    cfg = load_robot_config(name_or_path, kind)
    desc = RobotDescription(cfg, urdf_path(cfg.description))
    desc.validate()
    return desc


def _origin(xyz, rpy) -> ET.Element:
    return ET.Element("origin", xyz=" ".join(f"{v:.9g}" for v in xyz), rpy=" ".join(f"{v:.9g}" for v in rpy))


@dataclass(frozen=True)
class Assembly:
    """An arm with a hand on its flange, or a hand alone (arm None, floating wrist).

    Joint order: the arm's config order, then the hand's.
    """

    hand: RobotDescription
    arm: RobotDescription | None = None
    mount: MountConfig | None = None

    @property
    def name(self) -> str:
        return f"{self.arm.config.name}_{self.hand.config.name}" if self.arm else self.hand.config.name

    @property
    def parts(self) -> list[RobotDescription]:
        return [self.arm, self.hand] if self.arm else [self.hand]

    @property
    def joint_names(self) -> list[str]:
        return [n for p in self.parts for n in p.config.joint_names]

    @property
    def joints(self):
        return [j for p in self.parts for j in p.config.joints]

    @property
    def root_link(self) -> str:
        return (self.arm or self.hand).config.root_link

    @property
    def palm_link(self) -> str:
        return self.hand.config.tip_link

    def home(self) -> list[float]:
        return [v for p in self.parts for v in p.config.home_vector()]

    def moved_links(self, joint: str) -> list[str]:
        """The links a joint moves: its child link and everything below it."""
        children: dict[str, list[str]] = {}
        child_of_joint = {}
        for part in self.parts:
            for name, elem in part.joints.items():
                parent, child = elem.find("parent").get("link"), elem.find("child").get("link")
                children.setdefault(parent, []).append(child)
                child_of_joint[name] = child
        if joint not in child_of_joint:
            raise KeyError(f"{self.name} has no joint {joint!r}")
        out, stack = [], [child_of_joint[joint]]
        while stack:
            link = stack.pop()
            out.append(link)
            stack.extend(children.get(link, []))
        return out

    def urdf(self, visuals: bool = True) -> str:
        """The composed URDF: config limits written in, absolute mesh paths.

        visuals=False drops <visual> and <material> (SAPIEN's loader refuses
        them without a render device).
        """
        robot = ET.Element("robot", name=self.name)
        seen: dict[str, set[str]] = {"link": set(), "joint": set(), "material": set()}
        for part in self.parts:
            limits = {j.name: j for j in part.config.joints}
            for elem in part.elements():
                kind, name = elem.tag, elem.get("name")
                if kind == "material" and (not visuals or name in seen["material"]):
                    continue
                if name in seen[kind]:
                    raise DescriptionError(f"cannot compose {self.name}: {kind} {name!r} exists in both parts")
                seen[kind].add(name)
                if kind == "link" and not visuals:
                    for vis in elem.findall("visual"):
                        elem.remove(vis)
                if kind == "joint" and name in limits:
                    _write_limits(elem, limits[name])
                robot.append(elem)
        if self.arm:
            if self.mount is None:
                raise DescriptionError(f"{self.name}: an arm assembly needs a mount")
            if self.mount.parent_link not in seen["link"]:
                raise DescriptionError(f"mount parent link {self.mount.parent_link!r} is not a link of {self.arm.config.name}")
            joint = ET.SubElement(robot, "joint", name="hand_mount", type="fixed")
            joint.append(_origin(self.mount.xyz, self.mount.rpy))
            ET.SubElement(joint, "parent", link=self.mount.parent_link)
            ET.SubElement(joint, "child", link=self.hand.config.root_link)
        ET.indent(robot)
        return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"

    def export(self, path: str | Path, visuals: bool = True) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.urdf(visuals=visuals))
        return path


def _write_limits(joint: ET.Element, cfg) -> None:
    lim = joint.find("limit")
    if lim is None:
        lim = ET.SubElement(joint, "limit")
    lim.set("lower", f"{cfg.lower:.9g}")
    lim.set("upper", f"{cfg.upper:.9g}")
    lim.set("velocity", f"{cfg.velocity:.9g}")
    lim.set("effort", f"{cfg.effort:.9g}")


def load_assembly(hand: str | Path, robot: str | Path | None = None, mount: MountConfig | None = None) -> Assembly:
    """`hand` alone (floating wrist) or mounted on `robot` (mount from the hand config unless given)."""
    hand_desc = load_description(hand, "hand")
    if robot is None:
        return Assembly(hand=hand_desc)
    arm_desc = load_description(robot, "arm")
    if mount is None:
        mount = hand_desc.config.mounts.get(arm_desc.config.name)
        if mount is None:
            raise ConfigError(
                hand_desc.config.source, "mounts",
                f"no mount for arm {arm_desc.config.name!r} (have {sorted(hand_desc.config.mounts)})",
            )
    return Assembly(hand=hand_desc, arm=arm_desc, mount=mount)
