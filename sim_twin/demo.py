"""`deploy twin`: build the twin, drive the arm away from home and back through
the simulated drivers, render a depth frame on the CPU, write it as PNG."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.messages import JointTargets
from core.object_set import named_object
from core.robots.description import Assembly
from sim_twin.camera import TwinCamera
from sim_twin.clock import LockstepClock, RealTimeClock
from sim_twin.depth_camera import write_depth_png, write_depth_preview_png
from sim_twin.drivers import SimJointDriver
from sim_twin.scene import TwinScene

CONTROL_HZ = 120.0  # divides the 240 Hz physics
# Away pose: swing the arm 0.5 rad to the side and lift it a little, then come back.
AWAY_OFFSET = np.array([0.5, -0.2, 0.0, -0.2, 0.0, 0.0, 0.3])


@dataclass(frozen=True)
class TwinDemoReport:
    sim_seconds: float
    wall_seconds: float
    max_tracking_error: float  # rad, arm joints at the end of each move
    depth_png: Path
    preview_png: Path
    valid_depth_fraction: float

    def summary(self) -> str:
        return "\n".join([
            f"simulated {self.sim_seconds:.2f} s in {self.wall_seconds:.2f} s wall "
            f"(real-time factor {self.sim_seconds / max(self.wall_seconds, 1e-9):.1f})",
            f"arm tracking error at the end of each move: {self.max_tracking_error * 1e3:.2f} mrad",
            f"depth frame: {self.depth_png} (16-bit mm), preview {self.preview_png}, "
            f"{self.valid_depth_fraction:.0%} valid pixels",
        ])


def min_jerk(start: np.ndarray, goal: np.ndarray, velocity_limits: np.ndarray, rate: float) -> np.ndarray:
    """Minimum-jerk joint path sampled at `rate`, timed so no joint exceeds its velocity limit."""
    # peak velocity of a minimum-jerk profile is 1.875 * distance / duration
    duration = max(float(np.max(1.875 * np.abs(goal - start) / velocity_limits)), 1.0 / rate)
    s = np.linspace(0.0, 1.0, int(np.ceil(duration * rate)) + 1)
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5
    return start + blend[:, None] * (goal - start)


def run_twin_demo(assembly: Assembly, object_name: str, out_dir: Path, realtime: bool = False) -> TwinDemoReport:
    clock = RealTimeClock() if realtime else LockstepClock()
    twin = TwinScene(assembly, clock=clock)
    twin.add_object(named_object(object_name), (0.55, 0.0))
    arm = SimJointDriver(twin, assembly.arm.config)
    hand = SimJointDriver(twin, assembly.hand.config)
    camera = TwinCamera(twin)
    for device in (arm, hand, camera):
        device.connect()

    steps_per_command = max(1, int(round(1.0 / (CONTROL_HZ * twin.config.timestep))))
    home = np.asarray(assembly.arm.config.home_vector())
    velocity = np.array([j.velocity for j in assembly.arm.config.joints])
    wall_start, errors = time.monotonic(), []
    for start, goal in ((home, home + AWAY_OFFSET), (home + AWAY_OFFSET, home)):
        for q in min_jerk(start, goal, velocity, CONTROL_HZ):
            arm.command(JointTargets(clock.now_ns(), assembly.arm.config.root_link, arm.joint_names, q))
            twin.step(steps_per_command)
        twin.step(int(0.5 / twin.config.timestep))  # settle
        errors.append(float(np.abs(arm.read_state().position - goal).max()))
    frame = camera.read_frame()
    wall = time.monotonic() - wall_start
    for device in (camera, hand, arm):
        device.close()
    out_dir.mkdir(parents=True, exist_ok=True)
    return TwinDemoReport(
        sim_seconds=twin.time, wall_seconds=wall, max_tracking_error=max(errors),
        depth_png=write_depth_png(out_dir / "depth.png", frame.depth_mm),
        preview_png=write_depth_preview_png(out_dir / "depth_preview.png", frame.depth_mm),
        valid_depth_fraction=float((frame.depth_mm > 0).mean()),
    )
