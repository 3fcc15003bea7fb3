"""The SAPIEN digital twin scene: table, arm + hand, objects, PhysX on the CPU.

Joints are addressed by name (SAPIEN orders the LEAP joints breadth-first,
unlike the config). Drives are PD with gains from `TwinConfig` and forces
capped at the robot config's effort limits (SAPIEN ignores the URDF's effort
attribute, so the cap is set here explicitly).
"""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import sapien

from core.objects import ObjectShape
from core.robots.description import Assembly
from core.robots.workcell import Table
from sim_twin.clock import Clock, LockstepClock
from sim_twin.object_motion import Conveyor
from sim_twin.objects import ObjectPhysics, build_object


ROBOT_IGNORE_BIT = 1
ROBOT_COLLISION_ID = 1
TRAY_TOP = 0.002
"""m: a conveyor's tray stands this far above the table top (within the depth noise: the table to perception)."""
TRAY_THICKNESS = 0.01


@dataclass(frozen=True)
class DriveGains:
    stiffness: float  # N m / rad
    damping: float  # N m s / rad


@dataclass(frozen=True)
class TwinConfig:
    timestep: float = 1.0 / 240.0
    # Real arms run their own gravity compensation and stiff position loops;
    # the twin disables gravity on the robot and uses stiff drives instead.
    arm_drive: DriveGains = field(default_factory=lambda: DriveGains(stiffness=2.0e4, damping=4.0e2))
    hand_drive: DriveGains = field(default_factory=lambda: DriveGains(stiffness=10.0, damping=0.3))
    robot_friction: float = 1.0
    """Static and dynamic friction of the hand's (and arm's) surfaces (rubber-tipped fingers: ~1)."""
    table: Table = field(default_factory=Table)
    """Table top at z = 0 of the base frame (the arm stands on it); the same one PlaCo avoids."""


class TwinScene:
    def __init__(self, assembly: Assembly, config: TwinConfig = TwinConfig(), clock: Clock | None = None):
        if assembly.arm is None:
            raise ValueError("the twin scene needs an arm + hand assembly")
        self.assembly, self.config = assembly, config
        self.clock = clock if clock is not None else LockstepClock()
        self.objects: dict[str, sapien.Entity] = {}
        self.conveyors: list[tuple[Conveyor, np.ndarray, sapien.physx.PhysxRigidDynamicComponent]] = []
        """(conveyor, the tray's start position, its body)."""
        self.scene = sapien.Scene([sapien.physx.PhysxCpuSystem()])
        self.scene.set_timestep(config.timestep)
        self._add_table()
        self._urdf_dir = tempfile.TemporaryDirectory(prefix="tro_twin_")
        path = assembly.export(Path(self._urdf_dir.name) / f"{assembly.name}.urdf", visuals=False)
        loader = self.scene.create_urdf_loader()
        loader.fix_root_link = True
        loader.set_material(config.robot_friction, config.robot_friction, 0.0)
        self.robot = loader.load(str(path))
        for link in self.robot.get_links():
            link.disable_gravity = True
            # No self-collision in the twin: the real hand's parts nest into each
            # other at the joints, and our box primitives would push the fingers
            # apart. PlaCo checks arm/hand self-collision when planning. SAPIEN
            # drops contacts between shapes sharing group[3] and a group[2] bit.
            for shape in link.get_collision_shapes():
                g = shape.get_collision_groups()
                shape.set_collision_groups([g[0], g[1], g[2] | ROBOT_IGNORE_BIT, ROBOT_COLLISION_ID])

        self.joint_names = assembly.joint_names
        sapien_joints = {j.name: j for j in self.robot.get_active_joints()}
        sapien_order = [j.name for j in self.robot.get_active_joints()]
        if sorted(sapien_order) != sorted(self.joint_names):
            raise ValueError(f"SAPIEN joints {sapien_order} != config joints {self.joint_names}")
        self._to_sapien = np.array([self.joint_names.index(n) for n in sapien_order])
        self._from_sapien = np.argsort(self._to_sapien)
        arm_joints = set(assembly.arm.config.joint_names)
        self._stiffness = np.zeros(len(self.joint_names))
        self._damping = np.zeros(len(self.joint_names))
        self._effort = np.array([j.effort for j in assembly.joints])
        for i, joint in enumerate(assembly.joints):
            gains = config.arm_drive if joint.name in arm_joints else config.hand_drive
            self._stiffness[i], self._damping[i] = gains.stiffness, gains.damping
            sapien_joints[joint.name].set_drive_property(gains.stiffness, gains.damping, force_limit=joint.effort)
        self._joints = [sapien_joints[n] for n in self.joint_names]
        self._targets = np.asarray(assembly.home(), dtype=float)
        self.reset(self._targets)

    def _add_table(self) -> None:
        half = np.asarray(self.config.table.size) / 2
        builder = self.scene.create_actor_builder()
        builder.add_box_collision(half_size=half)
        cx, cy = self.config.table.center_xy
        builder.set_initial_pose(sapien.Pose([cx, cy, -half[2]]))
        self.table = builder.build_static(name="table")

    # --- state, in config joint order ------------------------------------------

    @property
    def time(self) -> float:
        """Simulation time (s) since construction."""
        return self.clock.sim_time

    def add_object(self, shape: ObjectShape, xy: tuple[float, float], yaw: float = 0.0,
                   physics: ObjectPhysics = ObjectPhysics(), scripted: bool = False) -> sapien.Entity:
        """An object resting on the table at (x, y) of the base frame.

        A scripted object is kinematic: it follows `move_object` (object motion
        scripts) and pushes whatever it meets.
        """
        if shape.name in self.objects:
            raise ValueError(f"an object named {shape.name!r} is already in the scene")
        pose = sapien.Pose([xy[0], xy[1], shape.half_height()], [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
        self.objects[shape.name] = build_object(self.scene, shape, pose, physics, kinematic=scripted)
        return self.objects[shape.name]

    def add_conveyor(self, name: str, conveyor: Conveyor) -> None:
        """Put object `name` (resting on the table) on a conveyor's tray, raised onto its top."""
        entity = self.objects[name]
        pose = entity.pose
        entity.set_pose(sapien.Pose([pose.p[0], pose.p[1], pose.p[2] + TRAY_TOP], pose.q))
        start = np.array([pose.p[0], pose.p[1], TRAY_TOP - TRAY_THICKNESS / 2])
        builder = self.scene.create_actor_builder()
        builder.add_box_collision(half_size=[conveyor.size[0] / 2, conveyor.size[1] / 2, TRAY_THICKNESS / 2],
                                  material=sapien.physx.PhysxMaterial(1.0, 1.0, 0.0))
        builder.set_initial_pose(sapien.Pose(start))
        builder.set_physx_body_type("kinematic")
        tray = builder.build(name=f"conveyor:{name}")
        self.conveyors.append((conveyor, start, tray.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)))

    def object_pose(self, name: str) -> np.ndarray:
        """4x4 pose of an object in the base frame."""
        return self.objects[name].pose.to_transformation_matrix()

    def move_object(self, name: str, pose: np.ndarray) -> None:
        """Teleport a scripted object to `pose` (base frame, 4x4)."""
        body = self.objects[name].find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
        if not body.kinematic:
            raise ValueError(f"object {name!r} is not scripted (add_object(..., scripted=True))")
        body.kinematic_target = sapien.Pose(pose)

    def reset(self, q: Sequence[float]) -> None:
        q = np.asarray(q, dtype=float)
        self.robot.set_qpos(q[self._to_sapien])
        self.robot.set_qvel(np.zeros(len(q)))
        self.set_targets(q)

    def set_targets(self, q: Sequence[float], joints: Sequence[str] | None = None) -> None:
        """Drive targets for `joints` (default: all, config order)."""
        q = np.asarray(q, dtype=float)
        idx = range(len(self.joint_names)) if joints is None else [self.joint_names.index(n) for n in joints]
        for i, value in zip(idx, q):
            self._targets[i] = value
            self._joints[i].set_drive_target(float(value))

    def set_drive_enabled(self, joints: Sequence[str], enabled: bool) -> None:
        """Disabled joints go limp (zero gains), like motors without torque."""
        for name in joints:
            i = self.joint_names.index(name)
            k, d = (self._stiffness[i], self._damping[i]) if enabled else (0.0, 0.0)
            self._joints[i].set_drive_property(k, d, force_limit=self._effort[i])

    def targets(self) -> np.ndarray:
        """The drives' current targets, config order."""
        return self._targets.copy()

    def qpos(self) -> np.ndarray:
        return self.robot.get_qpos()[self._from_sapien]

    def qvel(self) -> np.ndarray:
        return self.robot.get_qvel()[self._from_sapien]

    def drive_effort(self) -> np.ndarray:
        """The PD drive's effort, capped at the effort limits (what a current sensor would report)."""
        raw = self._stiffness * (self._targets - self.qpos()) - self._damping * self.qvel()
        return np.clip(raw, -self._effort, self._effort)

    def step(self, n: int = 1) -> None:
        """n physics steps; a real-time clock sleeps so the twin never runs ahead of the wall clock."""
        for k in range(n):
            for conveyor, start, body in self.conveyors:  # where the tray is at the end of this physics step
                shift, yaw = conveyor.tray_offset(self.time + (k + 1) * self.config.timestep)
                body.kinematic_target = sapien.Pose(start + np.array([*shift, 0.0]),
                                                    [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
            self.scene.step()
        self.clock.advance(n * self.config.timestep)
