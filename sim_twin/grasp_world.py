"""The twin as a grasp world (core.grasp_world): a fresh scene with one object at rest on the table, the arm
and hand behind the twin's drivers (their guards included), stepped one control cycle at a time. The
motion domain's lift check runs its executor in it."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core.messages import JointTargets
from core.objects import ObjectShape
from core.robots.description import Assembly
from sim_twin.drivers import SimJointDriver
from sim_twin.objects import ObjectPhysics
from sim_twin.scene import TwinConfig, TwinScene


class TwinGraspWorld:
    def __init__(self, scene: TwinScene, name: str):
        self.scene, self.name = scene, name
        self.arm = SimJointDriver(scene, scene.assembly.arm.config)
        self.hand = SimJointDriver(scene, scene.assembly.hand.config)
        self.arm.connect()
        self.hand.connect()
        self._arm_joints = len(self.arm.joint_names)

    def qpos(self) -> np.ndarray:
        return self.scene.qpos()

    def object_pose(self) -> np.ndarray:
        return self.scene.object_pose(self.name)

    def command(self, q: np.ndarray) -> None:
        n, stamp = self._arm_joints, self.scene.clock.now_ns()
        self.arm.command(JointTargets(stamp, "base", self.arm.joint_names, q[:n]))
        self.hand.command(JointTargets(stamp, "base", self.hand.joint_names, q[n:]))

    def step(self, seconds: float) -> None:
        steps = seconds / self.scene.config.timestep
        if round(steps) < 1 or abs(steps - round(steps)) > 1e-6:
            # a rounded step would advance the drivers' clock by other than the control period, and their
            # velocity guard would refuse commands planned for it
            raise ValueError(f"the grasp world steps its physics in {self.scene.config.timestep * 1e3:.3f} ms: a "
                             f"control cycle of {seconds * 1e3:.3f} ms is not a whole number of those (build it with "
                             "TwinGraspWorlds(control_hz=...))")
        self.scene.step(round(steps))


@dataclass(frozen=True)
class TwinGraspWorlds:
    """core.grasp_world.GraspWorlds on the twin: each call a new scene, the object settled for
    `settle_steps` physics steps. `friction` is the hand's and the object's (the twin's: 1); lower, a lift
    passes only with a margin. `control_hz`: the rate the world is stepped at (the motion node's: 120 on the
    twin, 100 on the xArm), a whole number of physics steps each, none longer than the twin's."""

    assembly: Assembly
    friction: float = 1.0
    settle_steps: int = 60
    control_hz: float = 120.0

    @property
    def timestep(self) -> float:
        period = 1.0 / self.control_hz
        return period / math.ceil(period / TwinConfig.timestep - 1e-9)

    def __call__(self, shape: ObjectShape, place_xy: tuple[float, float], yaw: float,
                 start: np.ndarray | None = None) -> TwinGraspWorld:
        scene = TwinScene(self.assembly, TwinConfig(timestep=self.timestep, robot_friction=self.friction))
        if start is not None:
            scene.reset(start)
        scene.add_object(shape, place_xy, yaw, ObjectPhysics(static_friction=self.friction,
                                                             dynamic_friction=self.friction))
        scene.step(self.settle_steps)
        return TwinGraspWorld(scene, shape.name)
