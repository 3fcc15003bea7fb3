"""Writes `leap_hand_right.urdf`, this project's LEAP Hand (right) description.

No registry package ships a LEAP URDF, so the project authors its own:
- kinematics, joint limits, effort (0.95 N m) and velocity (8.48 rad/s) limits
  and link masses of the real hand (LEAP_Hand_Sim), with its link and joint
  names (joints "0".."15", links palm_lower, mcp_joint, pip, dip, fingertip,
  ..., the `base` wrist frame and the `*_tip_head` fingertip frames), so that
  other tools' LEAP configs (e.g. dex-retargeting's) apply unchanged;
- collision made of a few boxes per link plus a sphere for each rounded
  fingertip pad, fitted to the real parts' extents: cheap for analytic SDFs
  and for physics. Visuals reuse the same primitives (no vendor meshes).
- inertia of each link from its primitives at the real link mass.

Run `python -m core.robots.descriptions.build_leap_urdf` to regenerate;
tests check the committed file equals this script's output.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

HALF_PI = 1.57079
PI = 3.14159
EFFORT = 0.95  # N m, Dynamixel XC330-M288-T as used by LEAP_Hand_Sim
VELOCITY = 8.48  # rad/s


@dataclass(frozen=True)
class Box:
    center: tuple[float, float, float]
    size: tuple[float, float, float]

    def volume(self) -> float:
        return float(np.prod(self.size))

    def inertia(self, mass: float) -> np.ndarray:
        x, y, z = self.size
        return mass / 12.0 * np.diag([y * y + z * z, x * x + z * z, x * x + y * y])


@dataclass(frozen=True)
class Sphere:
    center: tuple[float, float, float]
    radius: float

    def volume(self) -> float:
        return 4.0 / 3.0 * np.pi * self.radius**3

    def inertia(self, mass: float) -> np.ndarray:
        return 0.4 * mass * self.radius**2 * np.eye(3)


FINGER_MCP = (
    Box((-0.0038, 0.0068, 0.0145), (0.0255, 0.0282, 0.0346)),  # bracket at the MCP axis
    Box((-0.0264, 0.0394, 0.0176), (0.0289, 0.0451, 0.0257)),  # abduction motor
)
FINGER_PIP = (Box((0.0074, 0.0, -0.0114), (0.0330, 0.0290, 0.0227)),)
FINGER_DIP = (Box((0.0075, -0.0190, 0.0144), (0.0330, 0.0520, 0.0340)),)
FINGER_TIP = (
    Box((-0.0008, -0.0066, 0.0144), (0.0194, 0.0279, 0.0346)),  # motor horn and bracket
    Box((-0.0010, -0.0300, 0.0144), (0.0200, 0.0200, 0.0230)),  # pad body
    Sphere((-0.0010, -0.0390, 0.0144), 0.0112),  # rounded pad, to the tip at y = -0.050
)

# name -> (mass kg, primitives)
LINKS: dict[str, tuple[float, tuple]] = {
    "palm_lower": (
        0.237,
        (
            Box((-0.0112, -0.0360, -0.0110), (0.0276, 0.1180, 0.0334)),  # row of MCP flexion motors
            Box((-0.0620, -0.0570, -0.0117), (0.0730, 0.0820, 0.0460)),  # palm body, up to the thumb motor
            Box((-0.0620, -0.0040, 0.0080), (0.0730, 0.0240, 0.0060)),  # back plate behind the thumb motor
        ),
    ),
    "thumb_temp_base": (0.032, (Box((-0.0075, 0.0001, -0.0114), (0.0330, 0.0290, 0.0227)),)),
    "thumb_pip": (0.003, (Box((0.0, 0.0, -0.0121), (0.0190, 0.0346, 0.0244)),)),
    "thumb_dip": (
        0.038,
        (
            Box((-0.0029, 0.0023, -0.0140), (0.0251, 0.0229, 0.0293)),
            Box((-0.0028, 0.0358, -0.0143), (0.0250, 0.0353, 0.0346)),
        ),
    ),
    "thumb_fingertip": (
        0.049,
        (
            Box((0.0028, -0.0019, -0.0142), (0.0251, 0.0218, 0.0293)),
            Box((0.0020, -0.0380, -0.0145), (0.0200, 0.0300, 0.0230)),
            Sphere((0.0020, -0.0505, -0.0145), 0.0113),  # rounded pad, to the tip at y = -0.062
        ),
    ),
}
for suffix in ("", "_2", "_3"):
    LINKS[f"mcp_joint{suffix}"] = (0.044, FINGER_MCP)
    LINKS[f"pip{suffix}"] = (0.032, FINGER_PIP)
    LINKS[f"dip{suffix}"] = (0.037, FINGER_DIP)
    LINKS[f"fingertip{suffix}"] = (0.016, FINGER_TIP)

# (name, parent, child, xyz, rpy, lower, upper); every revolute axis is -z.
JOINTS = [
    ("1", "palm_lower", "mcp_joint", (-0.0070, 0.0230, -0.0187), (HALF_PI, HALF_PI, 0), -0.314, 2.23),
    ("0", "mcp_joint", "pip", (-0.0122, 0.0381, 0.0145), (-HALF_PI, 0, HALF_PI), -1.047, 1.047),
    ("2", "pip", "dip", (0.015, 0.0143, -0.013), (HALF_PI, -HALF_PI, 0), -0.506, 1.885),
    ("3", "dip", "fingertip", (0, -0.0361, 0.0002), (0, 0, 0), -0.366, 2.042),
    ("5", "palm_lower", "mcp_joint_2", (-0.0071, -0.0224, -0.0187), (HALF_PI, HALF_PI, 0), -0.314, 2.23),
    ("4", "mcp_joint_2", "pip_2", (-0.0122, 0.0381, 0.0145), (-HALF_PI, 0, HALF_PI), -1.047, 1.047),
    ("6", "pip_2", "dip_2", (0.015, 0.0143, -0.013), (HALF_PI, -HALF_PI, 0), -0.506, 1.885),
    ("7", "dip_2", "fingertip_2", (0, -0.0361, 0.0002), (0, 0, 0), -0.366, 2.042),
    ("9", "palm_lower", "mcp_joint_3", (-0.00709, -0.0678, -0.0187), (HALF_PI, HALF_PI, 0), -0.314, 2.23),
    ("8", "mcp_joint_3", "pip_3", (-0.0122, 0.0381, 0.0145), (-HALF_PI, 0, HALF_PI), -1.047, 1.047),
    ("10", "pip_3", "dip_3", (0.015, 0.0143, -0.013), (HALF_PI, -HALF_PI, 0), -0.506, 1.885),
    ("11", "dip_3", "fingertip_3", (0, -0.03609, 0.0002), (0, 0, 0), -0.366, 2.042),
    ("12", "palm_lower", "thumb_temp_base", (-0.0693, -0.0012, -0.0216), (0, HALF_PI, 0), -0.349, 2.094),
    ("13", "thumb_temp_base", "thumb_pip", (0, 0.0143, -0.013), (HALF_PI, -HALF_PI, 0), -0.47, 2.443),
    ("14", "thumb_pip", "thumb_dip", (0, 0.0145, -0.017), (-HALF_PI, 0, 0), -1.20, 1.90),
    ("15", "thumb_dip", "thumb_fingertip", (0, 0.0466, 0.0002), (0, 0, PI), -1.34, 1.88),
]

# (name, parent, child, xyz, rpy): wrist frame and fingertip frames.
FIXED = [
    ("base_joint", "base", "palm_lower", (0, 0.038, 0.098), (0, -HALF_PI, 0)),
    ("index_tip", "fingertip", "index_tip_head", (0, -0.048, 0.015), (0, 0, 0)),
    ("middle_tip", "fingertip_2", "middle_tip_head", (0, -0.048, 0.015), (0, 0, 0)),
    ("ring_tip", "fingertip_3", "ring_tip_head", (0, -0.048, 0.015), (0, 0, 0)),
    ("thumb_tip", "thumb_fingertip", "thumb_tip_head", (0, -0.06, -0.015), (0, 0, 0)),
]


def _f(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def _geometry(prim) -> str:
    if isinstance(prim, Box):
        return f'<box size="{_f(prim.size)}"/>'
    return f'<sphere radius="{prim.radius:.6g}"/>'


def _inertial(mass: float, prims) -> str:
    volumes = np.array([p.volume() for p in prims])
    masses = mass * volumes / volumes.sum()
    centers = np.array([p.center for p in prims])
    com = (masses[:, None] * centers).sum(0)
    inertia = np.zeros((3, 3))
    for p, m, c in zip(prims, masses, centers):
        d = c - com
        inertia += p.inertia(m) + m * (d @ d * np.eye(3) - np.outer(d, d))
    ixx, iyy, izz = np.diag(inertia)
    ixy, ixz, iyz = inertia[0, 1], inertia[0, 2], inertia[1, 2]
    return (
        f'    <inertial>\n      <origin xyz="{_f(com)}" rpy="0 0 0"/>\n      <mass value="{mass:.6g}"/>\n'
        f'      <inertia ixx="{ixx:.6g}" ixy="{ixy:.6g}" ixz="{ixz:.6g}" iyy="{iyy:.6g}" iyz="{iyz:.6g}" izz="{izz:.6g}"/>\n'
        "    </inertial>\n"
    )


def build_urdf() -> str:
    out = ['<?xml version="1.0"?>', "<!-- Generated by core/robots/descriptions/build_leap_urdf.py; do not edit. -->"]
    out.append('<robot name="leap_hand_right">')
    out.append('  <material name="leap_black"><color rgba="0.15 0.15 0.15 1"/></material>')
    out.append('  <material name="leap_white"><color rgba="0.95 0.95 0.95 1"/></material>')
    out.append('  <link name="base"/>')
    for name, (mass, prims) in LINKS.items():
        out.append(f'  <link name="{name}">')
        for prim in prims:
            material = "leap_white" if isinstance(prim, Sphere) else "leap_black"
            origin = f'<origin xyz="{_f(prim.center)}" rpy="0 0 0"/>'
            out.append(f"    <visual>{origin}<geometry>{_geometry(prim)}</geometry>"
                       f'<material name="{material}"/></visual>')
            out.append(f"    <collision>{origin}<geometry>{_geometry(prim)}</geometry></collision>")
        out.append(_inertial(mass, prims).rstrip("\n"))
        out.append("  </link>")
    for name, parent, child, xyz, rpy, lower, upper in JOINTS:
        out.append(f'  <joint name="{name}" type="revolute">')
        out.append(f'    <origin xyz="{_f(xyz)}" rpy="{_f(rpy)}"/>')
        out.append(f'    <parent link="{parent}"/>\n    <child link="{child}"/>\n    <axis xyz="0 0 -1"/>')
        out.append(f'    <limit lower="{lower}" upper="{upper}" effort="{EFFORT}" velocity="{VELOCITY}"/>')
        out.append("  </joint>")
    for name, parent, child, xyz, rpy in FIXED:
        if child != "palm_lower":
            out.append(f'  <link name="{child}"/>')
        out.append(f'  <joint name="{name}" type="fixed">')
        out.append(f'    <origin xyz="{_f(xyz)}" rpy="{_f(rpy)}"/>')
        out.append(f'    <parent link="{parent}"/>\n    <child link="{child}"/>')
        out.append("  </joint>")
    out.append("</robot>")
    return "\n".join(out) + "\n"


OUTPUT = Path(__file__).with_name("leap_hand_right.urdf")

if __name__ == "__main__":
    OUTPUT.write_text(build_urdf())
    print(f"wrote {OUTPUT}")
