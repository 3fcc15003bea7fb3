"""Simulated arm and hand drivers over the twin scene, with the hardware drivers' interface."""

from __future__ import annotations

import numpy as np

from core.driver_interfaces import JointDriver
from core.messages import JointState, JointTargets
from core.robots.config import RobotConfig
from core.robots.limits import JointLimits
from core.safety import CommandGuard, SafetyConfig, palm_workspace_check
from sim_twin.scene import TwinScene


class SimJointDriver(JointDriver):
    """The arm or the hand of a `TwinScene`; stamps are simulation time."""

    def __init__(self, scene: TwinScene, part: RobotConfig, safety: SafetyConfig = SafetyConfig()):
        self.scene = scene
        self.config = part
        self.joint_names = tuple(part.joint_names)
        self.guard = CommandGuard(JointLimits.from_joints(part.joints), safety)
        if part.kind == "arm":  # the arm's commands move the palm: keep it inside the workspace box
            self.guard.workspace = palm_workspace_check(scene.assembly, safety.workspace)
        self._idx = np.array([scene.joint_names.index(n) for n in self.joint_names])
        self._connected = False
        self._commanded = False

    def connect(self) -> None:
        self.scene.set_drive_enabled(self.joint_names, True)
        self.hold()
        self._connected = True

    def read_state(self) -> JointState:
        return JointState(
            stamp_ns=self.scene.clock.now_ns(), frame_id=self.config.root_link, names=self.joint_names,
            position=self.scene.qpos()[self._idx], velocity=self.scene.qvel()[self._idx],
            effort=self.scene.drive_effort()[self._idx],
        )

    def command(self, targets: JointTargets) -> JointTargets:
        if not self._connected:
            raise RuntimeError(f"{self.config.name}: command before connect()")
        sent = self.guard.check(targets, self.scene.time)
        self.scene.set_targets(sent.position, sent.names)
        self._commanded = True
        return sent

    def hold(self) -> None:
        """The arm stops where it is; a hand keeps its last targets, so what it holds stays squeezed (holding
        the measured position would take the grip force away and drop the object)."""
        if self.config.kind == "hand" and self._commanded:
            q = self.scene.targets()[self._idx]
        else:
            q = self.scene.qpos()[self._idx]
            self.scene.set_targets(q, self.joint_names)
        self.guard.reset(self.joint_names, q, self.scene.time)

    def enforce_watchdog(self) -> bool:
        """Hold if commands stopped arriving (call every physics step); True when it fired."""
        if self._connected and self.guard.watchdog_expired(self.scene.time):
            self.hold()
            return True
        return False

    def disable(self) -> None:
        self.scene.set_drive_enabled(self.joint_names, False)
        self._connected = False

    def close(self) -> None:
        if self._connected:
            self.hold()
        self._connected = False
