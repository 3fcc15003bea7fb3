"""Small nodes for the graph runtime tests (imported by node processes by class path)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.messages import JointTargets
from core.node import Node


@dataclass(frozen=True)
class SourceParams:
    count: int = 50
    crash_after: int = 0
    """Raise in tick() after this many messages (0 = never)."""
    missing_device: str = ""
    """Fail in start() as a driver does whose device is not there (a path to open)."""


class CountingSource(Node):
    """Publishes 1, 2, ..., count as one-joint targets, one per tick."""

    Params = SourceParams
    outputs = {"out": JointTargets}

    def start(self) -> None:
        self.sent = 0
        if self.params.missing_device:
            open(self.params.missing_device, "rb").close()

    def tick(self, now_ns: int) -> None:
        if self.params.crash_after and self.sent >= self.params.crash_after:
            raise RuntimeError("source crashed on purpose")
        if self.sent < self.params.count:
            self.sent += 1
            self.io.publish("out", JointTargets(self.sent, "base", ("j",), np.array([float(self.sent)])))


class Doubler(Node):
    """Deterministic transform: doubles the value, keeps the input's stamp."""

    inputs = {"in": JointTargets}
    outputs = {"out": JointTargets}

    def on_message(self, port: str, message: JointTargets) -> None:
        self.io.publish("out", JointTargets(message.stamp_ns, message.frame_id, message.names, 2.0 * message.position))


@dataclass(frozen=True)
class SinkParams:
    path: str
    delay_s: float = 0.0
    with_time: bool = False
    """Write the node's clock (io.now_ns) beside each value."""


class FileSink(Node):
    """Appends each received value to a text file; on safe stop, writes a marker line."""

    Params = SinkParams
    inputs = {"in": JointTargets}

    def on_message(self, port: str, message: JointTargets) -> None:
        import time

        time.sleep(self.params.delay_s)
        with Path(self.params.path).open("a") as f:
            f.write(f"{message.position[0]:g} {self.io.now_ns()}\n" if self.params.with_time else f"{message.position[0]:g}\n")

    def on_safe_stop(self, reason: str) -> None:
        with Path(self.params.path).open("a") as f:
            f.write(f"safe_stop {reason}\n")


@dataclass(frozen=True)
class SchedulingProbeParams:
    path: str


class SchedulingProbe(Node):
    """Writes its thread's CPU affinity and scheduling policy, as the runner left them."""

    Params = SchedulingProbeParams

    def start(self) -> None:
        import os

        Path(self.params.path).write_text(f"{sorted(os.sched_getaffinity(0))} {os.sched_getscheduler(0)}")


@dataclass(frozen=True)
class EnvProbeParams:
    path: str
    variable: str


class EnvProbe(Node):
    """Writes the value of one environment variable of its process."""

    Params = EnvProbeParams

    def start(self) -> None:
        import os

        Path(self.params.path).write_text(os.environ.get(self.params.variable, "<unset>"))


# --- the hardware graph's device nodes over the client libraries' stand-ins ---------------------------------
# (the LEAP hand needs none: its driver talks to drivers.fake_dynamixel's bus on a pty, named in its params)

from drivers.nodes import XArmNode  # noqa: E402
from perception.nodes import RealSenseNode  # noqa: E402


class XArmNodeOnFakeController(XArmNode):
    """The xArm driver node with drivers.fake_xarm.FakeXArmAPI in place of the SDK's XArmAPI."""

    def make_driver(self):
        from core.robots.config import load_robot_config
        from core.robots.description import load_assembly
        from drivers.fake_xarm import FakeXArmAPI
        from drivers.xarm7 import XArm7Driver

        p = self.params
        self.robot = p.robot
        return XArm7Driver(load_robot_config(p.robot, "arm"), p.driver, assembly=load_assembly(p.hand, p.robot),
                           api_factory=lambda ip: FakeXArmAPI(ip, is_radian=True, do_not_open=True))


class RealSenseNodeOnFakeCamera(RealSenseNode):
    """The RealSense node with perception.fake_realsense in place of pyrealsense2, serving the ray-cast depth of
    a 5 x 7 x 9 cm box on the table as a camera at the node's extrinsic sees it."""

    def start(self) -> None:
        from core.poses import pose_from_xyz_rpy
        from perception.fake_realsense import FakeRealSense
        from sim_twin.depth_camera import D435_640x480, RaycastDepthRenderer
        from tests.helpers import TABLE, TABLE_POSE, box_at, box_mesh

        camera = pose_from_xyz_rpy(self.params.extrinsic_xyz, self.params.extrinsic_rpy)
        depth = RaycastDepthRenderer(D435_640x480).render(
            [TABLE, box_mesh((0.05, 0.07, 0.09))], [TABLE_POSE, box_at((0.5, 0.0, 0.045))], camera)
        self.rs = FakeRealSense(lambda: depth, D435_640x480)
        super().start()
