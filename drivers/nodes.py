"""Driver graph nodes: one per device, the same topics as the twin node's.

Each tick reads the device and publishes its joint state; targets are sent as
they arrive (a refused command is reported, never raised); new faults go to
/status; the watchdog holds when targets stop; a safe stop (or the e-stop
topic, which is the same /safety/stop) holds, then disables; closing the node
disables and releases the device.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from core.messages import JointState, JointTargets, Level
from core.node import Node
from drivers.allegro_hand import AllegroDriverConfig
from drivers.leap_hand import LeapDriverConfig
from drivers.xarm7 import XArmDriverConfig


class JointDriverNode(Node):
    inputs = {"targets": JointTargets}
    outputs = {"state": JointState}

    def make_driver(self):
        raise NotImplementedError

    def start(self) -> None:
        self.driver = self.make_driver()
        self.driver.connect()
        self.reported: set[str] = set()
        self.holding = False

    def on_message(self, port: str, message: JointTargets) -> None:
        from core.safety import CommandError

        try:
            self.driver.command(message)
            self.holding = False
        except CommandError as exc:
            self.io.report(Level.WARNING, f"command_rejected:{exc.reason}", str(exc))

    def tick(self, now_ns: int) -> None:
        state = self.driver.read_state()
        self.io.publish("state", state)
        for fault in sorted(set(state.faults) - self.reported):
            if not fault.startswith("stale"):
                self.io.report(Level.ERROR, "fault", f"{self.robot}: {fault}")
        self.reported |= set(state.faults)
        if not self.holding and self.driver.guard.watchdog_expired(time.monotonic()):
            self.driver.hold()
            self.holding = True
            self.io.report(Level.WARNING, "watchdog", f"{self.robot}: targets stopped; holding")

    def on_safe_stop(self, reason: str) -> None:
        self.driver.hold()
        self.driver.disable()

    def close(self) -> None:
        if hasattr(self, "driver"):
            self.driver.close()


@dataclass(frozen=True)
class XArmNodeParams:
    robot: str = "xarm7"
    hand: str = "leap"
    """The mounted hand: its palm is what the workspace box bounds."""
    driver: XArmDriverConfig = XArmDriverConfig()
    """The controller's address, mode, collision sensitivity, fences and safety limits (drivers/xarm7.py)."""


class XArmNode(JointDriverNode):
    Params = XArmNodeParams

    def make_driver(self):
        from core.robots.config import load_robot_config
        from core.robots.description import load_assembly
        from drivers.xarm7 import XArm7Driver

        p = self.params
        self.robot = p.robot
        return XArm7Driver(load_robot_config(p.robot, "arm"), p.driver, assembly=load_assembly(p.hand, p.robot))


@dataclass(frozen=True)
class LeapNodeParams:
    hand: str = "leap"
    driver: LeapDriverConfig = LeapDriverConfig()
    """The U2D2's serial port, baud rate, gains, current limit (drivers/leap_hand.py)."""


class LeapHandNode(JointDriverNode):
    Params = LeapNodeParams

    def make_driver(self):
        from core.robots.config import load_robot_config
        from drivers.leap_hand import LeapHandDriver

        self.robot = self.params.hand
        return LeapHandDriver(load_robot_config(self.params.hand, "hand"), self.params.driver)


@dataclass(frozen=True)
class AllegroNodeParams:
    hand: str = "allegro"
    driver: AllegroDriverConfig = AllegroDriverConfig()
    """The CAN interface and channel, loop rate, gains, torque limit (drivers/allegro_hand.py)."""


class AllegroHandNode(JointDriverNode):
    Params = AllegroNodeParams

    def make_driver(self):
        from core.robots.config import load_robot_config
        from drivers.allegro_hand import AllegroHandDriver

        self.robot = self.params.hand
        return AllegroHandDriver(load_robot_config(self.params.hand, "hand"), self.params.driver)
