"""The digital twin as one graph node: it stands in for the arm driver, the
hand driver and the camera (same topics and message types as the hardware
nodes), plus the objects' true poses for evaluation.

Every tick advances the physics by one tick period (lockstep with the
runner's clock: run at rate_hz it is real time), applies the newest targets
through the simulated drivers (whose command guards enforce the limits and
whose watchdogs hold when targets stop), and publishes joint states; depth
frames and camera info go out at `camera_hz`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from core.messages import (
    CameraInfo, DepthImage, JointState, JointTargets, Level, Transform, Transforms,
)
from core.node import Node
from core.poses import pose_from_xyz_rpy
from sim_twin.object_motion import Conveyor


@dataclass(frozen=True)
class TwinObject:
    name: str
    """A named or procedural object id (core.objects.named_object)."""
    x: float = 0.5
    y: float = 0.0
    yaw: float = 0.0
    conveyor: Conveyor | None = None
    """Carried by a conveyor's tray at its velocity (a moving object); None: it rests on the table."""


@dataclass(frozen=True)
class TwinNodeParams:
    robot: str = "xarm7"
    hand: str = "leap"
    objects: list[TwinObject] = field(default_factory=lambda: [TwinObject("cylinder")])
    tick_hz: float = 120.0
    """Must equal the node's rate_hz: each tick advances this much simulated time."""
    camera_hz: float = 5.0
    camera_noise: bool = True


class TwinNode(Node):
    Params = TwinNodeParams
    inputs = {"arm_targets": JointTargets, "hand_targets": JointTargets}
    outputs = {"arm_state": JointState, "hand_state": JointState, "depth": DepthImage, "camera_info": CameraInfo,
               "transforms": Transforms, "object_truth": Transforms}

    def start(self) -> None:
        from core.object_set import named_object
        from core.robots.description import load_assembly
        from sim_twin.camera import TwinCamera, TwinCameraConfig
        from sim_twin.depth_camera import DepthNoise
        from sim_twin.drivers import SimJointDriver
        from sim_twin.scene import TwinScene

        p = self.params
        self.assembly = load_assembly(p.hand, p.robot)
        self.scene = TwinScene(self.assembly)
        shapes = [named_object(obj.name) for obj in p.objects]
        for obj, shape in zip(p.objects, shapes):
            self.scene.add_object(shape, (obj.x, obj.y), obj.yaw)
            if obj.conveyor is not None:
                self.scene.add_conveyor(shape.name, obj.conveyor)
        self.arm = SimJointDriver(self.scene, self.assembly.arm.config)
        self.hand = SimJointDriver(self.scene, self.assembly.hand.config)
        self.camera = TwinCamera(self.scene, TwinCameraConfig(noise=DepthNoise(enabled=p.camera_noise)))
        for device in (self.arm, self.hand, self.camera):
            device.connect()
        self.steps_per_tick = max(1, round(1.0 / (p.tick_hz * self.scene.config.timestep)))
        self.ticks_per_frame = max(1, round(p.tick_hz / p.camera_hz))
        self.ticks = 0
        self.objects = [shape.name for shape in shapes]  # a mesh file's object is named by its stem

    def on_message(self, port: str, message: JointTargets) -> None:
        from core.safety import CommandError

        driver = self.arm if port == "arm_targets" else self.hand
        try:
            driver.command(message)
        except CommandError as exc:  # refused and counted by the driver's guard; the twin keeps running
            self.io.report(Level.WARNING, f"command_rejected:{exc.reason}", f"{port}: {exc}")

    def _static_transforms(self, stamp: int) -> Transforms:
        mount = self.assembly.mount
        flange = pose_from_xyz_rpy(mount.xyz, mount.rpy)
        return Transforms(stamp, (Transform(self.assembly.root_link, self.camera.frame_id, self.camera.pose),
                                  Transform(mount.parent_link, self.assembly.hand.config.root_link, flange)))

    def tick(self, now_ns: int) -> None:
        for driver in (self.arm, self.hand):
            if driver.enforce_watchdog():
                self.io.report(Level.WARNING, "watchdog", f"{driver.config.name}: targets stopped; holding")
        self.scene.step(self.steps_per_tick)
        stamp = self.io.now_ns()
        for port, driver in (("arm_state", self.arm), ("hand_state", self.hand)):
            s = driver.read_state()
            self.io.publish(port, JointState(stamp, s.frame_id, s.names, s.position, s.velocity, s.effort, s.faults))
        truth = tuple(Transform(self.assembly.root_link, f"{name}_truth", self.scene.object_pose(name))
                      for name in self.objects)
        self.io.publish("object_truth", Transforms(stamp, truth))
        if self.ticks % self.ticks_per_frame == 0:
            frame = self.camera.read_frame()
            # calibration and extrinsics first: a consumer can use the depth frame the moment it arrives
            self.io.publish("transforms", self._static_transforms(stamp))
            self.io.publish("camera_info", CameraInfo(stamp, frame.frame_id, frame.intrinsics))
            self.io.publish("depth", DepthImage(stamp, frame.frame_id, frame.depth_mm))
        self.ticks += 1

    def on_safe_stop(self, reason: str) -> None:
        for driver in (self.arm, self.hand):
            driver.hold()
            driver.disable()

    def close(self) -> None:
        for device in ("camera", "hand", "arm"):
            if hasattr(self, device):
                getattr(self, device).close()
